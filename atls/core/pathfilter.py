"""What every path filter shares: bound conditioning, zero-range widening, the
midpoint fallback, the velocity guard, the reference hold and the state update (17).

Gerelli & Guarino Lo Bianco, IEEE TIE 56(10), 2009, Sec. III.  A path filter
turns one sample's bounds (13), (15) and a reference ``(r_k, rdot_k)`` into the
input ``u_k`` of the double integrator (17).  The ATLS filter
(:mod:`atls.core.filter`) and the online peers (``symmetric``, ``ruckig``,
``dahl_nielsen``) differ only in the law that picks ``u_k``; the rest is here,
written once.  ``atls/core/_cfilter.c`` mirrors these functions operation for
operation (the tests prove identical bits), so a change here is a change there.
:func:`rest_to_rest_min_steps` is the exact discrete minimum of a move, the
oracle of the minimum-time claims.

The limits of the arithmetic, each with one defined behaviour
-------------------------------------------------------------
========================  ========  ==================================================
constant                  value     behaviour
========================  ========  ==================================================
``ACCEL_CAP``             1e9       an infinite acceleration bound stands for
                                    ``+-max(ACCEL_CAP, M)``, ``M`` the larger magnitude
                                    of the sample's finite acceleration bounds
``ACCEL_LIMIT``           1e30      finite acceleration bounds beyond it are clipped to
                                    it; ``|u_k| <= ACCEL_LIMIT`` always
``U_TINY``                1e-100    an acceleration bound of smaller magnitude counts
                                    as zero (``T U`` would underflow)
``ZERO_MARGIN``           1e-9      relative widening of a range that excludes zero
``V_LIMIT``               1e100     a finite velocity bound beyond it counts as
                                    infinite; ``|rdot|`` is clipped to it
``STATE_LIMIT``           1e100     ``|x0|, |xdot0|`` above it are refused (ValueError)
``T_MIN``, ``T_MAX``      1e-9, 1e3 the sampling times accepted (ValueError outside)
``VEL_RTOL``              1e-12     the velocity guard acts on a next velocity beyond a
                                    bound by more than this, relative
``FAR``                   1e100     a reference farther from x is headed for at the
                                    velocity bound (``y / T`` would overflow)
========================  ========  ==================================================

Within these limits no intermediate quantity of the filters overflows: the
output never holds NaN or inf (``atls.core.filter`` gives the argument).
"""

from __future__ import annotations

import math
from fractions import Fraction

__all__ = [
    "ACCEL_CAP", "ACCEL_LIMIT", "U_TINY", "ZERO_MARGIN", "V_LIMIT", "STATE_LIMIT", "T_MIN", "T_MAX", "VEL_RTOL",
    "FAR", "clip", "two_sum", "accel_bound", "accel_range", "zero_margin", "widen_to_zero", "midpoint_input",
    "keep_velocity", "far_input", "BoundConditioner", "ReferenceHold", "PathState", "CompensatedState", "StateReadout",
    "rest_to_rest_min_steps",
]

ACCEL_CAP = 1e9
"""The magnitude an infinite acceleration bound stands for (at least; see :func:`accel_range`)."""

ACCEL_LIMIT = 1e30
"""Finite acceleration bounds are clipped into ``[-ACCEL_LIMIT, ACCEL_LIMIT]``; so is every ``u_k``."""

U_TINY = 1e-100
"""Acceleration bounds of smaller magnitude count as zero."""

ZERO_MARGIN = 1e-9
"""Relative widening used when the acceleration range does not contain zero."""

V_LIMIT = 1e100
"""Finite velocity bounds beyond ``+-V_LIMIT`` count as infinite; ``|rdot|`` is clipped to it."""

STATE_LIMIT = 1e100
"""Largest ``|x0|`` and ``|xdot0|`` a filter accepts."""

T_MIN = 1e-9
"""Smallest sampling time accepted."""

T_MAX = 1e3
"""Largest sampling time accepted."""

VEL_RTOL = 1e-12
"""The velocity guard acts when ``xdot_{k+1}`` leaves a bound by more than
``VEL_RTOL (|xdot_k| + |rdot_k| + |T u_k|)``, far above the few ulps by which law C lands
on a bound in ordinary ranges, so that it never changes those steps."""

