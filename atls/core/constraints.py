"""Constraints of third-order scaling, separate from the algorithm: each turns the robot, the path and the
state of motion ``(x, xdot, xddot)`` into bounds on the path acceleration ``xddot``, velocity ``xdot`` and
jerk ``xdddot`` (the third-order filter's input, :class:`atls.core.filter3.Bounds3`).

Along ``q_d = Gamma(x)`` (1) the joint motion is ``qdot_d = Gamma' xdot`` (3),
``qddot_d = Gamma' xddot + Gamma'' xdot^2`` (4) and, one derivative further,
``qdddot_d = Gamma' xdddot + 3 Gamma'' xdot xddot + Gamma''' xdot^3``: every constraint here is affine in the
highest path derivative it bounds, ``c1 * input + c0`` within ``[lo, hi]`` joint by joint, the form of
eqs. (12)-(13) (:func:`atls.core.bounds.acceleration_bounds` solves it).

A constraint is a :class:`Constraint3` (``kind``, ``needs``, ``order``, ``bounds3``); the built-ins are
registered in :data:`CONSTRAINTS`, whose entry-point group ``atls.constraints`` takes a constraint of one's
own, and :func:`build_constraint` builds one by name with its parameters.  :func:`from_limits` gives the
constraints a robot's :class:`~atls.core.dynamics.Limits` declare.
"""

from __future__ import annotations

import inspect
import math
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from atls.core.bounds import JointTorque, JointVelocity, acceleration_bounds, velocity_bound
from atls.core.dynamics import Dynamics, Limits
from atls.core.errors import AtlsError, ParamError
from atls.core.paths import vector
from atls.core.registry import Registry

__all__ = ["ConstraintInput3", "Constraint3", "Dynamics3", "JointAcceleration", "JointJerk", "TorqueRate", "ToolSpeed",
           "JointTorque3", "JointVelocity3", "CONSTRAINTS", "ConstraintError", "build_constraint", "from_limits",
           "NO_BOUNDS"]

_INF = math.inf

NO_BOUNDS = (-_INF, _INF, _INF, -_INF, _INF)
"""``(u_min, u_max, v_max, j_min, j_max)`` of a constraint that bounds nothing."""


class Dynamics3(Dynamics, Protocol):
    """The inverse dynamics (5) with what the third-order constraints ask of it (each names the methods it
    calls in ``needs``); the simulator's, by Pinocchio, is :class:`atls.sim.dynamics3.InverseDynamics3`."""

    def rnea_derivatives(self, q: np.ndarray, v: np.ndarray,
                         a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dtau/dq, dtau/dv, M)`` of ``tau(q, v, a)`` (5), friction included, at ``(q, v, a)``: ``(n, n)`` each."""
        ...

    def tool_jacobian(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """The ``(3, n)`` linear-velocity Jacobian of the frame ``frame_id`` at ``q``, in the world's axes."""
        ...


class ConstraintInput3(Protocol):
    """What a third-order constraint reads at one evaluation (read in place, not kept): the state
    ``(x, xdot, xddot)``, the measured ``q``, ``qdot``, the path terms ``g = [Gamma, Gamma', Gamma'',
    Gamma''']`` (shape ``(4, n)``; the last row NaN on a path without ``Gamma'''``), ``qdot_d = Gamma' xdot``,
    ``qddot_d = Gamma' xddot + Gamma'' xdot^2``, ``b1``, ``b2`` of the second-order KBE (10)-(11), the
    dynamics model, and the terms several constraints share, computed at most once an evaluation and
    only when asked for."""

    x: float
    xdot: float
    xddot: float
    q: np.ndarray
    qdot: np.ndarray
    g: np.ndarray
    qdot_d: np.ndarray
    qddot_d: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    dynamics: Dynamics

    def rnea_derivatives(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dtau/dq, dtau/dqdot, M)`` at the reference ``(Gamma, qdot_d, qddot_d)``
        (:meth:`Dynamics3.rnea_derivatives`)."""
        ...

    def qdddot_drift(self) -> np.ndarray:
        """``3 Gamma'' xdot xddot + Gamma''' xdot^3``: the joint jerk of the reference at ``xdddot = 0``."""
        ...


class Constraint3(Protocol):
    """One constraint of third-order scaling: ``bounds3(given)`` is its ``(u_min, u_max, v_max, j_min, j_max)``
    on ``xddot``, ``xdot`` and ``xdddot`` (``-inf``/``+inf`` for what it does not bound; NaN: unknown, kept by
    the filter).

    ``kind`` names it; ``needs`` are the dynamics methods it calls (checked when a KBE is built);
    ``order`` is the highest path derivative it reads (2: ``Gamma''``, 3: ``Gamma'''``)."""

    kind: str
    needs: frozenset[str]
    order: int

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(u_min, u_max [path units/s^2], v_max [path units/s], j_min, j_max [path units/s^3])`` this
        constraint allows at the state ``given``."""
        ...


