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
* A reference farther than ``FAR`` from x (where ``y / T`` would overflow):
  the filter heads for it at the velocity bound on its side, as fast as the
  acceleration bounds allow.
* NaN in a bound, or a velocity bound infinite on the wrong side
  (``v_min = +inf``, ``v_max = -inf``): that bound keeps the value it had at
  the previous step (initially: ``u_min = u_max = 0``, ``v_min = -inf``,
  ``v_max = +inf``, so the filter coasts until a finite bound arrives).
* An acceleration bound of magnitude below ``U_TINY`` counts as zero (the
  range-excludes-zero rule applies): ``T U`` would underflow.
* NaN or inf in ``r`` or ``rdot``: the reference is extrapolated from the
  last finite sample at its (piecewise constant) velocity,
  ``r = r_prev + T rdot_prev``; before any finite sample it is the filter's own
  state ``(x_k, 0)``.
The output therefore never holds NaN or inf.
"""

from __future__ import annotations

import math
import numbers
import os
from typing import NamedTuple

__all__ = ["ATLSFilter", "Bounds", "Sample", "ACCEL_CAP", "ZERO_MARGIN", "U_TINY", "FAR", "control_law",
           "PyCore", "IMPLEMENTATION"]

ACCEL_CAP = 1e9
"""Largest acceleration magnitude the filter uses; infinite bounds are capped here."""

ZERO_MARGIN = 1e-9
"""Relative widening used when the acceleration range does not contain zero."""

U_TINY = 1e-100
"""Acceleration bounds of smaller magnitude are treated as zero."""

FAR = 1e100
"""Beyond this distance from x a reference counts as infinitely far."""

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




def control_law(
    y: float, ydot: float, rdot: float, u_min: float, u_max: float, v_min: float, v_max: float, T: float
) -> float:
    """The variable-structure law C, eqs. (18)-(30), for ``u_min < 0 < u_max``.

    ``y = x - r``, ``ydot = xdot - rdot`` with ``rdot`` already saturated by (31).
    Returns ``u_k`` in ``[u_min, u_max]``.
    """
    if y > FAR or y < -FAR:
        # so far that only cruising at the velocity bound toward r makes sense
        v = v_min if y > 0.0 else v_max
        u = (v - (ydot + rdot)) / T
        return u_min if u < u_min else (u_max if u > u_max else u)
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


class PyCore:
    """The filter's state and step in pure Python (the reference implementation).

    :mod:`atls._cfilter` holds the same arithmetic in C, operation for operation
    (the tests check that both give identical bits); :class:`ATLSFilter` uses
    the C core when it is built, this one otherwise.
    """

    __slots__ = ("T", "x", "xdot", "_r", "_rdot", "_have_ref", "_l0", "_l1", "_l2", "_l3")

    def __init__(self, T: float, x0: float, xdot0: float, sample_type=None) -> None:
        self.T = T
        self.reset(x0, xdot0)

    def reset(self, x0: float, xdot0: float) -> None:
        self.x = x0
        self.xdot = xdot0
        self._r = x0
        self._rdot = 0.0
        self._have_ref = False
        self._l0, self._l1, self._l2, self._l3 = 0.0, 0.0, -_INF, _INF

    def step(self, r: float, rdot: float, bounds: Bounds) -> Sample:
        T = self.T
        x = self.x
        xdot = self.xdot
        r = float(r)
        rdot = float(rdot)

        # Non-finite reference: extrapolate the last finite one (piecewise-constant rdot).
        if -_INF < r < _INF and -_INF < rdot < _INF:
            self._have_ref = True
        elif self._have_ref:
            r = self._r + T * self._rdot
            rdot = self._rdot
        else:
            r, rdot = x, 0.0
        self._r, self._rdot = r, rdot

        b0, b1, b2, b3 = bounds
        u_min = self._l0 = float(b0) if b0 == b0 else self._l0  # NaN: keep the last value
        u_max = self._l1 = float(b1) if b1 == b1 else self._l1
        v_min = self._l2 = float(b2) if -_INF <= b2 < _INF else self._l2  # NaN or +inf
        v_max = self._l3 = float(b3) if -_INF < b3 <= _INF else self._l3  # NaN or -inf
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
        if u_min < -U_TINY and u_max > U_TINY:
            u = control_law(x - r, xdot - rdot, rdot, u_min, u_max, v_min, v_max, T)
        elif u_min <= u_max:
            a = abs(u_min)
            b = abs(u_max)
            margin = ZERO_MARGIN * (a if a > b else b)
            if margin < ZERO_MARGIN:
                margin = ZERO_MARGIN
            lo = u_min if u_min < -margin else -margin
            hi = u_max if u_max > margin else margin
            u = control_law(x - r, xdot - rdot, rdot, lo, hi, v_min, v_max, T)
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


try:
    if os.environ.get("ATLS_PURE_PYTHON"):
        raise ImportError("ATLS_PURE_PYTHON is set")
    from atls._cfilter import Core as _Core

    IMPLEMENTATION = "C"
except ImportError:
    _Core = PyCore
    IMPLEMENTATION = "Python"


def _real(name: str, value) -> float:
    """``value`` as a float when it is a finite real number (numpy scalars included)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


class ATLSFilter:
    """Minimum-time, dead-beat tracker of ``r(t)`` under time-varying bounds (17)-(31).

    >>> f = ATLSFilter(T=1e-3)
    >>> s = f.step(1.0, 0.0, Bounds(-2.0, 1.0, 0.0, 0.5))
    >>> (s.x, s.xdot, s.xddot)
    (0.0, 0.0, 1.0)

    ``step(r, rdot, bounds)`` returns the sample for instant k and advances the
    state to k+1 by (17); ``x``, ``xdot`` and ``state`` read the state,
    ``reset`` sets it.  The module docstring lists the behaviour on degenerate
    inputs.  ``implementation`` is ``"C"`` (the compiled core, the default when
    built) or ``"Python"``.
    """

    def __init__(self, T: float, x0: float = 0.0, xdot0: float = 0.0, *, pure_python: bool = False) -> None:
        ok = isinstance(T, numbers.Real) and not isinstance(T, bool) and math.isfinite(T) and T > 0
        if not ok:
            raise ValueError(f"T must be a finite positive sampling time, got {T!r}")
        t = float(T)
        self.T = t
        core = PyCore if pure_python else _Core
        self.implementation = "Python" if core is PyCore else "C"
        self._core = core(t, _real("x0", x0), _real("xdot0", xdot0), Sample)
        # the core's step, bound once: no Python frame between the caller and the core
        self.step = self._core.step

    def reset(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        """Set the state ``(x_k, xdot_k)`` and forget the reference and bound history."""
        self._core.reset(_real("x0", x0), _real("xdot0", xdot0))

    @property
    def x(self) -> float:
        return self._core.x

    @property
    def xdot(self) -> float:
        return self._core.xdot

    @property
    def state(self) -> tuple[float, float]:
        """The state ``(x_k, xdot_k)`` that the next ``step`` starts from."""
        return (self._core.x, self._core.xdot)

    def step(self, r: float, rdot: float, bounds: Bounds) -> Sample:  # replaced per instance
        """One sample: law C (18)-(30) with (31), then the state update (17)."""
        return self._core.step(r, rdot, bounds)