FAR = 1e100
"""Beyond this distance from x a reference counts as infinitely far (:func:`far_input`)."""

_INF = math.inf


def clip(v: float, lo: float, hi: float) -> float:
    """``v`` clipped into ``[lo, hi]`` (``lo <= hi``)."""
    return lo if v < lo else (hi if v > hi else v)


def two_sum(a: float, b: float) -> tuple[float, float]:
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth's TwoSum).

    It needs round-to-nearest and no fused multiply-add or reassociation
    (the C core is compiled with ``-ffp-contract=off``).
    """
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def accel_bound(u: float) -> float:
    """One acceleration bound's magnitude rules: ``|u| < U_TINY`` counts as zero (its
    sign kept), a finite ``|u| > ACCEL_LIMIT`` is clipped to ``ACCEL_LIMIT``; infinities pass."""
    if -U_TINY < u < U_TINY:
        return u * 0.0
    if ACCEL_LIMIT < u < _INF:
        return ACCEL_LIMIT
    if -_INF < u < -ACCEL_LIMIT:
        return -ACCEL_LIMIT
    return u


def accel_range(u_min: float, u_max: float) -> tuple[float, float]:
    """The acceleration range (13) ``[u_min, u_max]`` [path units/s^2] as the laws use it (returned
    as a pair): :func:`accel_bound` on each bound,
    then an infinite bound stands for ``+-max(ACCEL_CAP, M)``, ``M`` the larger magnitude
    of the finite bounds, so that it is never tighter than the other bound
    (``[1e12, inf]`` stays feasible) and both ends are finite.  Never NaN in, never NaN out.
    """
    if -ACCEL_LIMIT <= u_min <= -U_TINY and U_TINY <= u_max <= ACCEL_LIMIT:
        return u_min, u_max  # the ordinary case, where every rule below leaves the bounds alone
    u_min = accel_bound(u_min)
    u_max = accel_bound(u_max)
    big = ACCEL_CAP
    if -_INF < u_min < _INF and abs(u_min) > big:
        big = abs(u_min)
    if -_INF < u_max < _INF and abs(u_max) > big:
        big = abs(u_max)
    if u_min == _INF:
        u_min = big
    elif u_min == -_INF:
        u_min = -big
    if u_max == _INF:
        u_max = big
    elif u_max == -_INF:
        u_max = -big
    return u_min, u_max


def zero_margin(u_min: float, u_max: float) -> float:
    """``ZERO_MARGIN`` times the larger magnitude of the range ``[u_min, u_max]`` [path units/s^2],
    at least ``ZERO_MARGIN``."""
    a = abs(u_min)
    b = abs(u_max)
    margin = ZERO_MARGIN * (a if a > b else b)
    return ZERO_MARGIN if margin < ZERO_MARGIN else margin


def widen_to_zero(u_min: float, u_max: float) -> tuple[float, float]:
    """A range that excludes zero (``u_max <= 0`` or ``u_min >= 0``; gravity does this),
    widened to ``[-margin, ...]`` or ``[..., margin]``: the laws need ``U^- < 0 < U^+``
    (24)-(29).  The caller clips the law's output back into ``[u_min, u_max]``."""
    margin = zero_margin(u_min, u_max)
    lo = u_min if u_min < -margin else -margin
    hi = u_max if u_max > margin else margin
    return lo, hi


def midpoint_input(u_min: float, u_max: float, xdot: float, v_min: float, v_max: float, T: float) -> float:
    """The answer to an empty acceleration range (``u_max < u_min``: no input meets both
    torque bounds (12), tracking is lost whatever is done): the midpoint, which spreads the
    violation evenly over the two bounds, clipped so that ``xdot_{k+1}`` (17) stays in
    ``[v_min, v_max]``, and never beyond ``+-ACCEL_LIMIT`` (the clip ``(v - xdot)/T`` is
    unbounded for a huge velocity bound)."""
    u = 0.5 * (u_min + u_max)
    lo = (v_min - xdot) / T
    hi = (v_max - xdot) / T
    u = lo if u < lo else (hi if u > hi else u)
    return -ACCEL_LIMIT if u < -ACCEL_LIMIT else (ACCEL_LIMIT if u > ACCEL_LIMIT else u)


