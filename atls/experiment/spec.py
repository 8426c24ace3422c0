"""What a validated experiment config is: frozen, picklable data (:class:`Experiment`, its
:class:`RunSpec` runs, the :class:`KindSpec` of its path and time-law), and the limits a config's
numbers are checked against.  :mod:`atls.experiment.config` reads a TOML file (or a dict) into it.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from atls.core.errors import AtlsWarning
from atls.sim.noise import NoiseSpec

__all__ = ["ConfigWarning", "Experiment", "RunSpec", "KindSpec", "UrdfOptions", "INTEGRATORS", "MAX_SAMPLES",
           "MIN_SAMPLES", "MAX_PHYSICS_STEPS", "SCALE_RANGE", "NAME_PATTERN", "MAX_MAGNITUDE", "SECTIONS",
           "INTERFACE_KEYS"]

INTEGRATORS = ("RK4", "EULER", "IMPLICIT", "IMPLICITFAST")
MAX_SAMPLES = 10_000_000
"""Most control samples of one run (a run keeps its log in memory)."""

MIN_SAMPLES = 10
"""Fewest control samples a run must cover (``experiment.duration / experiment.sample_time``): with
fewer, nothing moves and every error reads 0."""

MAX_PHYSICS_STEPS = 100_000_000
"""Most physics steps of one run (``experiment.duration / plant.timestep``): about 10 us each under
RK4 on a small arm, so 1e8 is a quarter of an hour per run; a finer timestep is refused, not started."""

SCALE_RANGE = (1e-3, 1e3)
"""The model mismatch factors ``mass_scale`` and ``friction_scale`` (> 0) allowed: beyond it the
controller's model has nothing to do with the plant's and the run measures nothing of the scaler."""

MAX_MAGNITUDE = 1e12
"""The largest magnitude of any number in a config (SI units): see the module text."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""Experiment and run names: portable file and entity names (letters, digits, ``. _ -``, not first)."""

SECTIONS = ("experiment", "robot", "plant", "controller", "path", "timelaw", "constraint", "run", "sweep", "expected")

INTERFACE_KEYS = ("qddot_max", "qdddot_max", "tau_rate_max", "tool_speed_max")
"""The ``[robot]`` keys of a real arm's interface limits (the fields of :class:`atls.core.dynamics.Limits`
of the same names): joint acceleration [rad/s^2], joint jerk [rad/s^3], torque rate [N m/s] (a
number for every joint or one per joint) and the tool frame's speed [m/s]."""


class ConfigWarning(AtlsWarning):
    """A config that runs but probably not as meant (a duration shorter than the time-law, noise that
    drops most samples, seeds nothing uses)."""


@dataclass(frozen=True)
class RunSpec:
    """One run: a scaler with its effective options (defaults filled in), optional noise, and an
    optional model mismatch (the controller's and KBE's masses and friction scaled by these
    factors while the plant keeps the true ones)."""

    name: str
    scaler: str
    options: dict[str, Any] = field(default_factory=dict)
    noise: NoiseSpec | None = None
    mass_scale: float = 1.0
    friction_scale: float = 1.0


@dataclass(frozen=True)
class KindSpec:
    """A path or time-law: its ``kind`` name and the keyword arguments of its constructor."""

    kind: str
    params: dict[str, Any]


@dataclass(frozen=True)
class UrdfOptions:
    """The ``[robot]`` keys of a URDF model: the joints welded (at 0), the tool frame, and effort /
    velocity limits by joint name where the URDF has none.  ``tool_frame`` applies to an MJCF model
    too (a body or site of it; a URDF's link)."""

    fixed_joints: tuple[str, ...] = ()
    tool_frame: str | None = None
    effort: tuple[tuple[str, float], ...] = ()
    velocity: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Experiment:
    """One validated config.  Plain data: it pickles, so runs can go to worker processes.

    ``model`` is a portable reference (a built-in model's name, ``example-robot-data:<alias>`` or
    ``example-robot-data:<path under robots/>``) or the absolute path of an MJCF or URDF file;
    ``limits`` the ``[robot]`` limit overrides (``tau_max`` ... one number per joint), ``interface``
    the interface-limit overrides (:data:`INTERFACE_KEYS`: a number, which for a per-joint limit
    means every joint, or one number per joint), ``urdf`` the keys of a URDF model (and the tool frame).
    """

    source: Path
    name: str
    description: str
    duration: float
    sample_time: float
    model: str
    limits: dict[str, tuple[float, ...]]
    integrator: str | None
    timestep: float | None
    velocity_saturation: bool
    kp: tuple[float, ...]
    kv: tuple[float, ...]
    torque_saturation: bool
    path: KindSpec
    timelaw: KindSpec
    runs: tuple[RunSpec, ...]
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    urdf: UrdfOptions = UrdfOptions()
    interface: dict[str, float | tuple[float, ...]] = field(default_factory=dict)
    constraints: tuple[KindSpec, ...] = ()
    """The ``[[constraint]]`` tables: constraints of one's own for the third-order scalers."""

    def run(self, name: str) -> RunSpec:
        """The run named ``name``; a KeyError where there is none."""
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)

    def replace(self, **changes: Any) -> "Experiment":
        """A copy with the fields ``changes`` names replaced (not validated again: see
        :func:`atls.api.override` for changes to the config)."""
        return dataclasses.replace(self, **changes)

    @property
    def n_samples(self) -> int:
        """The control samples of one run: ``duration / sample_time + 1``."""
        return int(round(self.duration / self.sample_time)) + 1
