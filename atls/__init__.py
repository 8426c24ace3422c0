"""atls: online trajectory scaling of robot manipulators (Gerelli & Guarino Lo Bianco, IEEE TIE 2009).

The filter: :class:`ATLSFilter`, :class:`Bounds`, :class:`Sample` (from :mod:`atls.core.filter`); the
third-order filter, the jerk its input: :class:`ATLSFilter3`, :class:`Bounds3`, :class:`Sample3`
(:mod:`atls.core.filter3`), fed by :class:`KBE3` (:mod:`atls.core.kbe3`).
Whole experiments from Python: :mod:`atls.api` (``from atls import api``; ``api.load``,
``api.prepare``, ``api.run``, ``api.compare``, ``api.sweep``, ...), from a config or from objects
(``api.experiment(robot=api.robot(...), path=api.path(...), ...)``; the main classes are here too:
``atls.Experiment``, ``atls.RunSpec``, ``atls.RunResult``, ``atls.RunMetrics``, ...).  The builders
themselves stay on :mod:`atls.api`: ``atls.experiment``, ``atls.run`` and ``atls.noise`` are modules.
A scaler of one's own: :mod:`atls.scalers` (``register``, ``Option``, ``PathSample``).

The package is built in layers, each a sub-package importing only those below it: the commands
(:mod:`atls.api`, :mod:`atls.cli`, :mod:`atls.listing`), :mod:`atls.bench`, :mod:`atls.sweep`,
:mod:`atls.outputs`, :mod:`atls.experiment`, :mod:`atls.scalers`, :mod:`atls.sim` and, at the
bottom, :mod:`atls.core` (numpy and scipy only).  Nothing is imported here until it is asked for,
so that ``import atls.core`` loads no simulator.

The module paths of atls 0.2 (``atls.filter``, ``atls.run``, ...) still import, for one release,
with a :class:`DeprecationWarning`: each is the *same* module object as its new home, so that
``monkeypatch.setattr(atls.run, ...)`` acts on the real module.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.metadata
import sys
import warnings
from types import ModuleType
from typing import Any, Sequence

try:
    __version__ = importlib.metadata.version("atls")
except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

_LAZY = {
    "ATLSFilter": "atls.core.filter", "Bounds": "atls.core.filter", "Sample": "atls.core.filter",
    "ATLSFilter3": "atls.core.filter3", "Bounds3": "atls.core.filter3", "Sample3": "atls.core.filter3",
    "KBE3": "atls.core.kbe3",
    "GeometricPath": "atls.core.paths", "TimeLaw": "atls.core.timelaws", "Limits": "atls.core.dynamics",
    "ConfigError": "atls.core.errors", "UsageError": "atls.core.errors",
    "Experiment": "atls.experiment.spec", "RunSpec": "atls.experiment.spec", "KindSpec": "atls.experiment.spec",
    "RobotSpec": "atls.experiment.build", "PlantSpec": "atls.experiment.build",
    "ControllerSpec": "atls.experiment.build", "Prepared": "atls.experiment.prepare",
    "RunResult": "atls.experiment.run", "RunMetrics": "atls.experiment.metrics",
}
"""The names ``import atls`` exports -> the module each is imported from on first use."""

_LAZY_MODULES = ("api",)
"""Submodules ``atls.<name>`` gives without an import statement (imported on first use)."""

__all__ = [*_LAZY, *_LAZY_MODULES, "__version__"]

MOVED: dict[str, str] = {
    **{f"atls.{m}": f"atls.core.{m}" for m in (
        "filter", "pathfilter", "bounds", "lookahead", "paths", "timelaws", "options", "registry", "errors",
        "compiled")},
    **{f"atls.{m}": f"atls.sim.{m}" for m in (
        "robots", "arms", "urdf", "urdf_robot", "robot_data", "model_checks", "taskpaths", "gains", "control",
        "cycle", "plant", "noise", "log")},
    **{f"atls.{m}": f"atls.experiment.{m}" for m in (
        "config", "prepare", "run", "metrics", "compare", "provenance", "interrupts", "units", "summary",
        "tables")},
    **{f"atls.{m}": f"atls.outputs.{m}" for m in ("figures", "overlay", "recording", "blueprint", "robot_view")},
    "atls.data": "atls.experiment.builtins",
    "atls.display": "atls.outputs.plots",
    "atls.scalers.atls_filter": "atls.scalers.atls",
    "atls.scalers.ruckig_peer": "atls.scalers.ruckig",
    "atls.scalers.toppra_peer": "atls.scalers.toppra",
}
"""The old dotted name of every module that moved in atls 0.3 -> its new home (kept for one release)."""


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module path as the very module object of its new home, warning once."""

    def find_spec(self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None):
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        home = MOVED[spec.name]
        warnings.warn(f"{spec.name} is deprecated: import {home}", DeprecationWarning, stacklevel=2)
        module = importlib.import_module(home)
        spec.loader_state = module.__spec__  # the import machinery sets the alias's spec on the module next
        return module

    def exec_module(self, module: ModuleType) -> None:
        module.__spec__ = module.__spec__.loader_state  # the module keeps its own spec (reload, pickling)


if not any(isinstance(f, _Alias) for f in sys.meta_path):
    sys.meta_path.insert(0, _Alias())  # before the path finder: an old path never finds a stale file


def __getattr__(name: str) -> Any:
    """A name of :data:`_LAZY` or :data:`_LAZY_MODULES`, imported on first use (so that
    ``import atls.core`` loads no simulator)."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _LAZY_MODULES:
        return importlib.import_module(f"atls.{name}")
    raise AttributeError(f"module 'atls' has no attribute {name!r}")
