"""The kinematic bounds estimator (KBE), eqs. (9)-(15).

Turns the torque bounds (6) and joint-velocity bounds (7) into bounds on the
path acceleration ``xddot in [U^-, U^+]`` and velocity ``xdot in [0, xdot^+]``
for the current state of motion, with the measured joint state entering
``b2`` through the feedback terms of the computed-torque law (8).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from atls.filter import Bounds
from atls.paths import Path
from atls.robots import InverseDynamics, Limits

__all__ = ["CTTerms", "KBE", "shrunk_torque_range", "acceleration_bounds", "velocity_bound",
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
    (what is kept for the feedback terms and noise)."""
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
    """Eqs. (14)-(15): ``xdot^+ = min_i rho_i``; ``+inf`` when every ``Gamma'_i = 0``."""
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


def velocity_bound_along(path: Path, limits: Limits, x: np.ndarray) -> np.ndarray:
    """Eqs. (14)-(15) at each path position of ``x``: the bound ``xdot^+(x_k)`` the joint-velocity
    ``limits`` set there (recomputed from the path, so it exists for scalers that compute none)."""
    g = np.zeros((3, path.n))
    lo, hi = limits.qdot_min.tolist(), limits.qdot_max.tolist()
    out = np.empty(len(x))
    for k in range(len(x)):
        path.evaluate(float(x[k]), g)
        out[k] = velocity_bound(g[1].tolist(), lo, hi)
    return out


class KBE:
    """Eqs. (9)-(15) for one robot, path, limits and controller gains.

    ``evaluate(x, xdot, q, qdot)`` computes, with ``Gamma = Gamma(x)``:
    ``b1 = H(Gamma) Gamma'`` (10) and
    ``b2 = H Gamma'' xdot^2 + c(Gamma, Gamma' xdot) + F Gamma' xdot + g(Gamma)
    + Kp (Gamma - q) + Kv (Gamma' xdot - qdot)`` (11),
    then the bounds (13) and (15) with ``xdot^- = 0``.  ``b1``, ``b2`` and the
    path terms stay readable as attributes until the next call.

    ``torque_margin`` in [0, 1) shrinks the torque range symmetrically about
    its centre by that fraction (kept for the feedback terms and noise).
    """

    def __init__(
        self,
        dynamics: InverseDynamics,
        path: Path,
        limits: Limits,
        kp: np.ndarray,
        kv: np.ndarray,
        torque_margin: float = 0.0,
    ) -> None:
        if not 0.0 <= torque_margin < 1.0:
            raise ValueError(f"torque_margin must be in [0, 1), got {torque_margin}")
        self.dynamics = dynamics
        self.path = path
        lo, hi = shrunk_torque_range(limits, torque_margin)
        self.tau_min = lo.tolist()
        self.tau_max = hi.tolist()
        self.qdot_min = limits.qdot_min.tolist()
        self.qdot_max = limits.qdot_max.tolist()
        self.kp = np.asarray(kp, dtype=float)
        self.kv = np.asarray(kv, dtype=float)
        self.g = np.zeros((3, path.n))
        self.b1 = np.zeros(path.n)
        self.b2 = np.zeros(path.n)
        self.qdot_d = np.zeros(path.n)
        self._a = np.zeros(path.n)
        self._e = np.zeros(path.n)

    def terms(self) -> CTTerms:
        """The computed-torque terms of the last ``evaluate`` (for the controller to reuse)."""
        return CTTerms(self.g, self.qdot_d, self.b1, self.b2)

    def route(self, evaluate: Callable[[float, float, np.ndarray, np.ndarray], Bounds] | None = None,
              terms: CTTerms | None = None) -> None:
        """While a lean control cycle runs (:mod:`atls.cycle`), ``evaluate`` is its compiled
        evaluation of the same eqs. (9)-(15) (the same bits) and :meth:`terms` returns its
        buffers ``terms``; with no arguments this class's own methods are back."""
        if evaluate is None:
            self.__dict__.pop("evaluate", None)
            self.__dict__.pop("terms", None)
            return
        if terms is None:
            raise ValueError("a routed evaluate needs the terms it writes")
        self.evaluate = evaluate
        self.terms = lambda: terms

    def evaluate(self, x: float, xdot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds:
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
        u_min, u_max = acceleration_bounds(b1.tolist(), b2.tolist(), self.tau_min, self.tau_max)
        v_max = velocity_bound(g1.tolist(), self.qdot_min, self.qdot_max)
        return Bounds(u_min, u_max, 0.0, v_max)
