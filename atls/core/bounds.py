"""The kinematic bounds estimator (KBE), eqs. (9)-(15).

Turns its constraints, a tuple of :class:`Constraint` objects (today the torque bounds (6) and
joint-velocity bounds (7)), into bounds on the path acceleration ``xddot in [U^-, U^+]`` and
velocity ``xdot in [0, xdot^+]`` for the current state of motion, with the measured joint state entering
``b2`` through the feedback terms of the computed-torque law (8).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple, Protocol

import numpy as np

from atls.core.dynamics import Dynamics, Limits
from atls.core.filter import Bounds
from atls.core.paths import GeometricPath

__all__ = ["CTTerms", "KBE", "Constraint", "ConstraintInput", "JointTorque", "JointVelocity", "Evaluator",
           "ReferenceEvaluator", "intersect", "lower_bound", "upper_bound", "shrunk_torque_range",
           "acceleration_bounds", "velocity_bound",
           "velocity_bound_along"]

_INF = math.inf


class CTTerms(NamedTuple):
    """Terms of the computed-torque law already evaluated at this sample's ``(x, xdot)``
    and measured state: ``g = [Gamma, Gamma', Gamma'']``, ``qdot_d = Gamma' xdot``,
    and ``b1``, ``b2`` of eqs. (10)-(11), so that (8) is ``tau = b1 xddot + b2`` (9)."""

    g: np.ndarray
    qdot_d: np.ndarray
    b1: np.ndarray
    b2: np.ndarray


def shrunk_torque_range(limits: Limits, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The torque range (6) shrunk about its centre by the fraction ``margin`` in [0, 1)
    (what is kept for the feedback terms and noise).

    ``limits``: the robot's :class:`~atls.core.dynamics.Limits`, whose ``tau_min``, ``tau_max`` [N m,
    one per joint] are shrunk.  Returns ``(tau_min, tau_max)``, two new arrays of shape ``(n,)`` [N m];
    ValueError when ``margin`` is outside [0, 1)."""
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin must be in [0, 1), got {margin}")
    mid = 0.5 * (limits.tau_max + limits.tau_min)
    half = 0.5 * (limits.tau_max - limits.tau_min) * (1.0 - margin)
    return mid - half, mid + half


def acceleration_bounds(
    b1: list[float], b2: list[float], tau_min: list[float], tau_max: list[float]
) -> tuple[float, float]:
    """Eqs. (12)-(13): ``(U^-, U^+)`` such that ``tau_min <= b1 xddot + b2 <= tau_max``.

    ``phi_i``/``psi_i`` are the upper/lower bounds from joint i; a joint with
    ``b1_i = 0`` gives ``+-inf``.  ``U^+ < U^-`` means no feasible acceleration.
    A joint with ``b1_i = 0`` whose ``b2_i`` is already outside its torque
    range makes every acceleration infeasible: ``(inf, -inf)``.
    A NaN in ``b1`` or ``b2`` (a NaN measurement) gives ``(nan, nan)``, which
    the filter answers by keeping the previous sample's bounds.
    """
    u_max = _INF
    u_min = -_INF
    for b1i, b2i, lo, hi in zip(b1, b2, tau_min, tau_max):
        if b1i != b1i or b2i != b2i:
            return math.nan, math.nan
        if b1i > 0.0:
            phi = (hi - b2i) / b1i
            psi = (lo - b2i) / b1i
        elif b1i < 0.0:
            phi = (lo - b2i) / b1i
            psi = (hi - b2i) / b1i
        else:
            if b2i < lo or b2i > hi:
                return _INF, -_INF
            continue
        if phi < u_max:
            u_max = phi
        if psi > u_min:
            u_min = psi
    return u_min, u_max


def velocity_bound(g1: list[float], qdot_min: list[float], qdot_max: list[float]) -> float:
    """Eqs. (14)-(15): ``xdot^+ = min_i rho_i``; ``+inf`` when every ``Gamma'_i = 0``.

    ``g1``: ``Gamma'(x)``, one entry per joint [joint units per path unit]; ``qdot_min``, ``qdot_max``:
    the joint-velocity bounds (7) [joint units/s].  ``rho_i`` is ``qdot_max_i / Gamma'_i`` where
    ``Gamma'_i > 0``, ``qdot_min_i / Gamma'_i`` where ``Gamma'_i < 0``.  Returns ``xdot^+`` [path units/s]."""
    v_max = _INF
    for gi, lo, hi in zip(g1, qdot_min, qdot_max):
        if gi > 0.0:
            rho = hi / gi
        elif gi < 0.0:
            rho = lo / gi
        else:
            continue
        if rho < v_max:
            v_max = rho
    return v_max


def velocity_bound_along(path: GeometricPath, limits: Limits, x: np.ndarray) -> np.ndarray:
    """Eqs. (14)-(15) at each path position of ``x``: the bound ``xdot^+(x_k)`` the joint-velocity
    ``limits`` set there (recomputed from the path, so it exists for scalers that compute none)."""
    g = np.zeros((3, path.n))
    lo, hi = limits.qdot_min.tolist(), limits.qdot_max.tolist()
    out = np.empty(len(x))
    for k in range(len(x)):
        path.evaluate(float(x[k]), g)
        out[k] = velocity_bound(g[1].tolist(), lo, hi)
    return out


class ConstraintInput(Protocol):
    """What a constraint reads at one evaluation (an evaluator is one, read in place: no copy a call):
    the state ``(x, xdot)``, the measured ``q``, ``qdot``, the computed-torque terms (9)-(11) there
    (``g``, ``qdot_d``, ``b1``, ``b2``) and the KBE's dynamics model, for the constraints to come
    (acceleration, jerk, torque rate, tool speed) that ask it for more (RNEA derivatives, frame
    Jacobians: each names what it needs in ``needs``, checked when the KBE is built)."""

    x: float
    xdot: float
    q: np.ndarray
    qdot: np.ndarray
    g: np.ndarray
    qdot_d: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    dynamics: Dynamics


class Constraint(Protocol):
    """One constraint the KBE turns into path bounds: ``bounds(given)`` is its ``(U^-, U^+, xdot^+)``
    (``-inf``, ``+inf``, ``+inf`` for what it does not bound; NaN: unknown, kept by the filter).

    ``kind`` names it (the lean cycle's kernel computes the kinds it knows itself, see
    :mod:`atls.sim.cycle`); ``needs`` are the dynamics methods it calls."""

    kind: str
    needs: frozenset[str]

    def bounds(self, given: ConstraintInput) -> tuple[float, float, float]:
        """``(U^- [path units/s^2], U^+ [path units/s^2], xdot^+ [path units/s])`` this constraint allows at
        the state of motion ``given`` (read in place, not kept)."""
        ...


class JointTorque:
    """The torque bounds (6) through (9): eqs. (12)-(13)."""

    kind = "joint_torque"
    needs = frozenset({"tau", "inertia_times"})

    def __init__(self, tau_min: list[float], tau_max: list[float]) -> None:
        self.tau_min, self.tau_max = tau_min, tau_max

    def bounds(self, given: ConstraintInput) -> tuple[float, float, float]:
        """``(U^-, U^+, +inf)``: eqs. (12)-(13) from ``given.b1``, ``given.b2`` (eqs. (10)-(11) at the state
        ``given``) and this constraint's ``tau_min``, ``tau_max`` [N m]; ``U^-``, ``U^+`` in path units/s^2
        (see :func:`acceleration_bounds` for the infeasible and NaN cases)."""
        return acceleration_bounds(given.b1.tolist(), given.b2.tolist(), self.tau_min, self.tau_max) + (_INF,)


class JointVelocity:
    """The joint-velocity bounds (7): eqs. (14)-(15)."""

    kind = "joint_velocity"
    needs: frozenset[str] = frozenset()

    def __init__(self, qdot_min: list[float], qdot_max: list[float]) -> None:
        self.qdot_min, self.qdot_max = qdot_min, qdot_max

    def bounds(self, given: ConstraintInput) -> tuple[float, float, float]:
        """``(-inf, +inf, xdot^+)``: eqs. (14)-(15) from ``given.g[1]`` (``Gamma'`` at the state ``given``)
        and this constraint's ``qdot_min``, ``qdot_max`` [joint units/s]; ``xdot^+`` in path units/s."""
        return -_INF, _INF, velocity_bound(given.g[1].tolist(), self.qdot_min, self.qdot_max)


def lower_bound(a: float, b: float) -> float:
    """The larger lower bound, NaN kept (an unknown bound stays unknown)."""
    return a if a != a or a >= b else b


def upper_bound(a: float, b: float) -> float:
    """The smaller upper bound, NaN kept."""
    return a if a != a or a <= b else b


def intersect(parts: list[tuple[float, float, float]]) -> Bounds:
    """The bounds every constraint allows: ``max U^-``, ``min U^+``, ``min xdot^+``, with ``xdot^- = 0``
    (a constraint's ``+-inf`` leaves the others' bits unchanged).

    ``parts``: one ``(U^- [path units/s^2], U^+ [path units/s^2], xdot^+ [path units/s])`` per constraint,
    at least one (a NaN stays NaN: an unknown bound, kept by the filter).  Returns the :class:`Bounds`
    ``(max U^-, min U^+, 0.0, min xdot^+)``."""
    u_min, u_max, v_max = parts[0]
    for lo, hi, v in parts[1:]:
        u_min, u_max, v_max = lower_bound(u_min, lo), upper_bound(u_max, hi), upper_bound(v_max, v)
    return Bounds(u_min, u_max, 0.0, v_max)


class Evaluator(Protocol):
    """How a KBE evaluates (9)-(15): ``evaluate`` the bounds at ``(x, xdot)`` and the measured state,
    ``terms`` the computed-torque terms of the last ``evaluate``.  :class:`ReferenceEvaluator` is numpy's;
    the lean control cycle's is the same bits through its C kernel (:mod:`atls.sim.cycle`)."""

    def evaluate(self, x: float, xdot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds:
        """The :class:`Bounds` of eqs. (13), (15) at the path position ``x`` [path units] and velocity
        ``xdot`` [path units/s], with the measured joint positions ``q`` [joint units] and velocities
        ``qdot`` [joint units/s] (shape ``(n,)``) in the feedback terms of (11); ``v_min`` is 0."""
        ...

    def terms(self) -> CTTerms:
        """The computed-torque terms (9)-(11) of the last :meth:`evaluate` (valid until the next one)."""
        ...


class ReferenceEvaluator:
    """Eqs. (10)-(11) by the dynamics model and numpy, then each constraint's bounds, intersected
    (the evaluator is the constraints' :class:`ConstraintInput`)."""

    def __init__(self, dynamics: Dynamics, path: GeometricPath, kp: np.ndarray, kv: np.ndarray,
                 constraints: tuple[Constraint, ...]) -> None:
        self.dynamics, self.path, self.kp, self.kv, self.constraints = dynamics, path, kp, kv, constraints
        self._first, self._others = constraints[0], constraints[1:]  # split once, not at each sample
        self.g = np.zeros((3, path.n))
        self.b1 = np.zeros(path.n)
        self.b2 = np.zeros(path.n)
        self.qdot_d = np.zeros(path.n)
        self.x = self.xdot = 0.0
        self.q, self.qdot = np.zeros(path.n), np.zeros(path.n)
        self._a = np.zeros(path.n)
        self._e = np.zeros(path.n)

    def terms(self) -> CTTerms:
        """The terms of the last :meth:`evaluate`: ``g = [Gamma, Gamma', Gamma'']`` (shape ``(3, n)``),
        ``qdot_d`` [joint units/s], ``b1``, ``b2`` [N m] of eqs. (10)-(11) (this evaluator's arrays, not copies)."""
        return CTTerms(self.g, self.qdot_d, self.b1, self.b2)

    def evaluate(self, x: float, xdot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds:
        """Eqs. (10)-(11) at the path position ``x`` [path units] and velocity ``xdot`` [path units/s],
        with the measured joint positions ``q`` [joint units] and velocities ``qdot`` [joint units/s]
        (shape ``(n,)``) in the feedback ``Kp (Gamma - q) + Kv (Gamma' xdot - qdot)``, then each constraint's
        bounds, intersected: returns ``Bounds(max U^-, min U^+, 0.0, min xdot^+)``."""
        g = self.path.evaluate(x, self.g)
        g0, g1, g2 = g[0], g[1], g[2]
        v, a, e = self.qdot_d, self._a, self._e
        b1 = self.dynamics.inertia_times(g0, g1)  # eq. (10)
        np.multiply(g1, xdot, out=v)
        np.multiply(g2, xdot * xdot, out=a)
        b2 = self.dynamics.tau(g0, v, a)  # eq. (11), the model terms
        np.subtract(g0, q, out=e)
        e *= self.kp
        b2 += e  # + Kp e
        np.subtract(v, qdot, out=e)
        e *= self.kv
        b2 += e  # + Kv edot
        self.b1, self.b2 = b1, b2
        self.x, self.xdot, self.q, self.qdot = x, xdot, q, qdot  # what the constraints read (ConstraintInput)
        u_min, u_max, v_max = self._first.bounds(self)  # intersect(), inline: this runs once a sample
        for c in self._others:
            lo, hi, w = c.bounds(self)
            u_min, u_max, v_max = lower_bound(u_min, lo), upper_bound(u_max, hi), upper_bound(v_max, w)
        return Bounds(u_min, u_max, 0.0, v_max)


class KBE:
    """Eqs. (9)-(15) for one robot, path, limits and controller gains.

    ``evaluate(x, xdot, q, qdot)`` computes, with ``Gamma = Gamma(x)``:
    ``b1 = H(Gamma) Gamma'`` (10) and
    ``b2 = H Gamma'' xdot^2 + c(Gamma, Gamma' xdot) + F Gamma' xdot + g(Gamma)
    + Kp (Gamma - q) + Kv (Gamma' xdot - qdot)`` (11),
    then the bounds of each of its ``constraints``, intersected: today the torque bounds (13)
    (:class:`JointTorque`) and the velocity bound (15) (:class:`JointVelocity`), with ``xdot^- = 0``.
    ``b1``, ``b2`` and the path terms stay readable as attributes until the next call.

    ``torque_margin`` in [0, 1) shrinks the torque range symmetrically about
    its centre by that fraction (kept for the feedback terms and noise).
    ``constraints`` (default: those two, from ``limits`` and ``torque_margin``) replaces the list.

    The evaluator is fixed when the KBE is built: :class:`ReferenceEvaluator` unless ``evaluator``
    (given the KBE, it returns the :class:`Evaluator` to use) says otherwise; :meth:`using` builds
    the same KBE with another evaluator (the lean control cycle's, for a run).
    """

    def __init__(
        self,
        dynamics: Dynamics,
        path: GeometricPath,
        limits: Limits,
        kp: np.ndarray,
        kv: np.ndarray,
        torque_margin: float = 0.0,
        *,
        constraints: tuple[Constraint, ...] | None = None,
        evaluator: Callable[["KBE"], Evaluator] | None = None,
    ) -> None:
        if not 0.0 <= torque_margin < 1.0:
            raise ValueError(f"torque_margin must be in [0, 1), got {torque_margin}")
        self.dynamics = dynamics
        self.path = path
        self.limits, self.torque_margin = limits, torque_margin
        lo, hi = shrunk_torque_range(limits, torque_margin)
        self.tau_min = lo.tolist()
        self.tau_max = hi.tolist()
        self.qdot_min = limits.qdot_min.tolist()
        self.qdot_max = limits.qdot_max.tolist()
        self.kp = np.asarray(kp, dtype=float)
        self.kv = np.asarray(kv, dtype=float)
        if constraints is None:
            constraints = (JointTorque(self.tau_min, self.tau_max), JointVelocity(self.qdot_min, self.qdot_max))
        if not constraints:
            raise ValueError("a KBE needs at least one constraint")
        self.constraints: tuple[Constraint, ...] = tuple(constraints)
        missing = sorted(n for c in self.constraints for n in c.needs if not callable(getattr(dynamics, n, None)))
        if missing:
            raise TypeError(f"the KBE's dynamics model has no {', '.join(missing)} (its constraints need them)")
        self.evaluator: Evaluator = (evaluator(self) if evaluator is not None else
                                     ReferenceEvaluator(dynamics, path, self.kp, self.kv, self.constraints))
        # bound once, here: a call costs no extra Python frame, and nothing rebinds them later
        self.evaluate = self.evaluator.evaluate
        self.terms = self.evaluator.terms

    def using(self, evaluator: Callable[["KBE"], Evaluator]) -> "KBE":
        """This KBE (same model, path, limits, gains and margin) with the evaluator ``evaluator(kbe)``."""
        return KBE(self.dynamics, self.path, self.limits, self.kp, self.kv, self.torque_margin,
                   constraints=self.constraints, evaluator=evaluator)

    def kinds(self) -> tuple[str, ...]:
        """The kinds of its constraints, in order (what a compiled evaluator checks it computes)."""
        return tuple(c.kind for c in self.constraints)

    @property
    def g(self) -> np.ndarray:
        """``[Gamma(x), Gamma'(x), Gamma''(x)]`` at the last ``evaluate``'s ``x``: shape ``(3, n)``, in joint
        units, per path unit and per path unit squared."""
        return self.terms().g

    @property
    def b1(self) -> np.ndarray:
        """``b1 = H(Gamma) Gamma'`` (10) of the last ``evaluate``: shape ``(n,)``, N m per path unit/s^2."""
        return self.terms().b1

    @property
    def b2(self) -> np.ndarray:
        """``b2`` (11) of the last ``evaluate``, model and feedback terms: shape ``(n,)``, N m."""
        return self.terms().b2

    @property
    def qdot_d(self) -> np.ndarray:
        """The desired joint velocity ``Gamma'(x) xdot`` (3) of the last ``evaluate``: shape ``(n,)``,
        joint units/s."""
        return self.terms().qdot_d

    def terms(self) -> CTTerms:  # replaced per instance by the evaluator's, at construction
        """The computed-torque terms of the last ``evaluate`` (for the controller to reuse)."""
        return self.evaluator.terms()

    def evaluate(self, x: float, xdot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds:  # as ``terms``
        """The bounds (13), (15) at ``(x, xdot)`` and the measured ``q``, ``qdot``."""
        return self.evaluator.evaluate(x, xdot, q, qdot)