def _positive(name: str, value: Any) -> np.ndarray:
    """Parameter ``name`` as a vector of finite numbers > 0, else a ParamError naming it."""
    v = vector(name, value)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ParamError(name, f"must be finite and > 0 for every joint, got {value!r}")
    return v


def _margin(value: float) -> float:
    """``margin`` as a fraction in [0, 1), else a ParamError."""
    if not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise ParamError("margin", f"must be a fraction in [0, 1), got {value!r}")
    return float(value)


def _range(lo_name: str, lo: Any, hi_name: str, hi: Any) -> tuple[list[float], list[float]]:
    """Two bound vectors of one size with ``lo < hi`` joint by joint, as lists; a ParamError naming the one
    at fault else."""
    a, b = vector(lo_name, lo), vector(hi_name, hi)
    if a.size != b.size:
        raise ParamError(hi_name, f"has {b.size} entries, {lo_name} {a.size}")
    if not np.all(a < b):
        raise ParamError(lo_name, f"must be below {hi_name} for every joint")
    return a.tolist(), b.tolist()


class JointAcceleration:
    """``|qddot_i| <= qddot_max_i`` along the path: ``qddot = Gamma' xddot + Gamma'' xdot^2`` (4) is affine in
    ``xddot``, so eqs. (12)-(13) with ``b1 = Gamma'``, ``b2 = Gamma'' xdot^2`` and the range
    ``[-qddot_max, qddot_max]`` give ``(u_min, u_max)`` [path units/s^2]."""

    kind = "joint_acceleration"
    needs: frozenset[str] = frozenset()
    order = 2

    def __init__(self, qddot_max: Sequence[float]) -> None:
        limit = _positive("qddot_max", qddot_max)
        self.qddot_max = limit
        self._hi, self._lo = limit.tolist(), (-limit).tolist()
        self._b2 = np.zeros(limit.size)

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(u_min, u_max, inf, -inf, inf)`` at the state ``given`` (its ``g[1]``, ``g[2]``, ``xdot``)."""
        g = given.g
        np.multiply(g[2], given.xdot * given.xdot, out=self._b2)
        u_min, u_max = acceleration_bounds(g[1].tolist(), self._b2.tolist(), self._lo, self._hi)
        return u_min, u_max, _INF, -_INF, _INF


class JointJerk:
    """``|qdddot_i| <= qdddot_max_i`` along the path: ``qdddot = Gamma' xdddot + 3 Gamma'' xdot xddot +
    Gamma''' xdot^3`` is affine in ``xdddot`` (``c1 = Gamma'``, ``c0`` the drift), solved as eqs. (12)-(13)
    for ``(j_min, j_max)`` [path units/s^3]."""

    kind = "joint_jerk"
    needs: frozenset[str] = frozenset()
    order = 3

    def __init__(self, qdddot_max: Sequence[float]) -> None:
        limit = _positive("qdddot_max", qdddot_max)
        self.qdddot_max = limit
        self._hi, self._lo = limit.tolist(), (-limit).tolist()

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(-inf, inf, inf, j_min, j_max)`` at the state ``given`` (its ``g[1]`` and drift
        :meth:`~ConstraintInput3.qdddot_drift`)."""
        j_min, j_max = acceleration_bounds(given.g[1].tolist(), given.qdddot_drift().tolist(), self._lo, self._hi)
        return -_INF, _INF, _INF, j_min, j_max


class TorqueRate:
    """``|tau_dot_i| <= (1 - margin) tau_rate_max_i``, with ``tau_dot`` the model's torque rate along the
    reference (``q = Gamma``, ``qdot = Gamma' xdot``, ``qddot = qddot_d``, friction included):
    ``tau_dot = M qdddot + dtau/dq qdot + dtau/dqdot qddot = c1 xdddot + c0``, ``c1 = M Gamma'``,
    ``c0 = M (3 Gamma'' xdot xddot + Gamma''' xdot^3) + dtau/dq qdot_d + dtau/dqdot qddot_d``, solved as
    eqs. (12)-(13) for ``(j_min, j_max)`` [path units/s^3].

    The torque commanded by (8) also holds the feedback terms ``Kp e + Kv edot``, whose rate this leaves
    out: ``margin`` in [0, 1) shrinks the limit to keep room for them (and for noise)."""

    kind = "torque_rate"
    needs = frozenset({"rnea_derivatives"})
    order = 3

    def __init__(self, tau_rate_max: Sequence[float], margin: float = 0.0) -> None:
        limit = _positive("tau_rate_max", tau_rate_max) * (1.0 - _margin(margin))
        self.tau_rate_max, self.margin = limit, float(margin)
        self._hi, self._lo = limit.tolist(), (-limit).tolist()
        self._c1 = np.zeros(limit.size)
        self._c0 = np.zeros(limit.size)
        self._t = np.zeros(limit.size)

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(-inf, inf, inf, j_min, j_max)`` at the state ``given`` (its RNEA derivatives, ``g[1]``, drift,
        ``qdot_d`` and ``qddot_d``)."""
        dq, dv, m = given.rnea_derivatives()
        c0, t = self._c0, self._t
        m.dot(given.g[1], self._c1)  # ndarray.dot into a buffer: a third of np.matmul's overhead at n = 7
        m.dot(given.qdddot_drift(), c0)
        dq.dot(given.qdot_d, t)
        c0 += t
        dv.dot(given.qddot_d, t)
        c0 += t
        j_min, j_max = acceleration_bounds(self._c1.tolist(), c0.tolist(), self._lo, self._hi)
        return -_INF, _INF, _INF, j_min, j_max


