"""The package's compiled parts, each used only once it is checked: the filter core
(``atls.core._cfilter``), the third-order filter's core (``atls.core._cfilter3``), the plant's substep loop
(``atls.sim._cplant``) and the control cycle's kernel (``atls.sim._ccycle``).

Each has a pure-Python reference with the same bits.  A compiled part is used where it imports,
carries its interface version and passes its module's own check of bits; otherwise a
:class:`FallbackWarning` (one subclass per part) says why, and the reference runs.
``ATLS_PURE_PYTHON=1`` chooses every reference without a warning.

The checks run once, on first use, not at import (:func:`settle`): importing
:mod:`atls.core.filter`, :mod:`atls.sim.plant` or :mod:`atls.sim.cycle` costs no check; the first
read of their ``IMPLEMENTATION`` (a module ``__getattr__``) or the first filter, plant loop or cycle
built runs it, keeps its outcome as plain module attributes and warns then, once.
"""

from __future__ import annotations

import importlib
import os
import threading
import warnings
from types import ModuleType
from typing import Any, Callable

__all__ = ["PURE_PYTHON", "FallbackWarning", "load", "settle", "settled_on_first_use", "warn_fallback"]

PURE_PYTHON = "ATLS_PURE_PYTHON"
"""The environment variable that chooses the pure-Python references."""


class FallbackWarning(RuntimeWarning):
    """A compiled part was expected but is not used; its (identical, slower) Python reference runs."""


def load(name: str, version_name: str, version: int) -> tuple[ModuleType | None, str | None]:
    """``atls.<name>`` (``name``: ``core._cfilter``, ``core._cfilter3``, ``sim._cplant``, ``sim._ccycle``) when it imports and its ``version_name`` is ``version``: ``(module, None)``;
    ``(None, None)`` under ``ATLS_PURE_PYTHON``; else ``(None, why not)``."""
    if os.environ.get(PURE_PYTHON):
        return None, None
    try:
        module = importlib.import_module(f"atls.{name}")
    except ImportError as e:
        return None, f"atls.{name} does not import ({e})"
    built = getattr(module, version_name, None)
    if built != version:
        return None, f"atls.{name} is a stale build ({version_name} {built}, expected {version})"
    return module, None



def load_core(name: str, version_name: str, version: int, constants: dict, agrees, attribute: str, python: type,
              what: str) -> tuple[type, str, str | None]:
    """A filter's core: ``(core class, "C" or "Python", problem)``.  The compiled ``atls.<name>`` (:func:`load`)
    is used when its ``CONSTANTS`` are ``constants`` and ``agrees(core)`` (its bits are the Python core's on the
    module's check script); else the pure-Python ``python`` and why (``what`` names the module in that text)."""
    module, problem = load(name, version_name, version)
    if module is None:
        return python, "Python", problem
    if getattr(module, "CONSTANTS", None) != constants:
        return python, "Python", f"{what} has other constants ({getattr(module, 'CONSTANTS', None)})"
    core = getattr(module, attribute)
    if not agrees(core):
        return python, "Python", (f"{what} gives other bits than the Python core (compiled with floating-point "
                                  "contraction or fast-math? it needs -ffp-contract=off)")
    return core, "C", None

def warn_fallback(problem: str, instead: str, category: type[FallbackWarning], stacklevel: int = 3) -> None:
    """Warn that ``instead`` runs because of ``problem`` (at the first use of the part that falls back).

    ``category``: the :class:`FallbackWarning` subclass to warn with; ``stacklevel``: as for
    :func:`warnings.warn`, the frame the warning names (3: the caller of the function that calls this)."""
    warnings.warn(f"{problem}; {instead} (same results, slower). Rebuild with `pip install -e .`, or set "
                  f"{PURE_PYTHON}=1 to choose it.", category, stacklevel=stacklevel)


_SETTLING = threading.RLock()
"""One check at a time: two threads' first uses run it once and warn once (re-entrant: a check may use
another part)."""


def settle(namespace: dict[str, Any], names: tuple[str, str, str], check: Callable[[], tuple[Any, str, str | None]],
           instead: str, category: type[FallbackWarning]) -> tuple[Any, str, str | None]:
    """A compiled part's ``check()`` (``(part or None, implementation name, problem)``), run on the first
    call only: its outcome is stored in ``namespace`` (the module's globals) under ``names``, so that
    those names are plain module attributes from then on (``monkeypatch.setattr`` included), and a
    problem warns once, with ``instead`` (what runs instead) and ``category``."""
    with _SETTLING:
        if names[1] not in namespace:
            outcome = check()
            namespace.update(zip(names, outcome))
            if outcome[2] is not None:
                warn_fallback(outcome[2], instead, category, stacklevel=4)
    return namespace[names[0]], namespace[names[1]], namespace[names[2]]


def settled_on_first_use(namespace: dict[str, Any], names: tuple[str, str, str],
                         check: Callable[[], tuple[Any, str, str | None]], instead: str,
                         category: type[FallbackWarning]) -> tuple[Callable[[], tuple[Any, str, str | None]],
                                                                   Callable[[str], Any]]:
    """A compiled part's module's ``(_settled, __getattr__)``: ``_settled()`` is :func:`settle` with these
    arguments (the part, its implementation name and problem, checked on the first call); the module
    ``__getattr__`` runs it on the first read of any of ``names``.

    ``namespace``: the module's globals, where the outcome is stored under ``names``; ``check``: the
    part's check; ``instead``: what runs when it fails, for the warning; ``category``: its warning class."""

    def _settled() -> tuple[Any, str, str | None]:
        return settle(namespace, names, check, instead, category)

    def __getattr__(name: str) -> Any:
        if name in names:
            return _settled()[names.index(name)]
        raise AttributeError(f"module {namespace['__name__']!r} has no attribute {name!r}")

    return _settled, __getattr__
