"""What the KBE needs of a robot: its limits, (6) and (7), and two calls of its inverse dynamics (5).

:class:`Dynamics` is the protocol :class:`atls.core.bounds.KBE` and :mod:`atls.core.lookahead` are
written against, so that the paper's algorithm runs with any model of eq. (5) a user gives (pure
numpy included); the simulator's own, by Pinocchio, is :class:`atls.sim.robots.InverseDynamics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Dynamics", "RneaModels", "Limits"]


class Dynamics(Protocol):
    """The inverse dynamics (5), ``tau = H(q) qddot + c(q, qdot) + F qdot + g(q)``, as the KBE calls it."""

    def tau(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``H(q) a + c(q, v) + F v + g(q)``: the torque that gives the acceleration ``a`` at ``(q, v)``."""
        ...

    def inertia_times(self, q: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``H(q) a`` (no velocity, gravity or friction terms): the ``b1`` of eq. (10) when ``a = Gamma'``."""
        ...


@runtime_checkable
class RneaModels(Protocol):
    """What a compiled evaluator of the KBE needs of a dynamics model besides :class:`Dynamics`: the
    models it runs RNEA on itself, ``tau(q, v, a) = rnea(model, data, q, v, a) + friction * v`` and
    ``inertia_times(q, a) = rnea(model_h, data_h, q, 0, a)`` (Pinocchio's, with zero gravity for ``h``).
    The simulator's :class:`atls.sim.robots.InverseDynamics` has it; a model without it runs the KBE's
    reference evaluator.  A constraint that needs more of the model (RNEA derivatives, frame Jacobians)
    names the methods in its ``needs`` (:class:`atls.core.bounds.Constraint`)."""

    friction: np.ndarray

    def rnea_models(self) -> tuple[Any, Any, Any, Any]:
        """``(model, data, model_h, data_h)``."""
        ...


@dataclass(frozen=True)
class Limits:
    """Torque bounds (6) and joint-velocity bounds (7), one entry per joint, and the limits of a real
    arm's interface that third-order scaling respects (``None`` where not declared).

    ``qddot_max`` [joint units/s^2], ``qdddot_max`` [joint units/s^3] and ``tau_rate_max`` [N m/s] are
    symmetric, one entry per joint (a real controller rejects a command beyond them);
    ``tool_speed_max`` [m/s] bounds the linear speed of the robot's tool frame (the collaborative-robot
    limit).  ``interface_source`` names where the interface limits come from (a datasheet, a header).
    """

    tau_min: np.ndarray
    tau_max: np.ndarray
    qdot_min: np.ndarray
    qdot_max: np.ndarray
    qddot_max: np.ndarray | None = None
    qdddot_max: np.ndarray | None = None
    tau_rate_max: np.ndarray | None = None
    tool_speed_max: float | None = None
    interface_source: str | None = None

    def interface(self) -> dict[str, np.ndarray]:
        """The declared interface limits by name (``qddot_max``, ``qdddot_max``, ``tau_rate_max``)."""
        return {k: v for k in ("qddot_max", "qdddot_max", "tau_rate_max") if (v := getattr(self, k)) is not None}

    def problems(self) -> list[str]:
        """What makes these limits unusable (empty when they are fine)."""
        out = []
        for name in ("tau_min", "tau_max", "qdot_min", "qdot_max"):
            value = getattr(self, name)
            if np.any(np.isnan(value)):
                out.append(f"{name} holds NaN")
        if np.any(self.tau_min >= 0):
            out.append("tau_min must be < 0 for every joint")
        if np.any(self.tau_max <= 0):
            out.append("tau_max must be > 0 for every joint")
        if np.any(self.qdot_min >= 0):
            out.append("qdot_min must be < 0 for every joint")
        if np.any(self.qdot_max <= 0):
            out.append("qdot_max must be > 0 for every joint")
        if not np.all(np.isfinite(self.tau_min)) or not np.all(np.isfinite(self.tau_max)):
            out.append("torque bounds must be finite")
        for name, value in self.interface().items():
            if value.shape != self.tau_max.shape:
                out.append(f"{name} has {value.size} entries, the robot has {self.tau_max.size} joints")
            elif np.any(np.isnan(value)) or np.any(value <= 0):
                out.append(f"{name} must be > 0 for every joint")
        if self.tool_speed_max is not None and not self.tool_speed_max > 0:
            out.append("tool_speed_max must be > 0")
        return out