class ToolSpeed:
    """``|| J_lin(Gamma) Gamma' xdot || <= s`` (the tool frame's linear speed, the collaborative-robot
    limit): ``xdot^+ = s / || J_lin(Gamma) Gamma' ||`` [path units/s], ``inf`` where ``J_lin Gamma' = 0``."""

    kind = "tool_speed"
    needs = frozenset({"tool_jacobian"})
    order = 2

    def __init__(self, tool_speed_max: float, frame_id: int) -> None:
        if isinstance(tool_speed_max, bool) or not isinstance(tool_speed_max, (int, float)) or not (
                math.isfinite(tool_speed_max) and tool_speed_max > 0):
            raise ParamError("tool_speed_max", f"must be a finite number > 0 [m/s], got {tool_speed_max!r}")
        if isinstance(frame_id, bool) or not isinstance(frame_id, (int, np.integer)) or frame_id < 0:
            raise ParamError("frame_id", f"must be a frame's index (an integer >= 0), got {frame_id!r}")
        self.tool_speed_max, self.frame_id = float(tool_speed_max), int(frame_id)
        self._v = np.zeros(3)

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(-inf, inf, xdot^+, -inf, inf)`` at the state ``given`` (its ``g[0]``, ``g[1]`` and the frame's
        Jacobian there)."""
        g = given.g
        jac = given.dynamics.tool_jacobian(g[0], self.frame_id)  # type: ignore[attr-defined]  # in needs
        v = jac.dot(g[1], self._v)
        norm = math.sqrt(v.dot(v))
        return -_INF, _INF, (_INF if norm == 0.0 else self.tool_speed_max / norm), -_INF, _INF  # NaN stays NaN


class JointTorque3:
    """The torque bounds (6) as the third-order KBE sees them: eqs. (12)-(13) from ``b1``, ``b2`` (10)-(11),
    the bits of :class:`atls.core.bounds.JointTorque`, and no jerk bound.  In a
    :class:`~atls.core.kbe3.KBE3`'s constraints it becomes its second-order KBE's (:meth:`second_order`)."""

    kind = "joint_torque"
    needs = JointTorque.needs
    order = 2

    def __init__(self, tau_min: Sequence[float], tau_max: Sequence[float]) -> None:
        self.tau_min, self.tau_max = _range("tau_min", tau_min, "tau_max", tau_max)

    def second_order(self) -> JointTorque:
        """The second-order KBE's constraint with these bounds."""
        return JointTorque(self.tau_min, self.tau_max)

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(U^-, U^+, inf, -inf, inf)`` from ``given.b1``, ``given.b2``."""
        u_min, u_max = acceleration_bounds(given.b1.tolist(), given.b2.tolist(), self.tau_min, self.tau_max)
        return u_min, u_max, _INF, -_INF, _INF


class JointVelocity3:
    """The joint-velocity bounds (7) as the third-order KBE sees them: eqs. (14)-(15) from ``Gamma'``, the bits
    of :class:`atls.core.bounds.JointVelocity`, and no jerk bound (a second-order KBE's constraint in a
    :class:`~atls.core.kbe3.KBE3`, :meth:`second_order`)."""

    kind = "joint_velocity"
    needs = JointVelocity.needs
    order = 2

    def __init__(self, qdot_min: Sequence[float], qdot_max: Sequence[float]) -> None:
        self.qdot_min, self.qdot_max = _range("qdot_min", qdot_min, "qdot_max", qdot_max)

    def second_order(self) -> JointVelocity:
        """The second-order KBE's constraint with these bounds."""
        return JointVelocity(self.qdot_min, self.qdot_max)

    def bounds3(self, given: ConstraintInput3) -> tuple[float, float, float, float, float]:
        """``(-inf, inf, xdot^+, -inf, inf)`` from ``given.g[1]``."""
        return -_INF, _INF, velocity_bound(given.g[1].tolist(), self.qdot_min, self.qdot_max), -_INF, _INF