def keep_velocity(u: float, xdot: float, rdot: float, u_min: float, u_max: float, v_min: float, v_max: float,
                  T: float) -> float:
    """Requirement 3 of Problem 2 made unconditional: a step never takes ``xdot_{k+1} =
    xdot_k + T u`` (17) beyond a velocity bound, and beyond ``xdot_k``, by more than
    ``VEL_RTOL (|xdot_k| + |rdot_k| + |T u|)``, unless ``u`` is the acceleration bound that
    pushes toward the range.  (The law works on ``ydot = xdot - rdot``, so its landing is
    good to the rounding of the larger of those, ``rdot`` the reference velocity after (31).)
    ``[u_min, u_max]``: the acceleration range [path units/s^2]; ``[v_min, v_max]``: the velocity
    range [path units/s]; ``T``: the sample time [s].  Returns the input [path units/s^2].

    Law C lands ``xdot`` on a bound in one step (R1 -> R2, eq. 47); with acceleration bounds
    far apart (an infinite bound capped at ``ACCEL_CAP`` against a bound of 1e-8) the term
    ``(alpha + beta)/|beta|`` of (29) cancels catastrophically and the landing misses by
    orders of magnitude.  Then, and only then, ``u`` is replaced by the input that lands
    exactly, kept inside ``[u_min, u_max]``.  A velocity already outside by rounding (an
    ulp below ``v_min = 0``) that the step does not push further out is left to the law.
    """
    nxt = xdot + T * u
    if v_min <= nxt <= v_max:
        return u
    tol = VEL_RTOL * (abs(xdot) + abs(rdot) + abs(T * u))
    if nxt > (v_max if v_max > xdot else xdot) + tol:
        g = (v_max - xdot) / T
    elif nxt < (v_min if v_min < xdot else xdot) - tol:
        g = (v_min - xdot) / T
    else:
        return u
    return u_min if g < u_min else (u_max if g > u_max else g)


def far_input(y: float, ydot: float, rdot: float, u_min: float, u_max: float, v_min: float, v_max: float,
              T: float) -> float:
    """The input toward a reference farther than ``FAR`` (``|y| > FAR``, ``y = x - r``), where
    the laws' normalisation ``y / (T^2 U)`` (25) would overflow: head for it at the velocity
    bound on its side, as fast as ``[u_min, u_max]`` allows (all a minimum-time law does
    that far away).  ``ydot = xdot - rdot``; ``[u_min, u_max]`` the acceleration range [path units/s^2],
    ``[v_min, v_max]`` the velocity range [path units/s], ``T`` the sample time [s].  Returns the
    input [path units/s^2]."""
    v = v_min if y > 0.0 else v_max
    u = (v - (ydot + rdot)) / T
    return u_min if u < u_min else (u_max if u > u_max else u)


