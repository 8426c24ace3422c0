"""The ATLS filter: discrete-time variable-structure tracker, eqs. (17)-(31).

Gerelli & Guarino Lo Bianco, "Nonlinear Variable Structure Filter for the
Online Trajectory Scaling", IEEE TIE 56(10), 2009, Sec. III.

The filter knows nothing of robots: it turns a reference ``(r_k, rdot_k)`` and
this sample's bounds into the output ``(x_k, xdot_k, u_k)`` of a double
integrator (17) whose input ``u_k`` is chosen by the sliding-mode law C
(18)-(30).  Everything is scalar arithmetic on Python floats (the per-cycle
cost matters more than vectorisation here).

Degenerate inputs, each with one defined behaviour
--------------------------------------------------
* ``v_max = +inf`` (a path point where every Gamma'_i = 0) or ``v_min = -inf``:
  no velocity bound on that side; z^+ = -inf (resp. z^- = +inf), so (26) does
  not clip on that side.
* ``v_max < v_min`` (empty velocity range): ``v_max`` is raised to ``v_min``
  (never a negative path velocity when ``v_min = 0``).
* Acceleration range that excludes zero (``u_max <= 0`` or ``u_min >= 0``,
  with ``u_min <= u_max``; gravity can do this): the law C needs
  ``U^- < 0 < U^+``, so it is evaluated with the range widened to contain zero
  by ``ZERO_MARGIN`` times the range's magnitude, and its output is clipped
  back into ``[u_min, u_max]``.  ``xddot`` never leaves ``[u_min, u_max]``.
* Infeasible acceleration range (``u_max < u_min``: no input satisfies both
  torque bounds; path tracking is lost whatever is done): ``u`` is the
  midpoint ``(u_min + u_max) / 2`` (it spreads the violation evenly over the
  two bounds), clipped so that the next velocity stays in ``[v_min, v_max]``.
  The step reports ``infeasible=True``.
* Infinite acceleration bound: capped at ``+-ACCEL_CAP``.
* NaN in a bound: that bound keeps the value it had at the previous step
  (initially: ``u_min = u_max = 0``, ``v_min = -inf``, ``v_max = +inf``, so
  the filter coasts until a finite bound arrives).
* NaN or inf in ``r`` or ``rdot``: the reference is extrapolated from the
  last finite sample at its (piecewise constant) velocity,
  ``r = r_prev + T rdot_prev``; before any finite sample it is the filter's own
  state ``(x_k, 0)``.
The output therefore never holds NaN or inf.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["ATLSFilter", "Bounds", "Sample", "ACCEL_CAP", "ZERO_MARGIN"]

ACCEL_CAP = 1e9
"""Largest acceleration magnitude the filter uses; infinite bounds are capped here."""

ZERO_MARGIN = 1e-9
"""Relative widening used when the acceleration range does not contain zero."""

_INF = math.inf


class Bounds(NamedTuple):
    """Bounds of one sample: ``u_min <= xddot <= u_max``, ``v_min <= xdot <= v_max`` (16)."""

    u_min: float
    u_max: float
    v_min: float
    v_max: float


class Sample(NamedTuple):
    """The filter output at instant k: ``x_k``, ``xdot_k`` and ``u_k = xddot_k``.

    ``infeasible`` is True when the acceleration range was empty
    (``u_max < u_min``) and the midpoint fallback was used.
    """

    x: float
    xdot: float
    xddot: float
    infeasible: bool = False


def _finite_or(value: float, fallback: float) -> float:
    return value if value == value else fallback  # NaN is the only value != itself


def control_law(
    y: float, ydot: float, rdot: float, u_min: float, u_max: float, v_min: float, v_max: float, T: float
) -> float:
    """The variable-structure law C, eqs. (18)-(30), for ``u_min < 0 < u_max``.

    ``y = x - r``, ``ydot = xdot - rdot`` with ``rdot`` already saturated by (31).
    Returns ``u_k`` in ``[u_min, u_max]``.
    """
    # eqs. (20)-(21): z^+ is the transformed upper velocity bound.
    if v_max == _INF:
        z_plus = -_INF
    else:
        zd_plus = -(v_max - rdot) / (T * u_min)
        c = math.ceil(zd_plus)
        z_plus = -c * (zd_plus - (c - 1) * 0.5)
    # eqs. (22)-(23)
    if v_min == -_INF:
        z_minus = _INF
    else:
        zd_minus = (v_min - rdot) / (T * u_max)
        c = math.ceil(-zd_minus)
        z_minus = c * (-zd_minus - (c - 1) * 0.5)
    # eq. (24); s == 0 belongs to the left side, and step 6 must use the same side.
    s = y / T + ydot * 0.5
    right = s > 0.0
    if right:
        alpha, beta = u_max, u_min
    else:
        alpha, beta = u_min, u_max
    z = abs(s) / (T * alpha)  # eq. (25)
    gamma = z_plus if z < z_plus else (z_minus if z > z_minus else z)  # eq. (26)
    abs_gamma = abs(gamma)
    m = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs_gamma)) * 0.5)  # eq. (27), a floor
    half_m1 = (m - 1) * 0.5
    if gamma > 0.0:
        zt = -gamma / m - half_m1  # eq. (28)
    elif gamma < 0.0:
        zt = -gamma / m + half_m1
    else:
        zt = 0.0
    w = ydot / (T * abs(alpha))
    if (right and w <= zt) or (not right and w >= zt):  # eq. (29)
        zdot = w
    else:
        abs_beta = abs(beta)
        zdot = ydot / (T * abs_beta) + (half_m1 + abs_gamma / m) * (alpha + beta) / abs_beta
    sigma = zdot - zt  # eq. (19)
    # eq. (18)
    if sigma >= 0.0:
        return u_min * (sigma if sigma < 1.0 else 1.0)
    return -u_max * (sigma if sigma > -1.0 else -1.0)


class ATLSFilter:
    """Minimum-time, dead-beat tracker of ``r(t)`` under time-varying bounds (17)-(31).

    >>> f = ATLSFilter(T=1e-3)
    >>> s = f.step(1.0, 0.0, Bounds(-2.0, 1.0, 0.0, 0.5))
    >>> (s.x, s.xdot, s.xddot)
    (0.0, 0.0, 1.0)

    ``step`` returns the sample for instant k and advances the state to k+1 by (17).
    The module docstring lists the behaviour on degenerate inputs.
    """

    __slots__ = ("T", "x", "xdot", "_r", "_rdot", "_have_ref", "_last")

    def __init__(self, T: float, x0: float = 0.0, xdot0: float = 0.0) -> None:
        if not isinstance(T, (int, float)) or not math.isfinite(T) or T <= 0.0:
            raise ValueError(f"T must be a finite positive sampling time, got {T!r}")
        self.T = float(T)
        self.reset(x0, xdot0)

    def reset(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        """Set the state ``(x_k, xdot_k)`` and forget the reference and bound history."""
        for name, value in (("x0", x0), ("xdot0", xdot0)):
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        self.x = float(x0)
        self.xdot = float(xdot0)
        self._r = self.x
        self._rdot = 0.0
        self._have_ref = False
        self._last = Bounds(0.0, 0.0, -_INF, _INF)

    @property
    def state(self) -> tuple[float, float]:
        """The state ``(x_k, xdot_k)`` that the next ``step`` starts from."""
        return (self.x, self.xdot)

    def step(self, r: float, rdot: float, bounds: Bounds) -> Sample:
        """One sample: law C (18)-(30) with (31), then the state update (17)."""
        T = self.T
        x = self.x
        xdot = self.xdot

        # Non-finite reference: extrapolate the last finite one (piecewise-constant rdot).
        if math.isfinite(r) and math.isfinite(rdot):
            self._have_ref = True
        elif self._have_ref:
            r = self._r + T * self._rdot
            rdot = self._rdot
        else:
            r, rdot = x, 0.0
        self._r, self._rdot = r, rdot

        last = self._last
        u_min = _finite_or(bounds[0], last[0])
        u_max = _finite_or(bounds[1], last[1])
        v_min = _finite_or(bounds[2], last[2])
        v_max = _finite_or(bounds[3], last[3])
        self._last = Bounds(u_min, u_max, v_min, v_max)
        if u_min < -ACCEL_CAP:
            u_min = -ACCEL_CAP
        elif u_min > ACCEL_CAP:
            u_min = ACCEL_CAP
        if u_max > ACCEL_CAP:
            u_max = ACCEL_CAP
        elif u_max < -ACCEL_CAP:
            u_max = -ACCEL_CAP
        if v_max < v_min:
            v_max = v_min

        # eq. (31)
        if rdot > v_max:
            rdot = v_max
        elif rdot < v_min:
            rdot = v_min

        infeasible = False
        if u_min < 0.0 < u_max:
            u = control_law(x - r, xdot - rdot, rdot, u_min, u_max, v_min, v_max, T)
        elif u_min <= u_max:
            margin = ZERO_MARGIN * max(abs(u_min), abs(u_max), 1.0)
            u = control_law(
                x - r, xdot - rdot, rdot, min(u_min, -margin), max(u_max, margin), v_min, v_max, T
            )
            u = u_min if u < u_min else (u_max if u > u_max else u)
        else:
            infeasible = True
            u = 0.5 * (u_min + u_max)
            lo = (v_min - xdot) / T
            hi = (v_max - xdot) / T
            u = lo if u < lo else (hi if u > hi else u)

        self.x = x + T * xdot + 0.5 * T * T * u  # eq. (17)
        self.xdot = xdot + T * u
        return Sample(x, xdot, u, infeasible)
