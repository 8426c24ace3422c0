"""The parameters a sweep can vary, each declared once: its name, range and what it changes.

A grid point starts from the template run and the experiment; each parameter's
``apply`` changes one thing of that :class:`Variant` (the noise amplitude, the
limits, the gains, the model mismatch).  Adding a parameter is adding one
:class:`Parameter` to :data:`PARAMETERS`: the grid language, the run ids, the
table's columns and the statistics all read it from there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from atls.core.dynamics import Limits
from atls.experiment.spec import SCALE_RANGE
from atls.sim.noise import NoiseSpec

__all__ = ["Parameter", "Variant", "PARAMETERS", "BY_NAME", "GRID_ORDER"]


@dataclass
class Variant:
    """What the parameters of one grid point change, starting from the template run.

    ``limits`` are the experiment's limit overrides (``tau_max`` ... as in ``[robot]``);
    ``base_limits`` are the robot's full limits, which the limit scales multiply.
    """

    base_limits: Limits
    limits: dict[str, tuple[float, ...]]
    kp: tuple[float, ...]
    kv: tuple[float, ...]
    noise: NoiseSpec | None
    mass_scale: float
    friction_scale: float


def _noise(v: Variant, x: float) -> None:
    if v.noise is not None:
        v.noise = dataclasses.replace(v.noise, q_pp=v.noise.q_pp * x, qdot_pp=v.noise.qdot_pp * x)


def _limits(lo: str, hi: str) -> Callable[[Variant, float], None]:
    def apply(v: Variant, x: float) -> None:
        if x != 1.0:  # the motors' ranges follow the scaled torque bounds (see atls.sim.robots)
            v.limits = {**v.limits, hi: tuple(getattr(v.base_limits, hi) * x),
                        lo: tuple(getattr(v.base_limits, lo) * x)}

    return apply


def _mass(v: Variant, x: float) -> None:
    v.mass_scale *= x


def _friction(v: Variant, x: float) -> None:
    v.friction_scale *= x


def _kp(v: Variant, x: float) -> None:
    v.kp = tuple(float(k) * x for k in v.kp)


def _kv(v: Variant, x: float) -> None:
    v.kv = tuple(float(k) * x for k in v.kv)


@dataclass(frozen=True)
class Parameter:
    """One sweep parameter: a factor, ``> lower`` (``>= lower`` where ``lower_ok``), default 1.

    ``short`` heads its column in the statistics table; ``prepares`` is True where it
    changes the robot itself (its limits become the motors' ranges), so that a worker
    prepares the experiment once per value of such parameters.
    """

    name: str
    short: str
    doc: str
    apply: Callable[[Variant, float], None]
    lower: float = 0.0
    lower_ok: bool = False
    prepares: bool = False
    default: float = 1.0
    upper: float = SCALE_RANGE[1]
    """The largest factor: beyond a thousandfold the variant measures nothing of the scaler."""


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("noise_scale", "noise", "x the template's noise amplitudes q_pp and qdot_pp (0: no noise)",
              _noise, lower_ok=True),
    Parameter("mass_scale", "mass", "model mismatch: x the masses of the KBE's and controller's model",
              _mass),
    Parameter("friction_scale", "friction", "model mismatch: x their viscous friction", _friction,
              lower_ok=True),
    Parameter("tau_scale", "tau", "x the torque bounds (6) (and the motors' ranges)", _limits("tau_min", "tau_max"),
              prepares=True),
    Parameter("qdot_scale", "qdot", "x the joint-velocity bounds (7)", _limits("qdot_min", "qdot_max"),
              prepares=True),
    Parameter("kp_scale", "kp", "x the controller's kp", _kp),
    Parameter("kv_scale", "kv", "x the controller's kv", _kv),
)
"""Every numeric sweep parameter, in the order of the grid (and of run ids)."""

BY_NAME = {p.name: p for p in PARAMETERS}
GRID_ORDER = ("scaler", *(p.name for p in PARAMETERS))
"""The swept columns of a run, besides ``seed``, in the order of the grid (and of run ids)."""