def _builtins(registry: Registry) -> None:
    for cls in (JointTorque3, JointVelocity3, JointAcceleration, JointJerk, TorqueRate, ToolSpeed):
        registry.add(cls.kind, cls)


CONSTRAINTS = Registry("constraint", "atls.constraints", _builtins)
"""Constraints by kind: the built-ins, ``atls.constraints`` entry points, ``module:attribute`` references.
A constraint kind is a class (or factory) whose keyword parameters are the constraint's parameters and
whose objects are :class:`Constraint3`."""


class ConstraintError(AtlsError, ValueError):
    """A constraint that cannot be built: ``kind`` names it, ``param`` the parameter at fault (``None`` when
    none is), ``message`` what is wrong."""

    def __init__(self, kind: str, param: str | None, message: str) -> None:
        self.kind, self.param, self.message = kind, param, message
        where = f"{param}: " if param else ""
        super().__init__(f"constraint {kind!r}: {where}{message}")


def _check_params(kind: str, factory: Any, params: Mapping[str, Any]) -> None:
    """The parameters the factory's signature does not take, or the required ones missing, as a
    ConstraintError naming the first (a factory without a readable signature is not checked)."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return
    taken = sig.parameters.values()
    if not any(p.kind is p.VAR_KEYWORD for p in taken):
        names = [p.name for p in taken if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        for key in params:
            if key not in names:
                raise ConstraintError(kind, key, f"unknown parameter (known: {', '.join(names)})")
    for p in taken:
        if p.default is p.empty and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in params:
            raise ConstraintError(kind, p.name, "missing (a parameter without default)")


def build_constraint(kind: str, params: Mapping[str, Any]) -> Constraint3:
    """The constraint of kind ``kind`` (a built-in, an ``atls.constraints`` entry point or ``module:attribute``)
    built with the parameters ``params``.

    Raises :class:`~atls.core.registry.UnknownName` for a kind that resolves to nothing and
    :class:`ConstraintError` naming the kind and the parameter for a parameter the kind does not take,
    one missing or one its constructor refuses (:class:`~atls.core.errors.ParamError`), and naming the kind
    for any other refusal or an object that is no :class:`Constraint3`."""
    factory = CONSTRAINTS.resolve(kind)
    _check_params(kind, factory, params)
    try:
        built = factory(**params)
    except ParamError as exc:
        raise ConstraintError(kind, exc.param, exc.message) from None
    except (TypeError, ValueError) as exc:
        raise ConstraintError(kind, None, str(exc)) from None
    missing = [a for a in ("kind", "needs", "order", "bounds3") if not hasattr(built, a)]
    if missing:
        raise ConstraintError(kind, None, f"is not a constraint: it has no {', '.join(missing)}")
    return built


def from_limits(limits: Limits, *, frame_id: int | None = None, rate_margin: float = 0.0) -> tuple[Constraint3, ...]:
    """The third-order constraints ``limits`` declare, in this order: :class:`JointAcceleration` (``qddot_max``),
    :class:`JointJerk` (``qdddot_max``), :class:`TorqueRate` (``tau_rate_max``, shrunk by ``rate_margin``) and
    :class:`ToolSpeed` (``tool_speed_max`` on the Pinocchio frame ``frame_id``), each where declared (the
    torque and velocity bounds (6)-(7) are the second-order KBE's).  A ValueError when ``tool_speed_max`` is
    declared and ``frame_id`` is ``None``."""
    out: list[Constraint3] = []
    if limits.qddot_max is not None:
        out.append(JointAcceleration(limits.qddot_max))
    if limits.qdddot_max is not None:
        out.append(JointJerk(limits.qdddot_max))
    if limits.tau_rate_max is not None:
        out.append(TorqueRate(limits.tau_rate_max, margin=rate_margin))
    if limits.tool_speed_max is not None:
        if frame_id is None:
            raise ValueError("the limits declare tool_speed_max: from_limits needs the tool frame's id (frame_id)")
        out.append(ToolSpeed(limits.tool_speed_max, frame_id))
    return tuple(out)