class BoundConditioner:
    """One sample's bounds (13), (15) conditioned as every path filter needs them.

    Explicit state: the last accepted value of each bound (initially ``u = 0``, ``v`` in
    ``(-inf, inf)``: coast until a finite bound arrives).  ``__call__(u_min, u_max, v_min,
    v_max)`` takes floats and returns the bounds the law uses:

    * NaN keeps the previous value; so does a velocity bound infinite on the wrong side
      (``v_min = +inf``, ``v_max = -inf``); a finite velocity bound beyond ``+-V_LIMIT``
      counts as the infinity of its sign (so ``v_min = 1e306`` is wrong-side infinite);
    * acceleration bounds by :func:`accel_range` (tiny counts as zero, caps, infinities);
    * ``v_max < v_min`` (empty velocity range): ``v_max`` is raised to ``v_min``.
    """

    __slots__ = ("u_min", "u_max", "v_min", "v_max")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the last bounds (before a new run)."""
        self.u_min, self.u_max, self.v_min, self.v_max = 0.0, 0.0, -_INF, _INF

    def __call__(self, u_min: float, u_max: float, v_min: float, v_max: float) -> tuple[float, float, float, float]:
        if u_min == u_min:
            self.u_min = u_min
        if u_max == u_max:
            self.u_max = u_max
        if v_min < V_LIMIT:  # NaN, +inf and huge positive lower bounds fail this test
            self.v_min = -_INF if v_min <= -V_LIMIT else v_min
        if v_max > -V_LIMIT:
            self.v_max = _INF if v_max >= V_LIMIT else v_max
        lo, hi = accel_range(self.u_min, self.u_max)
        v_lo = self.v_min
        v_hi = self.v_max
        return lo, hi, v_lo, (v_lo if v_hi < v_lo else v_hi)


class ReferenceHold:
    """The reference ``(r_k, rdot_k)`` the law sees, with explicit state: the last one used.

    A NaN or inf in ``r`` or ``rdot`` is replaced by the extrapolation of the last finite
    reference at its velocity, ``r = r_prev + T rdot_prev`` (the paper assumes ``rdot``
    piecewise constant, Sec. III); before any finite sample it is the filter's own state
    ``(x_k, 0)``.  A finite ``|rdot| > V_LIMIT`` is clipped to ``V_LIMIT`` (it would
    overflow the law's normalisation ``ydot / (T U)``).
    """

    __slots__ = ("r", "rdot", "have")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the held reference (before a new run)."""
        self.r, self.rdot, self.have = 0.0, 0.0, False

    def __call__(self, r: float, rdot: float, x: float, T: float) -> tuple[float, float]:
        if -_INF < r < _INF and -_INF < rdot < _INF:
            self.have = True
            if rdot > V_LIMIT:
                rdot = V_LIMIT
            elif rdot < -V_LIMIT:
                rdot = -V_LIMIT
        elif self.have:
            r = self.r + T * self.rdot
            rdot = self.rdot
        else:
            r, rdot = x, 0.0
        self.r = r
        self.rdot = rdot
        return r, rdot


class PathState:
    """The double integrator (17) as the paper writes it, in doubles:
    ``x_{k+1} = x_k + T xdot_k + T^2/2 u_k``, ``xdot_{k+1} = xdot_k + T u_k``.

    Each step rounds ``x_{k+1}`` to a double and loses up to half an ulp of ``x``; a
    position far larger than ``T xdot`` does not move at all (``x = 1e15`` with
    ``T xdot < 0.0625``).  :class:`CompensatedState` keeps that rounding.
    ``error`` gives a law its inputs ``y = x - r``, ``ydot = xdot - rdot``.
    """

    __slots__ = ("x", "xdot")
    compensated = False

    def __init__(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        self.reset(x0, xdot0)

    def reset(self, x0: float, xdot0: float) -> None:
        """Start at ``x0`` [path units] with velocity ``xdot0`` [path units/s]."""
        self.x, self.xdot = x0, xdot0

    def error(self, r: float, rdot: float) -> tuple[float, float]:
        """``(y, ydot) = (x - r, xdot - rdot)``."""
        return self.x - r, self.xdot - rdot

    def advance(self, u: float, T: float) -> None:
        """One step of (17) with input ``u`` [path units/s^2] over the sample time ``T`` [s]."""
        self.x = self.x + T * self.xdot + 0.5 * T * T * u
        self.xdot = self.xdot + T * u


class CompensatedState(PathState):
    """The double integrator (17) in double-word arithmetic: ``x + x_lo``, ``xdot + xdot_lo``.

    Why: over a move of thousands of steps the rounding of :class:`PathState` sums to
    hundreds of ulps of ``x``.  Law C brakes on the boundary of the set of states it can
    stop from in the remaining steps (it spends the time-optimal slack while cruising),
    at the bound ``U^-``, where it cannot correct a drift: the landing then misses by the
    drift and takes one step more than the discrete minimum (``tests/test_filter.py``,
    ``test_worked_example_of_a_late_settle``).  Kept with its rounding error (:func:`two_sum`), the state
    is exact to the rounding of the increments, and a position far larger than
    ``T xdot`` still moves.

    ``x`` and ``xdot`` are the doubles nearest the state (the output); ``error`` takes
    the low words into ``y`` and ``ydot``.
    """

    __slots__ = ("x_lo", "xdot_lo")
    compensated = True

    def reset(self, x0: float, xdot0: float) -> None:
        """Start at ``x0`` [path units] with velocity ``xdot0`` [path units/s], no rounding kept."""
        self.x, self.x_lo, self.xdot, self.xdot_lo = x0, 0.0, xdot0, 0.0

    def error(self, r: float, rdot: float) -> tuple[float, float]:
        """``(y, ydot) = (x - r, xdot - rdot)`` of the full state."""
        return (self.x - r) + self.x_lo, (self.xdot - rdot) + self.xdot_lo

    def advance(self, u: float, T: float) -> None:
        """One step of (17) with input ``u`` [path units/s^2] over the sample time ``T`` [s], its
        rounding kept in the low words."""
        x, e = two_sum(self.x, T * self.xdot + 0.5 * T * T * u)
        self.x, self.x_lo = two_sum(x, self.x_lo + (e + T * self.xdot_lo))
        v, e = two_sum(self.xdot, T * u)
        self.xdot, self.xdot_lo = two_sum(v, self.xdot_lo + e)


class StateReadout:
    """``x``, ``xdot`` and ``compensated`` of a path filter, read from its ``state`` (a
    :class:`PathState` or :class:`CompensatedState`): what every filter built on the state shows."""

    __slots__ = ()

    @property
    def x(self) -> float:
        """The filter's path coordinate x_k [path units]."""
        return self.state.x

    @property
    def xdot(self) -> float:
        """The filter's path velocity xdot_k [path units/s]."""
        return self.state.xdot

    @property
    def compensated(self) -> bool:
        """Whether the state keeps its rounding (compensated summation)."""
        return self.state.compensated


def _reach(N: int, a: Fraction, b: Fraction, V: Fraction | None) -> Fraction:
    """``sum_{k=1}^{N-1} min(V, a k, b (N - k))`` exactly (``V = None``: no cap)."""
    if N <= 1:
        return Fraction(0)

    def tri(n: int) -> int:  # 1 + 2 + ... + n
        return n * (n + 1) // 2 if n > 0 else 0

    if V is not None:
        k_a = max(math.ceil(V / a), 1)  # first k with a k >= V
        k_b = min(math.floor(N - V / b), N - 1)  # last k with b (N - k) >= V
        if k_a <= k_b:  # the cap is reached: ramp up, cruise at V, ramp down
            return a * tri(k_a - 1) + (k_b - k_a + 1) * V + b * tri(N - 1 - k_b)
    k_c = min(max(math.floor(b * N / (a + b)), 0), N - 1)  # the two ramps cross after k_c
    return a * tri(k_c) + b * tri(N - 1 - k_c)


def rest_to_rest_min_steps(distance: float, u_min: float, u_max: float, v_min: float, v_max: float,
                           T: float) -> tuple[int, Fraction]:
    """The exact discrete minimum ``N*`` of steps of (17) from rest to rest over ``distance``
    (``r - x0``) with ``u in [u_min, u_max]`` (``u_min < 0 < u_max``) and
    ``xdot in [v_min, v_max]`` (``v_min <= 0 <= v_max``, infinite allowed), and the
    shortfall of ``N* - 1`` steps (``S(N* - 1) - |distance| < 0``), in rational arithmetic.

    With ``xdot_0 = xdot_N = 0``, (17) gives ``x_N - x_0 = T sum_{k=1}^{N-1} xdot_k``; each
    ``xdot_k`` is at most ``v_max``, ``k T u_max`` (from rest) and ``(N - k) T |u_min|``
    (back to rest), and the sequence of those minima is admissible, so the farthest reach is
    ``S(N) = T sum_{k=1}^{N-1} min(v_max, k T u_max, (N - k) T |u_min|)`` (mirrored for a
    negative move); every shorter distance is reached by scaling it down.  The oracle of the
    minimum-time claims; it knows nothing of law C.
    """
    if not (u_min < 0.0 < u_max and v_min <= 0.0 <= v_max and T > 0.0):
        raise ValueError("needs u_min < 0 < u_max, v_min <= 0 <= v_max and T > 0")
    Tq = Fraction(T)
    d = Fraction(distance)
    if d == 0:
        return 0, Fraction(0)
    if (v_max if d > 0 else -v_min) == 0.0:
        raise ValueError("the move needs a nonzero velocity bound on its side")
    if d > 0:
        a, b, V = Tq * Fraction(u_max), Tq * Fraction(-u_min), None if v_max == _INF else Fraction(v_max)
    else:
        a, b, V, d = Tq * Fraction(-u_min), Tq * Fraction(u_max), None if v_min == -_INF else Fraction(-v_min), -d

    def S(n: int) -> Fraction:
        return Tq * _reach(n, a, b, V)

    hi = 2
    while S(hi) < d:
        hi *= 2
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if S(mid) >= d else (mid, hi)
    return hi, S(hi - 1) - d
