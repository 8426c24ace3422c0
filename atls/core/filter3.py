"""The third-order path filter: minimum-time tracking of ``(r, rdot, rddot)`` with the jerk as input.

The filter turns a reference ``(r_k, rdot_k, rddot_k)`` and this sample's bounds on the velocity, the
acceleration and the jerk into the output ``(x_k, xdot_k, xddot_k)`` of a triple integrator whose input,
the jerk ``xdddot_k``, is held over the sample ``T``:

    a+ = a + T j;   v+ = v + T a + T^2/2 j;   x+ = x + T v + T^2/2 a + T^3/6 j.

The properties are those Gerelli & Guarino Lo Bianco claim for their discrete-time jerk-bounded filter
(ICRA 2010; T-RO 27(5), 2011): asymmetric bounds on the first three derivatives that may change at every
sample, minimum-time transients without overshoot, and feasibility regained in minimum time after a
bound change.  The papers were not at hand: the law below is derived here, not taken from them.

The law (:func:`jerk_law`), in the error coordinates ``e = x - r``, ``ed = xdot - rdot``,
``edd = xddot - rddot`` of a reference that keeps its acceleration over the prediction (its jerk is 0,
so the error obeys the same triple integrator with the same jerk), each sample in this order:

1. Dead-beat landing: the unique jerks ``(j1, j2, j3)`` that take the error exactly to ``(0, 0, 0)`` in
   three samples (:func:`landing_jerks`); when all three lie in the jerk range and the filter's own
   velocity and acceleration stay in their ranges at the three samples, ``j1`` is applied.  The next
   sample's landing is then ``(j2, j3, 0)``, and at the target with the reference still it is 0: it holds.
2. Long landing: the stops of the sampled system (jerk sequences that bring ``(ed, edd)`` to rest at a
   sample) that take the least number of samples N have rest positions that fill an interval, from the
   nearest stop (:func:`discrete_rest`) to a far one (:func:`_stop_far`); when the target lies in it and
   the velocity stays in range along both, the convex combination of the two that stops at the target
   lands exactly in N samples, which no other jerk sequence beats (:func:`_long_landing`).
3. Otherwise the feasible jerks form an interval, cut in priority order (each test is monotone in the
   jerk): the jerk range (hard), then the acceleration range at the next sample, then the velocity tests
   (the next velocity in range and able to stop at its bound with the sampled descent, :func:`_ceiling`,
   and an exact two-sample landing on the bound, :func:`velocity_landing`), then the position: the
   *discrete rest position* :func:`discrete_rest` of the next state must not lie beyond the target.
   ``d = +1`` when the current rest position is short of the target, else ``-1``; the filter takes the
   jerk of the interval farthest in the direction ``d`` that keeps the next rest position on its side
   (:func:`_edge`).  A test that cannot be met with the jerks left (a state outside a bound that was just
   shrunk) leaves the jerk that goes back toward it as fast as the earlier tests allow.

Why a *discrete* rest position: the continuous-time one (:func:`continuous_rest`, the rest position of
the minimum-time continuous maneuver) is reached by no jerk sequence held over whole samples when the
maneuver's phases are a non-integer number of samples long; a law that brakes on it overshoots by about
``j T^3`` and must come back, which with jerk bounds 1e4 apart took up to 29 samples more than the exact
minimum in the prototype.  :func:`discrete_rest` is the rest position of the minimum-time,
minimum-distance stop of the sampled system itself (derived here: :func:`_stop_near`), which a jerk
sequence reaches exactly; the law then lands exactly at the end of its brake.  Why the state is kept in
double-word arithmetic (``x + x_lo`` and so on, as :class:`atls.core.pathfilter.CompensatedState`): with
plain doubles the position's rounding drifts by tens of ulps over a brake, the final dead-beat landing
must correct it, and a correction of one ulp of ``x`` in one sample is an acceleration of ``ulp(x)/T^2``
(2e-9 for ``x`` near 10 at ``T = 1e-3``), above a settle tolerance of 1e-9.  ``x``, ``xdot`` and ``xddot``
are the doubles nearest the exact state.

What it guarantees
------------------
* ``xdddot`` lies in the conditioned jerk range whenever that range is not empty; ``|xdddot| <=
  JERK_LIMIT`` always.
* The acceleration and the velocity at the next sample stay in their ranges when they are in them at
  this one and the bounds do not shrink (to a few ulps of the larger of the state and the bound), and a
  state outside a range goes back toward it as fast as the jerk allows (then ``infeasible``).
* From rest, toward a constant reference, with constant bounds: the target is reached (``|x - r| <= 1e-9
  max(1, |r|)``, ``|xdot|, |xddot| <= 1e-9``) within N* + 2 samples, N* the exact discrete minimum (a
  linear program; ``benchmarks/filter3_oracle.py`` measures it on 1000 moves), and held; a ramp or a
  parabola ``r(t)`` is reached and then followed exactly where the bounds allow.
* The output never holds NaN or inf, and a step never raises on any float input.  Why: every input is
  conditioned into a finite range (bounds capped and clipped, the reference extrapolated and clipped,
  the error clipped to ``FAR``), the jerk is clipped into a finite range in the end, and the rest
  positions that could overflow (inf - inf) are replaced by the infinity of their side.

Degenerate inputs, each with one defined behaviour
--------------------------------------------------
* NaN in a bound: that bound keeps the value it had at the previous step (initially: jerk ``[0, 0]``,
  acceleration and velocity ``(-inf, inf)``, so the filter coasts at its acceleration until a finite jerk
  bound arrives).  A velocity bound infinite on the wrong side (``v_min = +inf``, ``v_max = -inf``, or
  beyond ``+-V_LIMIT`` on that side) also keeps its previous value, as in :mod:`atls.core.filter`.
* Infinite velocity bound, or a finite one beyond ``+-V_LIMIT``: no velocity bound on that side.
* Infinite acceleration bound: ``+-max(ACCEL_CAP, M)``, ``M`` the larger magnitude of the finite
  acceleration bounds (:func:`atls.core.pathfilter.accel_range`); finite ones beyond ``+-ACCEL_LIMIT`` are
  clipped there, ones below ``U_TINY`` in magnitude count as zero.
* Infinite jerk bound: ``+-max(JERK_CAP, M, (|u_min| + |u_max|) / T)``, ``M`` the larger magnitude of the
  finite jerk bounds and ``u`` the conditioned acceleration bounds: one sample can cross the whole
  acceleration range, so that the filter acts as an acceleration-limited one.  Finite jerk bounds beyond
  ``+-JERK_LIMIT`` are clipped there, ones below ``U_TINY`` in magnitude count as zero.
* Empty ranges: ``j_max < j_min`` and ``u_max < u_min`` are each replaced by their midpoint (a zero-width
  range that spreads the violation evenly over the two bounds) and the step reports ``infeasible``;
  ``v_max < v_min``: ``v_max`` is raised to ``v_min`` (as in :mod:`atls.core.filter`).
* A range that excludes zero (``j_min > 0``, an acceleration range that gravity moves off zero) and a
  zero-width range: the law runs with the range widened to contain zero by ``ZERO_MARGIN`` times its
  magnitude (:func:`atls.core.pathfilter.widen_to_zero`) and its jerk is clipped back into the range; a
  zero-width jerk range ``[c, c]`` gives ``xdddot = c``; a zero-width acceleration range is reached as
  fast as the jerk allows and then held.
* NaN or inf in ``r``, ``rdot`` or ``rddot``: the reference is extrapolated from the last finite sample at
  its (constant) acceleration, ``r = r' + T rdot' + T^2/2 rddot'``, ``rdot = rdot' + T rddot'``; before any
  finite sample it is the filter's own position at rest, ``(x_k, 0, 0)``.  ``|rdot|`` is clipped to
  ``V_LIMIT``, ``|rddot|`` to ``ACCEL_LIMIT``; the reference's velocity and acceleration are clipped into
  the bounds before the law uses them (the second-order filter's eq. (31)); a reference farther than
  ``FAR`` counts as at ``FAR``.
* Arguments: ``r``, ``rdot``, ``rddot`` and the six bounds are real numbers (anything with ``__float__`` or
  ``__index__``), else TypeError; ``bounds`` is an iterable of exactly six, else TypeError; a step that
  raises changes nothing.  ``T`` outside ``[T_MIN, T_MAX]``, ``x0``, ``xdot0`` not finite or beyond
  ``STATE_LIMIT``, ``xddot0`` not finite or beyond ``ACCEL_LIMIT``, raise ValueError at construction (and
  in ``reset``).

The two cores
-------------
:class:`PyCore3` is the reference; ``atls/core/_cfilter3.c`` is the same arithmetic in C, operation for
operation (every ``min``/``max`` written as the same comparison, every loop with the same rule), compiled
with ``-ffp-contract=off``.  ``IMPLEMENTATION`` says which one :class:`ATLSFilter3` uses: the C core when
it imports, carries ``CORE_VERSION3`` and this module's constants, and reproduces the Python core's bits
on a short check script, run once on first use (the first filter built or the first read of
``IMPLEMENTATION``); otherwise a :class:`CoreFallbackWarning` says why (``C_CORE_PROBLEM``) and the
Python core is used.  ``ATLS_PURE_PYTHON=1`` selects the Python core without a warning.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

from atls.core import compiled
from atls.core.filter import CoreFallbackWarning
from atls.core.pathfilter import (ACCEL_CAP, ACCEL_LIMIT, FAR, STATE_LIMIT, T_MAX, T_MIN, U_TINY, V_LIMIT,
                                  ZERO_MARGIN, accel_range, two_sum, widen_to_zero)

__all__ = ["Bounds3", "Sample3", "ATLSFilter3", "PyCore3", "IMPLEMENTATION", "C_CORE_PROBLEM", "CORE_VERSION3",
           "CoreFallbackWarning", "JERK_CAP", "JERK_LIMIT", "STOP_HORIZON", "jerk_law", "landing_jerks",
           "discrete_rest", "continuous_rest", "velocity_ceiling", "velocity_landing", "jerk_range",
           "BoundConditioner3", "ReferenceHold3"]

CORE_VERSION3 = 1
"""The version of the step's arithmetic; ``atls/core/_cfilter3.c`` carries the same number."""

JERK_CAP = 1e9
"""The least magnitude an infinite jerk bound stands for (see :func:`jerk_range`)."""

JERK_LIMIT = 1e40
"""Finite jerk bounds are clipped into ``[-JERK_LIMIT, JERK_LIMIT]``; so is every ``xdddot``."""

STOP_HORIZON = 1099511627776.0
"""2^40 samples: a stop longer than this uses the continuous rest position (its sums would lose every
digit, and the difference from the discrete one is far below a sample there)."""

_INF = math.inf


class Bounds3(NamedTuple):
    """Bounds of one sample: ``u_min <= xddot <= u_max``, ``v_min <= xdot <= v_max``,
    ``j_min <= xdddot <= j_max`` (u for the acceleration as in :class:`atls.core.filter.Bounds`)."""

    u_min: float
    u_max: float
    v_min: float
    v_max: float
    j_min: float
    j_max: float


class Sample3(NamedTuple):
    """The filter output at instant k: ``x_k``, ``xdot_k``, ``xddot_k`` and the jerk ``xdddot_k`` held over
    the sample; ``infeasible`` when the bounds' ranges could not all be met at this step."""

    x: float
    xdot: float
    xddot: float
    xdddot: float
    infeasible: bool = False


# ------------------------------------------------------------------ the normalised triple integrator
# The law works in units where the sample is 1: E = e / T^3, V = ed / T^2, A = edd / T, and the jerk
# keeps its unit.  One sample with jerk J is then (E, V, A) -> (E + V + A/2 + J/6, V + A + J/2, A + J).


def _floor(x: float) -> float:
    """``floor(x)`` as a float; infinities pass (C's ``floor``)."""
    return float(math.floor(x)) if -_INF < x < _INF else x


def _ceil(x: float) -> float:
    """``ceil(x)`` as a float; infinities pass (C's ``ceil``)."""
    return float(math.ceil(x)) if -_INF < x < _INF else x


def _advance(E: float, V: float, A: float, J: float) -> tuple[float, float, float]:
    """One normalised sample of the triple integrator with jerk ``J``."""
    return E + V + 0.5 * A + J / 6.0, V + A + 0.5 * J, A + J


def landing_jerks(E: float, V: float, A: float) -> tuple[float, float, float]:
    """The jerks ``(j1, j2, j3)`` that take the normalised error ``(E, V, A)`` exactly to ``(0, 0, 0)`` in
    three samples (dead-beat): ``j1 = -E - 2V - 11A/6``, ``j2 = 2E + 3V + 7A/6``, ``j3 = -E - V - A/3``.

    Derived here: a unit jerk followed by ``q`` free samples moves ``(E, V, A)`` by
    ``((1 + 3q + 3q^2)/6, 1/2 + q, 1)``, three free samples move the state to ``(E + 3V + 9A/2, V + 3A, A)``;
    the 3x3 system is solved by hand.  A state that can land in one or two samples gives ``j3 = 0``
    (or ``j2 = j3 = 0``), so the landing started at one sample is the one found at the next."""
    return (-E - 2.0 * V - (11.0 / 6.0) * A, 2.0 * E + 3.0 * V + (7.0 / 6.0) * A, -E - V - A / 3.0)


# ------------------------------------------------------------------ the continuous rest position


def _integrate(E: float, V: float, A: float, J: float, t: float) -> tuple[float, float, float]:
    """The normalised state after a constant jerk ``J`` held for the time ``t`` (in samples)."""
    return (E + t * (V + t * (0.5 * A + t * (J / 6.0))), V + t * (A + t * (0.5 * J)), A + t * J)


def continuous_rest(E: float, V: float, A: float, jn: float, jp: float, an: float, ap: float) -> float:
    """The rest position of the minimum-time continuous maneuver that brings ``(V, A)`` to ``(0, 0)``.

    Args:
        E, V, A: the normalised error (position, velocity, acceleration; the sample is the time unit).
        jn, jp: the jerk range, ``jn < 0 < jp``.
        an, ap: the acceleration range, ``an < 0 < ap`` (widened to hold ``A``).

    Derived here.  Bringing ``A`` to 0 at once leaves ``v0 = V + A^2/(2|jn|)`` (``A > 0``) or
    ``V - A^2/(2 jp)`` (``A < 0``).  For ``v0 > 0`` the maneuver decelerates: jerk ``jn`` from ``A`` down to
    ``-P``, then ``jp`` back to 0, with ``P^2 (1/(2|jn|) + 1/(2 jp)) = V + A^2/(2|jn|)`` (the velocity
    balance of the two ramps; it gives ``P >= |A|`` for ``A < 0``, so the first ramp goes down); when
    ``P > |an|`` it holds ``an`` for ``th = -(V + (A^2 - an^2)/(2|jn|) - an^2/(2 jp)) / an`` between the ramps
    (a state below ``an`` first climbs to it with ``jp``).  ``v0 < 0`` is the mirror image, ``v0 = 0``
    the single ramp.  The position is integrated over the constant-jerk pieces.  NaN (inf - inf in
    extreme ranges) becomes the infinity of the maneuver's side.
    """
    an = A if A < an else an
    ap = A if A > ap else ap
    if A > 0.0:
        v0 = V + A * A / (-2.0 * jn)
    elif A < 0.0:
        v0 = V - A * A / (2.0 * jp)
    else:
        v0 = V
    if v0 < 0.0:  # the mirror image
        return -continuous_rest(-E, -V, -A, -jp, -jn, -ap, -an)
    if v0 == 0.0:
        if A > 0.0:
            return _integrate(E, V, A, jn, A / -jn)[0]
        if A < 0.0:
            return _integrate(E, V, A, jp, -A / jp)[0]
        return E
    p2 = (V + A * A / (-2.0 * jn)) / (0.5 / -jn + 0.5 / jp)
    if p2 <= an * an:
        p = math.sqrt(p2)
        E, V, A = _integrate(E, V, A, jn, (A + p) / -jn)
        E, V, A = _integrate(E, V, A, jp, p / jp)
    else:
        if A >= an:
            E, V, A = _integrate(E, V, A, jn, (A - an) / -jn)
        else:
            E, V, A = _integrate(E, V, A, jp, (an - A) / jp)
        th = -(V - an * an / (2.0 * jp)) / an
        E, V, A = _integrate(E, V, an, 0.0, th)
        E, V, A = _integrate(E, V, A, jp, -an / jp)
    return E if E == E else _INF


# ------------------------------------------------------------------ the discrete rest position
# A stop of the sampled system is an acceleration profile A_0 = A, A_1, ..., A_N = 0 with steps
# A_{k+1} - A_k in [jn, jp] (the jerks) and A_k >= an.  From V+ = V + (A + A+)/2:
#   V_N = 0   <=>   sum_{k=1}^{N-1} A_k = -S,   S = V + A/2,
# and from E+ = E + V + A/3 + A+/6:
#   E_N = E + N V + A (N/2 - 1/6) + sum_{k=1}^{N-1} (N - k) A_k.


def _run(n: float, first: float, slope: float) -> float:
    """``sum_{i=0}^{n-1} (first + slope i)``: ``n`` samples of a line (0 for ``n <= 0``)."""
    if not n > 0.0:
        return 0.0
    return n * first + slope * (n * (n - 1.0) * 0.5)


def _wrun(n: float, first: float, slope: float, weight: float) -> float:
    """``sum_{i=0}^{n-1} (weight - i)(first + slope i)`` (0 for ``n <= 0``); ``sum i^2 = n(n-1)(2n-1)/6``."""
    if not n > 0.0:
        return 0.0
    s1 = n * (n - 1.0) * 0.5
    s2 = s1 * (2.0 * n - 1.0) / 3.0
    return weight * first * n + (weight * slope - first) * s1 - slope * s2


def _ramp_start(N: float, d: float, A: float, jn: float, jp: float, an: float) -> float:
    """The first sample ``k >= 1`` of the profile on the final ramp ``-d - (N-1-k) jp``: the ramp lies
    above both ``an`` and the descent ``A + k jn`` from ``k = max(N - 1 + (an + d)/jp,
    (A + d + (N-1) jp)/(jp - jn))`` on (``N`` when no sample below ``N`` is on it)."""
    c1 = N - 1.0 + (an + d) / jp
    c2 = (A + d + (N - 1.0) * jp) / (jp - jn)
    k = _ceil(c1 if c1 > c2 else c2)
    k = 1.0 if k < 1.0 else k
    return N if k > N else k


def _descent_samples(A: float, jn: float, an: float) -> float:
    """How many samples ``k >= 1`` the descent ``A + k jn`` stays at or above ``an``."""
    return _floor((A - an) / -jn)


def _envelope_sum(K: float, ka: float, A: float, jn: float, an: float) -> float:
    """``sum_{k=1}^{K} max(an, A + k jn)``, the descent for ``k <= ka``, ``an`` after."""
    nl = K if K < ka else ka
    if nl < 0.0:
        nl = 0.0
    s = _run(nl, A + jn, jn)
    if K > nl:
        s = s + (K - nl) * an
    return s


def _family(N: float, d: float, A: float, jn: float, jp: float, an: float, ka: float) -> tuple[float, float, float]:
    """``(area, weighted sum, ramp start)`` of the profile ``A_k = max(an, A + k jn, -d - (N-1-k) jp)``,
    ``k = 1..N-1``: the area ``sum A_k`` and ``sum (N - k) A_k``, ``ka`` from :func:`_descent_samples`.
    ``d = jp`` is the lowest profile of ``N`` samples."""
    kr = _ramp_start(N, d, A, jn, jp, an)
    m = N - kr
    nl = kr - 1.0 if kr - 1.0 < ka else ka
    if nl < 0.0:
        nl = 0.0
    area = _envelope_sum(kr - 1.0, ka, A, jn, an) - m * d - jp * (m * (m - 1.0) * 0.5)
    W = (_wrun(nl, A + jn, jn, N - 1.0) + _wrun(kr - 1.0 - nl, an, 0.0, N - 1.0 - nl)
         + _wrun(m, -d - (m - 1.0) * jp, jp, m))
    return area, W, kr


def _can_stop(N: float, S: float, A: float, jn: float, jp: float, an: float, ka: float) -> bool:
    """Whether a decelerating stop fits in ``N`` samples: ``A`` can come down to 0 and up to 0
    (``N |jn| >= A >= -N jp``) and the lowest profile (``d = jp``) reaches the area ``-S``."""
    return N >= 1.0 and N * -jn >= A and A + N * jp >= 0.0 and _family(N, jp, A, jn, jp, an, ka)[0] <= -S


def _stop_samples(S: float, A: float, jn: float, jp: float, an: float, ka: float) -> float:
    """The least ``N`` for :func:`_can_stop` (0 past ``STOP_HORIZON``).

    A closed-form first guess: when the stop holds ``an``, the area is linear in ``N`` (the descent's
    ``ka`` samples, ``(N - 1 - ka - nr)`` samples at ``an``, the ramp's ``nr = floor(|an|/jp)``) and is
    inverted exactly; otherwise the continuous stop time.  Then galloping and bisection on the exact
    test, with the same steps in both cores."""
    nr = _floor(-an / jp)
    flat = (-S - _run(ka, A + jn, jn) + jp * (nr * (nr + 1.0) * 0.5)) / an
    if flat >= 0.0:
        N = 1.0 + ka + nr + _ceil(flat)
    else:
        p2 = (S - 0.5 * A + A * A / (-2.0 * jn)) / (0.5 / -jn + 0.5 / jp)
        p = math.sqrt(p2) if p2 > 0.0 else 0.0
        N = _ceil((A + p) / -jn + p / jp)
    N = 2.0 if not N >= 2.0 else (STOP_HORIZON if N > STOP_HORIZON else N)
    if _can_stop(N, S, A, jn, jp, an, ka):
        if not _can_stop(N - 1.0, S, A, jn, jp, an, ka):
            return N
        hi, step = N - 1.0, 1.0  # feasible; gallop down
        while True:
            lo = hi - step
            if lo < 1.0:
                lo = 0.0
                break
            if not _can_stop(lo, S, A, jn, jp, an, ka):
                break
            hi, step = lo, step * 2.0
    else:
        lo, step = N, 1.0  # infeasible; gallop up
        while True:
            hi = lo + step
            if hi > STOP_HORIZON:
                if not _can_stop(STOP_HORIZON, S, A, jn, jp, an, ka):
                    return 0.0
                hi = STOP_HORIZON
                break
            if _can_stop(hi, S, A, jn, jp, an, ka):
                break
            lo, step = hi, step * 2.0
    while hi - lo > 1.0:
        mid = _floor(0.5 * (lo + hi))
        if _can_stop(mid, S, A, jn, jp, an, ka):
            hi = mid
        else:
            lo = mid
    return hi


def _rest(E: float, V: float, A: float, N: float, W: float) -> float:
    """``E_N = E + N V + A (N/2 - 1/6) + W``, ``W = sum_{k=1}^{N-1} (N - k) A_k``: the rest position of a
    stop profile of ``N`` samples."""
    return E + N * V + A * (0.5 * N - 1.0 / 6.0) + W


def _stop_near(E: float, V: float, A: float, jn: float, jp: float, an: float) -> tuple[float, float, float, float]:
    """``(rest position, first jerk, N, d)`` of the minimum-time, minimum-distance decelerating stop
    (``an <= A``, ``an < 0``); N = 0 past ``STOP_HORIZON``.

    Derived here.  The lowest profile that ``N`` samples allow is ``max(an, A + k jn, -(N - k) jp)`` (as
    low as the descent, the bound and the final ramp permit); the least ``N`` whose lowest profile reaches
    the area ``-S`` is the minimum time.  Among the profiles of that ``N``, the one that stops shortest
    brakes at the lowest profile as long as it can and starts its final ramp early:
    ``A_k = max(an, A + k jn, -d - (N-1-k) jp)``, ``0 <= d <= jp`` (``d = jp`` is the lowest profile of
    ``N`` samples, ``d = 0`` that of ``N - 1``), ``d`` solved from the area (linear in ``d`` once the
    ramp's first sample is known; the ramp moves by at most one sample per ``jp`` of ``d``, so a few
    rounds settle it).  It is the linear program's optimum on the tests' random cases
    (``tests/test_filter3.py``), it is reached exactly by its own jerks, and its remainder after its
    first jerk is the same profile for the next state (same ``d``), so a law that brakes on it lands."""
    S = V + 0.5 * A
    ka = _descent_samples(A, jn, an)
    N = _stop_samples(S, A, jn, jp, an, ka)
    if N == 0.0:
        return math.nan, math.nan, 0.0, 0.0
    kr = _ramp_start(N, jp, A, jn, jp, an)
    kr = N - 1.0 if kr > N - 1.0 else kr
    d = jp
    for _ in range(4):
        m = N - kr
        d = (S + _envelope_sum(kr - 1.0, ka, A, jn, an) - jp * (m * (m - 1.0) * 0.5)) / m
        d = 0.0 if d < 0.0 else (jp if d > jp else d)
        k2 = _ramp_start(N, d, A, jn, jp, an)
        k2 = N - 1.0 if k2 > N - 1.0 else k2
        if k2 == kr:
            break
        kr = k2
    _, W, kr = _family(N, d, A, jn, jp, an, ka)
    if kr == 1.0:
        first = -d - (N - 2.0) * jp
    else:
        first = A + jn if ka >= 1.0 else an
    return _rest(E, V, A, N, W), first - A, N, d


def _stop_far(E: float, V: float, A: float, jn: float, jp: float, an: float,
              N: float) -> tuple[float, float, float, float]:
    """``(rest position, first jerk, h, A')`` of a decelerating stop of ``N`` samples (the minimum time)
    that stops far (NaN when its shape cannot fill the area): it holds ``A`` for ``h`` samples, then
    follows the lowest profile of ``N - h``
    samples from ``A'`` in ``[A, A + |jn|]`` (a first step between 0 and ``jn``, then the descent at ``jn``,
    ``an``, the final ramp at ``jp``).

    Derived here, as the mirror of :func:`_stop_near`: the rest position weighs ``A_k`` by ``N - k``, so
    the farthest stop keeps its acceleration high early and low late; reversing the profile in time
    turns it into the nearest stop of the reversed problem, whose descent is the final ramp here.
    ``h`` is the least hold after which one more would overfill the area ``-S``; ``A'`` is solved from
    the area like ``d`` in :func:`_stop_near` (linear once the descent's samples are known).  It is the
    linear program's farthest stop from a cruise (``A = 0`` and the velocity not above ``V``); from other
    states the farthest may first raise the acceleration, which this shape leaves out (a narrower window
    for the landing, never a wrong one)."""
    target = -(V + 0.5 * A)
    ka0 = _descent_samples(A, jn, an)
    h = 0.0
    if A + _family(N - 1.0, jp, A, jn, jp, an, ka0)[0] <= target:  # hold at least one sample
        lo, hi = 1.0, N - 1.0  # area(lo) <= target < area(hi), area(h) = h A + lowest area of N - h
        while hi - lo > 1.0:
            mid = _floor(0.5 * (lo + hi))
            if mid * A + _family(N - mid, jp, A, jn, jp, an, ka0)[0] <= target:
                lo = mid
            else:
                hi = mid
        h = lo
    M = N - h
    ap_ = A
    for _ in range(6):
        ka = _descent_samples(ap_, jn, an)
        area, W, kr = _family(M, jp, ap_, jn, jp, an, ka)
        nd = kr - 1.0 if kr - 1.0 < ka else ka
        if nd > 0.0:
            nxt = ap_ + (target - h * A - area) / nd
        else:  # no sample on the descent yet: from where its first sample comes above an and the
            floor = -(M - 1.0) * jp  # ramp, the area grows with slope 1
            floor = an if an > floor else floor
            nxt = (floor - jn) + (target - h * A - area)
        nxt = A if nxt < A else (A - jn if nxt > A - jn else nxt)
        if nxt == ap_:
            break
        ap_ = nxt
    ka = _descent_samples(ap_, jn, an)
    area, W, kr = _family(M, jp, ap_, jn, jp, an, ka)
    area = h * A + area
    if not abs(area - target) <= 1e-9 * (abs(target) + abs(area)):
        return math.nan, math.nan, h, ap_  # the family does not reach the area: no farthest stop of this shape
    rest = _rest(E, V, A, N, A * (h * N - h * (h + 1.0) * 0.5) + W)
    if h >= 1.0:
        first = A
    elif kr == 1.0:
        first = -(M - 1.0) * jp
    else:
        first = ap_ + jn if ka >= 1.0 else an
    return rest, first - A, h, ap_


def _peak(V: float, A: float, h: float, ap_: float, jn: float, jp: float, an: float, N: float, d: float) -> float:
    """The largest sample velocity of a decelerating stop profile that holds ``A`` for ``h`` samples and
    then descends from ``ap_`` (final ramp ``-d - (N-1-k) jp``): ``V_k = V + A/2 + sum_{t=1}^{k-1} A_t +
    A_k/2``; the velocity grows while the acceleration is positive, so the peak is at the hold's end, at
    the last positive sample of the descent or at the one after."""
    if not A > 0.0:
        return V
    top = V + h * A
    nz = _ceil(ap_ / -jn) - 1.0 if ap_ > 0.0 else 0.0
    if nz >= 1.0:
        v1 = V + 0.5 * A + h * A + _run(nz - 1.0, ap_ + jn, jn) + 0.5 * (ap_ + nz * jn)
        top = v1 if v1 > top else top
    k = h + nz + 1.0
    nxt = ap_ + (nz + 1.0) * jn
    ramp = -d - (N - 1.0 - k) * jp
    nxt = an if an > nxt else nxt
    nxt = ramp if ramp > nxt else nxt
    v2 = V + 0.5 * A + h * A + _run(nz, ap_ + jn, jn) + 0.5 * nxt
    return v2 if v2 > top else top


class _Stop(NamedTuple):
    """The minimum-time stop of one state, in the coordinates where it decelerates (``sign`` -1: the
    mirror image ``-E, -V, -A``, jerk and acceleration ranges mirrored); ``N`` 0 past the horizon or for
    the direct approach (no long landing then)."""

    sign: float
    E: float
    V: float
    A: float
    jn: float
    jp: float
    an: float
    N: float
    rest: float
    first: float
    d: float


def _stop(E: float, V: float, A: float, jn: float, jp: float, an: float, ap: float) -> _Stop:
    """The nearest minimum-time stop of ``(E, V, A)`` (see :func:`discrete_rest`), oriented."""
    an = A if A < an else an
    ap = A if A > ap else ap
    S = V + 0.5 * A
    if A > 0.0:
        K = _floor(A / -jn)
        r0 = _run(K, A + jn, jn)
    elif A < 0.0:
        K = _floor(-A / jp)
        r0 = _run(K, A + jp, jp)
    else:
        K = 0.0
        r0 = 0.0
    if -S < r0:
        rest, first, N, d = _stop_near(E, V, A, jn, jp, an)
        return _Stop(1.0, E, V, A, jn, jp, an, N, rest, first, d)
    if -S > r0:
        rest, first, N, d = _stop_near(-E, -V, -A, -jp, -jn, -ap)
        return _Stop(-1.0, -E, -V, -A, -jp, -jn, -ap, N, rest, first, d)
    if A == 0.0:
        return _Stop(1.0, E, V, A, jn, jp, an, 0.0, E, 0.0, 0.0)
    # the direct approach: K samples on the ramp to 0, then the last step to 0
    N = K + 1.0
    slope = jn if A > 0.0 else jp
    rest = _rest(E, V, A, N, _wrun(K, A + slope, slope, N - 1.0))
    return _Stop(1.0, E, V, A, jn, jp, an, 0.0, rest, (slope if K >= 1.0 else -A), 0.0)


def discrete_rest(E: float, V: float, A: float, jn: float, jp: float, an: float,
                  ap: float) -> tuple[float, float]:
    """``(rest position, first jerk)`` of the minimum-time, minimum-distance stop of the sampled system:
    the jerk sequence that brings ``(V, A)`` to ``(0, 0)`` at a sample in the fewest samples, and of those
    the one that stops nearest (its first jerk is the law's first guess on its brake).

    Args:
        E, V, A: the normalised error (position, velocity, acceleration; the sample is the time unit).
        jn, jp: the jerk range, ``jn < 0 < jp``.
        an, ap: the acceleration range, ``an < 0 < ap``; widened to hold ``A`` (a state outside a bound
            just shrunk comes back as it can).

    Derived here (:func:`_stop_near`).  Which way the stop goes: the direct approach of ``A`` to 0
    (``A + k jn`` down to 0, or ``A + k jp`` up) has the area ``R0``; the stop must decelerate when
    ``-S < R0``, accelerate (the mirror image) when ``-S > R0``, and is the direct approach when they are
    equal.  Past ``STOP_HORIZON`` samples it is :func:`continuous_rest` (first jerk ``jn`` or ``jp``); a
    NaN from extreme ranges becomes the infinity of the stop's side.
    """
    st = _stop(E, V, A, jn, jp, an, ap)
    return _oriented_rest(st, E, V, A, jn, jp, an, ap)


def _oriented_rest(st: _Stop, E: float, V: float, A: float, jn: float, jp: float, an: float,
                   ap: float) -> tuple[float, float]:
    """:func:`discrete_rest` from the oriented stop ``st`` of the same state."""
    rest, first = st.sign * st.rest, st.sign * st.first
    if first != first:  # past the horizon
        rest = continuous_rest(E, V, A, jn, jp, an, ap)
        first = jn if st.sign > 0.0 else jp
    return (rest if rest == rest else st.sign * _INF), first


def _long_landing(st: _Stop, vn: float, vp: float, rv: float, ra: float, an0: float) -> float:
    """The first jerk of an exact landing at the target in the minimum time ``st.N`` of the stop, or NaN.

    The stops of ``N`` samples form a convex set (linear constraints on the jerks) whose rest positions
    fill ``[near, far]`` (:func:`_stop_near`, :func:`_stop_far`); when 0 lies in it, the convex
    combination of the two profiles with the weight that puts the rest position at 0 lands exactly, in
    the least time any stop takes.  The braking law alone (the nearest stop) would cruise until the
    nearest stop reaches the target, and its last partial sample can cost one more.  Taken only where the
    combined profile keeps the filter's velocity in ``[vn, vp]`` (``rv``, ``ra``: the reference's
    normalised velocity and acceleration; the error's velocity stays between ``min(V, 0)`` and the
    profiles' peaks) and the oriented lower acceleration bound ``an0`` is the true one (not widened)."""
    if not (st.N >= 2.0 and st.rest <= 0.0 and st.an == an0):
        return math.nan
    far, far_first, h, ap_ = _stop_far(st.E, st.V, st.A, st.jn, st.jp, st.an, st.N)
    if not far >= 0.0:
        return math.nan
    top = _peak(st.V, st.A, h, ap_, st.jn, st.jp, st.an, st.N, st.jp)
    top2 = _peak(st.V, st.A, 0.0, st.A, st.jn, st.jp, st.an, st.N, st.d)
    top = top2 if top2 > top else top
    low = st.V if st.V < 0.0 else 0.0
    if st.sign > 0.0:
        lo_v, hi_v = low, top
    else:
        lo_v, hi_v = -top, -low
    drift = st.N * ra
    lo_v = lo_v + rv + (drift if drift < 0.0 else 0.0)
    hi_v = hi_v + rv + (drift if drift > 0.0 else 0.0)
    if not (vn <= lo_v and hi_v <= vp):
        return math.nan
    lam = 0.0 if not far > st.rest else -st.rest / (far - st.rest)
    return st.sign * (st.first + lam * (far_first - st.first))


# ------------------------------------------------------------------ the velocity tests


def velocity_ceiling(V: float, A: float, c: float, vp: float) -> float:
    """The largest next acceleration ``A'`` after which the velocity can still stop at or below ``vp``.

    Args:
        V, A: the normalised velocity and acceleration (the sample is the time unit).
        c: the magnitude of the jerk that brings the acceleration down (``|jn|``).
        vp: the normalised upper velocity bound.

    With ``V' = V + (A + A')/2``: for ``A' > 0`` the velocity peaks at ``V' + A'^2/(2c)`` while ``A'`` is
    brought to 0 with ``-c`` (the continuous peak, which no sample exceeds), so ``A'`` is the root of
    ``A'^2/(2c) + A'/2 + q0 = 0``, ``q0 = V + A/2 - vp``, written ``-2 c q0 / (c/2 + sqrt(c^2/4 - 2 c q0))``
    (no cancellation); for ``q0 > 0`` only ``A' <= 0`` can keep ``V' <= vp``: ``A' = 2 (vp - V) - A``."""
    q0 = V + 0.5 * A - vp
    if q0 <= 0.0:
        return -2.0 * c * q0 / (0.5 * c + math.sqrt(0.25 * c * c - 2.0 * c * q0))
    return 2.0 * (vp - V) - A


def velocity_landing(V: float, A: float, target: float, jn: float, jp: float, an: float, ap: float,
                     vn: float, vp: float) -> float:
    """The first jerk of the exact two-sample landing of ``(V, A)`` on ``(target, 0)``, or NaN when one
    of its jerks leaves ``[jn, jp]`` or its middle sample leaves ``[an, ap]`` x ``[vn, vp]``.

    Args:
        V, A: the normalised velocity and acceleration (the sample is the time unit).
        target: the velocity to land on (a velocity bound).
        jn, jp: the jerk range; an, ap: the acceleration range; vn, vp: the velocity range.

    ``j1 + j2 = -A`` and ``V + 2A + 3 j1/2 + j2/2 = target`` give ``j1 = target - V - 3A/2``,
    ``j2 = -A - j1``.  Without it the continuous ceiling (:func:`velocity_ceiling`), conservative at the
    samples, would approach the bound in ever smaller oscillations of the acceleration."""
    if not an <= 0.0 <= ap:
        return math.nan
    j1 = target - V - 1.5 * A
    j2 = -A - j1
    a1 = A + j1
    v1 = V + A + 0.5 * j1
    if jn <= j1 <= jp and jn <= j2 <= jp and an <= a1 <= ap and vn <= v1 <= vp:
        return j1
    return math.nan


def _descent_peak(V: float, A: float, jn: float, an: float) -> float:
    """The largest sample velocity while ``A > 0`` is brought down as fast as it can be, ``A_k = max(an,
    A + k jn)`` (``an < 0``): ``V_k = V + A/2 + sum_{t=1}^{k-1} A_t + A_k/2`` grows while the acceleration
    is positive, so it peaks at the last positive sample or at the one after."""
    if not A > 0.0:
        return V
    nz = _ceil(A / -jn) - 1.0
    top = V
    if nz >= 1.0:
        v1 = V + 0.5 * A + _run(nz - 1.0, A + jn, jn) + 0.5 * (A + nz * jn)
        top = v1 if v1 > top else top
    nxt = A + (nz + 1.0) * jn
    nxt = an if an > nxt else nxt
    v2 = V + 0.5 * A + _run(nz, A + jn, jn) + 0.5 * nxt
    return v2 if v2 > top else top


def _ceiling(V: float, A: float, jn: float, an: float, vp: float) -> float:
    """The largest next acceleration after which the sampled velocity stops at or below ``vp``:
    :func:`velocity_ceiling`, checked against the sampled descent (:func:`_descent_peak`); where the
    acceleration floor ``an`` is nearer to 0 than one sample's jerk, the clipped descent peaks higher than
    the continuous one, and the ceiling is bisected (the peak grows with the acceleration) between it and
    ``min(0, 2 (vp - V) - A)``, below which the velocity only falls."""
    top = velocity_ceiling(V, A, -jn, vp)
    if not (an < 0.0 and _descent_peak(V + 0.5 * (A + top), top, jn, an) > vp):
        return top
    good = 2.0 * (vp - V) - A
    good = 0.0 if good > 0.0 else good
    bad = top
    for _ in range(100):
        mid = 0.5 * (good + bad)
        if mid == good or mid == bad:
            break
        if _descent_peak(V + 0.5 * (A + mid), mid, jn, an) > vp:
            bad = mid
        else:
            good = mid
    return good


def _velocity_range(V: float, A: float, jn: float, jp: float, an: float, ap: float, vn: float,
                    vp: float) -> tuple[float, float]:
    """The jerks ``[lo, hi]`` that keep the next velocity able to stop inside ``[vn, vp]`` (each side by
    :func:`_ceiling` or, where it exists, :func:`velocity_landing`); infinite bounds cut nothing."""
    hi = _INF
    lo = -_INF
    if vp < _INF:
        hi = velocity_landing(V, A, vp, jn, jp, an, ap, vn, vp)
        if hi != hi:
            hi = _ceiling(V, A, jn, an, vp) - A
    if vn > -_INF:
        lo = velocity_landing(V, A, vn, jn, jp, an, ap, vn, vp)
        if lo != lo:
            lo = -_ceiling(-V, -A, -jp, -ap, -vn) - A
    return lo, hi


def _meet(lo: float, hi: float, l2: float, h2: float) -> tuple[float, float, bool]:
    """``[lo, hi]`` cut by ``[l2, h2]``; when they do not meet, the point of ``[lo, hi]`` nearest to
    ``[l2, h2]`` (the midpoint of ``[h2, l2]`` when that range is itself empty) and True when the gap is
    more than rounding (``1e-9`` of the magnitudes involved)."""
    tol = 1e-9 * (abs(lo) + abs(hi))
    if l2 > h2:
        m = 0.5 * (l2 + h2)
        m = lo if m < lo else (hi if m > hi else m)
        return m, m, l2 - h2 > tol
    nl = l2 if l2 > lo else lo
    nh = h2 if h2 < hi else hi
    if nl <= nh:
        return nl, nh, False
    if l2 > hi:
        return hi, hi, l2 - hi > tol
    return lo, lo, lo - h2 > tol


# ------------------------------------------------------------------ the law


def _landing(E: float, V: float, A: float, vx: float, ax: float, jn: float, jp: float, an: float, ap: float,
             vn: float, vp: float) -> float:
    """The first landing jerk (:func:`landing_jerks`) when the landing keeps the jerks in ``[jn, jp]`` and
    the filter's own ``(vx, ax)`` in ``[vn, vp]`` x ``[an, ap]`` at its three samples, else NaN."""
    j1, j2, j3 = landing_jerks(E, V, A)
    if not (jn <= j1 <= jp and jn <= j2 <= jp and jn <= j3 <= jp):
        return math.nan
    for j in (j1, j2, j3):
        vx = vx + ax + 0.5 * j
        ax = ax + j
        if not (an <= ax <= ap and vn <= vx <= vp):
            return math.nan
    return j1


def _edge(E: float, V: float, A: float, jn: float, jp: float, ean: float, eap: float, lo: float, hi: float,
          d: float, guess: float) -> float:
    """The jerk of ``[lo, hi]`` farthest in the direction ``d`` whose next state's rest position
    (:func:`discrete_rest`) stays on the near side of the target (``d * rest <= 0``).

    The test is monotone in the jerk (the rest position is nondecreasing in each of ``E, V, A``, which
    all grow with the jerk).  First the far end, then the near end (when even it overshoots, it is the
    answer: the hardest brake allowed), then ``guess`` (the first jerk of the current stop: on the brake
    it is the answer, checked with one more test ``2^-42`` of the interval beyond it), else a bisection to
    the last bit (at most 100 halvings), in the same steps in both cores."""
    far, near = (hi, lo) if d > 0.0 else (lo, hi)
    if not d * discrete_rest(*_advance(E, V, A, far), jn, jp, ean, eap)[0] > 0.0:
        return far
    if d * discrete_rest(*_advance(E, V, A, near), jn, jp, ean, eap)[0] > 0.0:
        return near
    good, bad = near, far
    tol = (hi - lo) * 2.2737367544323206e-13
    if (good < guess < bad) or (bad < guess < good):
        if d * discrete_rest(*_advance(E, V, A, guess), jn, jp, ean, eap)[0] > 0.0:
            bad = guess
        else:
            good = guess
            nudge = guess + d * tol
            if ((good < nudge < bad) or (bad < nudge < good)) and \
                    d * discrete_rest(*_advance(E, V, A, nudge), jn, jp, ean, eap)[0] > 0.0:
                return guess
    for _ in range(100):  # to the last bit (or 2^-100 of the interval): the brake that follows must land
        mid = 0.5 * (good + bad)
        if mid == good or mid == bad:
            break
        if d * discrete_rest(*_advance(E, V, A, mid), jn, jp, ean, eap)[0] > 0.0:
            bad = mid
        else:
            good = mid
    return good


def jerk_law(E: float, V: float, A: float, vx: float, ax: float, jn: float, jp: float, an: float, ap: float,
             ean: float, eap: float, ean0: float, eap0: float, vn: float, vp: float, rv: float,
             ra: float) -> tuple[float, bool]:
    """The jerk of one sample (the module docstring's steps 1-3) and whether a range could not be met.

    Args:
        E, V, A: the normalised error ``((x - r)/T^3, (xdot - rdot)/T^2, (xddot - rddot)/T)``.
        vx, ax: the filter's own normalised velocity and acceleration ``(xdot/T^2, xddot/T)``.
        jn, jp: the jerk range, ``jn < 0 < jp`` (widened to contain zero).
        an, ap: the filter's normalised acceleration range ``(u_min/T, u_max/T)``.
        ean, eap: the error's acceleration range, ``ean < 0 < eap`` (``(u - rddot)/T``, widened).
        ean0, eap0: the same before widening.
        vn, vp: the filter's normalised velocity range ``(v_min/T^2, v_max/T^2)``, infinite for none.
        rv, ra: the reference's normalised velocity and acceleration ``(rdot/T^2, rddot/T)``.

    Returns ``(J, conflict)``, ``J`` in ``[jn, jp]``.
    """
    j = _landing(E, V, A, vx, ax, jn, jp, an, ap, vn, vp)
    if j == j:
        return j, False
    st = _stop(E, V, A, jn, jp, ean, eap)
    j = _long_landing(st, vn, vp, rv, ra, ean0 if st.sign > 0.0 else -eap0)
    if j == j:
        return (jn if j < jn else (jp if j > jp else j)), False
    lo, hi, bad_a = _meet(jn, jp, an - ax, ap - ax)
    vl, vh = _velocity_range(vx, ax, jn, jp, an, ap, vn, vp)
    lo, hi, bad_v = _meet(lo, hi, vl, vh)
    rest, guess = _oriented_rest(st, E, V, A, jn, jp, ean, eap)
    d = 1.0 if rest < 0.0 else -1.0
    return _edge(E, V, A, jn, jp, ean, eap, lo, hi, d, guess), bad_a or bad_v


# ------------------------------------------------------------------ conditioning


def _jerk_bound(j: float) -> float:
    """One jerk bound's magnitude rules: below ``U_TINY`` counts as zero (sign kept), a finite one beyond
    ``JERK_LIMIT`` is clipped there, infinities pass."""
    if -U_TINY < j < U_TINY:
        return j * 0.0
    if JERK_LIMIT < j < _INF:
        return JERK_LIMIT
    if -_INF < j < -JERK_LIMIT:
        return -JERK_LIMIT
    return j


def jerk_range(j_min: float, j_max: float, u_min: float, u_max: float, T: float) -> tuple[float, float]:
    """The jerk range as the law uses it: :func:`_jerk_bound` on each bound, then an infinite bound stands
    for ``+-max(JERK_CAP, M, (|u_min| + |u_max|)/T)`` (at most ``JERK_LIMIT``), ``M`` the larger magnitude
    of the finite jerk bounds.

    Args:
        j_min, j_max: the jerk bounds [path units/s^3] (no NaN).
        u_min, u_max: the conditioned acceleration bounds [path units/s^2] (finite).
        T: the sample time [s].
    """
    j_min = _jerk_bound(j_min)
    j_max = _jerk_bound(j_max)
    big = JERK_CAP
    if -_INF < j_min < _INF and abs(j_min) > big:
        big = abs(j_min)
    if -_INF < j_max < _INF and abs(j_max) > big:
        big = abs(j_max)
    sweep = (abs(u_min) + abs(u_max)) / T
    if sweep > big:
        big = JERK_LIMIT if sweep > JERK_LIMIT else sweep
    if j_min == _INF:
        j_min = big
    elif j_min == -_INF:
        j_min = -big
    if j_max == _INF:
        j_max = big
    elif j_max == -_INF:
        j_max = -big
    return j_min, j_max


class BoundConditioner3:
    """One sample's six bounds conditioned for the law, with explicit state: the last accepted value of
    each (initially jerk ``[0, 0]``, acceleration and velocity ``(-inf, inf)``).

    ``__call__(u_min, u_max, v_min, v_max, j_min, j_max, T)`` takes floats and returns
    ``(u_lo, u_hi, v_lo, v_hi, j_lo, j_hi, empty)``: NaN keeps the previous value, velocity bounds as in
    :class:`atls.core.pathfilter.BoundConditioner`, acceleration bounds by
    :func:`atls.core.pathfilter.accel_range`, jerk bounds by :func:`jerk_range`; an empty acceleration or
    jerk range becomes its midpoint, with ``empty`` True; an empty velocity range raises ``v_hi`` to ``v_lo``.
    """

    __slots__ = ("u_min", "u_max", "v_min", "v_max", "j_min", "j_max")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the last bounds (before a new run)."""
        self.u_min, self.u_max, self.v_min, self.v_max, self.j_min, self.j_max = -_INF, _INF, -_INF, _INF, 0.0, 0.0

    def __call__(self, u_min: float, u_max: float, v_min: float, v_max: float, j_min: float, j_max: float,
                 T: float) -> tuple[float, float, float, float, float, float, bool]:
        if u_min == u_min:
            self.u_min = u_min
        if u_max == u_max:
            self.u_max = u_max
        if v_min < V_LIMIT:  # NaN, +inf and huge positive lower bounds fail this test
            self.v_min = -_INF if v_min <= -V_LIMIT else v_min
        if v_max > -V_LIMIT:
            self.v_max = _INF if v_max >= V_LIMIT else v_max
        if j_min == j_min:
            self.j_min = j_min
        if j_max == j_max:
            self.j_max = j_max
        empty = False
        u_lo, u_hi = accel_range(self.u_min, self.u_max)
        if u_hi < u_lo:
            u_lo = u_hi = 0.5 * (u_lo + u_hi)
            empty = True
        j_lo, j_hi = jerk_range(self.j_min, self.j_max, u_lo, u_hi, T)
        if j_hi < j_lo:
            j_lo = j_hi = 0.5 * (j_lo + j_hi)
            empty = True
        v_lo = self.v_min
        v_hi = self.v_max
        return u_lo, u_hi, v_lo, (v_lo if v_hi < v_lo else v_hi), j_lo, j_hi, empty


class ReferenceHold3:
    """The reference ``(r, rdot, rddot)`` the law sees, with explicit state: the last one used.

    NaN or inf in any of the three: the last finite reference extrapolated at its acceleration,
    ``r = r' + T rdot' + T^2/2 rddot'``, ``rdot = rdot' + T rddot'``; before any finite sample
    ``(x_k, 0, 0)``.  ``|rdot|`` is clipped to ``V_LIMIT`` and ``|rddot|`` to ``ACCEL_LIMIT``.
    """

    __slots__ = ("r", "rdot", "rddot", "have")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the held reference (before a new run)."""
        self.r, self.rdot, self.rddot, self.have = 0.0, 0.0, 0.0, False

    def __call__(self, r: float, rdot: float, rddot: float, x: float, T: float) -> tuple[float, float, float]:
        if -_INF < r < _INF and -_INF < rdot < _INF and -_INF < rddot < _INF:
            self.have = True
        elif self.have:
            r = self.r + T * self.rdot + 0.5 * T * T * self.rddot
            rdot = self.rdot + T * self.rddot
            rddot = self.rddot
        else:
            r, rdot, rddot = x, 0.0, 0.0
        rdot = V_LIMIT if rdot > V_LIMIT else (-V_LIMIT if rdot < -V_LIMIT else rdot)
        rddot = ACCEL_LIMIT if rddot > ACCEL_LIMIT else (-ACCEL_LIMIT if rddot < -ACCEL_LIMIT else rddot)
        self.r = r
        self.rdot = rdot
        self.rddot = rddot
        return r, rdot, rddot


# ------------------------------------------------------------------ the core


def _arg(v) -> float:
    """A step argument as a float, accepting what the C core's ``PyFloat_AsDouble`` accepts."""
    t = type(v)
    if t is float:
        return v
    if hasattr(t, "__float__") or hasattr(t, "__index__"):
        return float(v)
    raise TypeError(f"must be real number, not {t.__name__}")


class PyCore3:
    """The third-order filter's state and step in pure Python (the reference implementation).

    ``atls/core/_cfilter3.c`` holds the same arithmetic in C, operation for operation (the tests check
    identical bits); :class:`ATLSFilter3` uses the C core when it is built and checked, this one otherwise.
    """

    __slots__ = ("T", "x", "xdot", "xddot", "x_lo", "xdot_lo", "xddot_lo", "ref", "bounds", "_h2", "_h3", "_T2",
                 "_T3")

    def __init__(self, T: float, x0: float, xdot0: float, xddot0: float) -> None:
        self.T = _arg(T)
        self._h2 = 0.5 * self.T * self.T
        self._h3 = self.T * self.T * self.T / 6.0
        self._T2 = self.T * self.T
        self._T3 = self._T2 * self.T
        self.ref = ReferenceHold3()
        self.bounds = BoundConditioner3()
        self.reset(x0, xdot0, xddot0)

    def reset(self, x0: float, xdot0: float, xddot0: float) -> None:
        """Set the state to ``x0`` [path units], ``xdot0`` [path units/s], ``xddot0`` [path units/s^2] (real
        numbers, else TypeError) and forget the reference and bound history."""
        x0, xdot0, xddot0 = _arg(x0), _arg(xdot0), _arg(xddot0)
        self.x, self.xdot, self.xddot = x0, xdot0, xddot0
        self.x_lo, self.xdot_lo, self.xddot_lo = 0.0, 0.0, 0.0
        self.ref.reset()
        self.bounds.reset()

    def step(self, r: float, rdot: float, rddot: float, bounds: Bounds3, /) -> Sample3:
        """One sample: the reference ``r`` [path units], ``rdot`` [path units/s], ``rddot`` [path units/s^2]
        held and clipped into the ``bounds`` (a :class:`Bounds3`), the bounds conditioned, the jerk of
        :func:`jerk_law` clipped into the jerk range, then the triple integrator's update.  Returns the
        :class:`Sample3` of instant k (the state before the update, and the jerk); TypeError, changing
        nothing, for a non-real argument or ``bounds`` of other than six values."""
        if type(r) is not float:
            r = _arg(r)
        if type(rdot) is not float:
            rdot = _arg(rdot)
        if type(rddot) is not float:
            rddot = _arg(rddot)
        if not isinstance(bounds, tuple):
            bounds = tuple(bounds)
        if len(bounds) != 6:
            raise TypeError("bounds must hold 6 values (u_min, u_max, v_min, v_max, j_min, j_max)")
        b = [v if type(v) is float else _arg(v) for v in bounds]
        T = self.T
        x, v, a = self.x, self.xdot, self.xddot
        r, rdot, rddot = self.ref(r, rdot, rddot, x, T)
        u_lo, u_hi, v_lo, v_hi, j_lo, j_hi, empty = self.bounds(b[0], b[1], b[2], b[3], b[4], b[5], T)
        rdot = v_hi if rdot > v_hi else (v_lo if rdot < v_lo else rdot)  # the second-order filter's (31)
        rddot = u_hi if rddot > u_hi else (u_lo if rddot < u_lo else rddot)
        xl, vl, al = self.x_lo, self.xdot_lo, self.xddot_lo
        e = (x - r) + xl
        e = FAR if e > FAR else (-FAR if e < -FAR else e)
        T2 = self._T2
        ean0, eap0 = u_lo - rddot, u_hi - rddot
        ean, eap = widen_to_zero(ean0, eap0)
        jn, jp = widen_to_zero(j_lo, j_hi)
        J, conflict = jerk_law(e / self._T3, ((v - rdot) + vl) / T2, ((a - rddot) + al) / T, v / T2, a / T, jn, jp,
                               u_lo / T, u_hi / T, ean / T, eap / T, ean0 / T, eap0 / T, v_lo / T2, v_hi / T2,
                               rdot / T2, rddot / T)
        J = j_lo if J < j_lo else (j_hi if J > j_hi else J)
        # the update in double-word arithmetic: each increment's rounding is kept in the low words
        h2 = self._h2
        hi, lo = two_sum(x, T * v + h2 * a + self._h3 * J)
        self.x, self.x_lo = two_sum(hi, xl + (lo + (T * vl + h2 * al)))
        hi, lo = two_sum(v, T * a + h2 * J)
        self.xdot, self.xdot_lo = two_sum(hi, vl + (lo + T * al))
        hi, lo = two_sum(a, T * J)
        self.xddot, self.xddot_lo = two_sum(hi, al + lo)
        return Sample3(x, v, a, J, empty or conflict)


def _same_bits(a, b) -> bool:
    return all(u.hex() == v.hex() for u, v in zip(a, b))


def _check_script():
    """A short input script through every branch: the first-use check of the C core."""
    nan, inf = math.nan, math.inf
    b = (-2.0, 1.0, -0.5, 0.8, -30.0, 50.0)
    script = [(0.05, 0.0, 0.0, b)] * 60
    script += [(0.05 + 0.001 * k, 0.3, 0.1, (-2.0, 1.5, -0.2, 0.9, -40.0, 20.0 + k)) for k in range(30)]
    script += [(nan, 0.1, 0.0, b), (0.2, nan, inf, (-3.0, -0.5, nan, 1.0, 5.0, -5.0)),
               (0.2, 0.2, 0.0, (2.0, -1.0, 0.0, 1.0, -inf, inf)),
               (1e120, 1e120, 1e40, (-inf, inf, 1e306, -1e306, 1e-200, 1e50)),
               (-3.0, 1e300, -1e300, (-1e-8, inf, -1.0, 0.4, -1e9, 1e-9)),
               (0.5, 0.1, 0.0, (1e-200, 1e12, -inf, inf, 0.0, 0.0))]
    script += [(0.3, 0.0, 0.0, (-1.5, 0.8, -0.3, 1.2, -7.0, 3.0))] * 40
    return script


def _cores_agree(core) -> bool:
    try:
        return _run_check(core)
    except Exception:  # noqa: BLE001 - a core that raises on the check script is not usable either
        return False


def _run_check(core) -> bool:
    c, p = core(1e-3, 0.01, 0.2, -0.1), PyCore3(1e-3, 0.01, 0.2, -0.1)
    for r, rdot, rddot, b in _check_script():
        sc, sp = c.step(r, rdot, rddot, b), p.step(r, rdot, rddot, b)
        if not (_same_bits(sc[:4], sp[:4]) and sc[4] == sp[4]):
            return False
    return _same_bits((c.x, c.xdot, c.xddot), (p.x, p.xdot, p.xddot))


_C_CONSTANTS = ("ACCEL_CAP", "ACCEL_LIMIT", "U_TINY", "ZERO_MARGIN", "V_LIMIT", "FAR", "JERK_CAP", "JERK_LIMIT",
                "STOP_HORIZON")


def _constants() -> dict[str, float]:
    return {"ACCEL_CAP": ACCEL_CAP, "ACCEL_LIMIT": ACCEL_LIMIT, "U_TINY": U_TINY, "ZERO_MARGIN": ZERO_MARGIN,
            "V_LIMIT": V_LIMIT, "FAR": FAR, "JERK_CAP": JERK_CAP, "JERK_LIMIT": JERK_LIMIT,
            "STOP_HORIZON": STOP_HORIZON}


def _load_core():
    """``(core class, implementation name, problem)``: the C core when it is usable (:func:`compiled.load_core`)."""
    return compiled.load_core("core._cfilter3", "CORE_VERSION3", CORE_VERSION3, _constants(), _cores_agree, "Core3",
                              PyCore3, "atls.core._cfilter3")


# IMPLEMENTATION, C_CORE_PROBLEM (and _Core): plain module attributes once the check has run, on the
# first call of _settled() or the first read of one of them (atls.core.compiled.settle)
_settled, __getattr__ = compiled.settled_on_first_use(
    globals(), ("_Core", "IMPLEMENTATION", "C_CORE_PROBLEM"), _load_core,
    "the third-order filter uses its pure-Python core", CoreFallbackWarning)


def _real(name: str, value, limit: float) -> float:
    """``value`` as a float when it is a finite real number of magnitude at most ``limit``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if abs(v) > limit:
        raise ValueError(f"{name} must be at most {limit:g} in magnitude, got {value!r}")
    return v


class ATLSFilter3:
    """Minimum-time tracker of ``(r, rdot, rddot)`` under time-varying bounds on the velocity, the
    acceleration and the jerk (the module docstring gives the law, the guarantees and the degenerate cases).

    >>> f = ATLSFilter3(T=1e-3)
    >>> s = f.step(1.0, 0.0, 0.0, Bounds3(u_min=-2.0, u_max=1.0, v_min=-0.5, v_max=0.5, j_min=-10.0, j_max=10.0))
    >>> (s.x, s.xdot, s.xddot, s.xdddot)
    (0.0, 0.0, 0.0, 10.0)

    ``step(r, rdot, rddot, bounds)`` returns the :class:`Sample3` of instant k (the state before the update
    and the jerk held over the sample) and advances the state to k+1; ``x``, ``xdot``, ``xddot`` and
    ``state`` read the state, ``reset`` sets it.  ``implementation`` is ``"C"`` or ``"Python"``.
    """

    def __init__(self, T: float, x0: float = 0.0, xdot0: float = 0.0, xddot0: float = 0.0, *,
                 pure_python: bool = False) -> None:
        ok = isinstance(T, numbers.Real) and not isinstance(T, bool) and T_MIN <= T <= T_MAX
        if not ok:
            raise ValueError(f"T must be a sampling time in [{T_MIN:g}, {T_MAX:g}] s, got {T!r}")
        t = float(T)
        self.T = t
        core = PyCore3 if pure_python else _settled()[0]
        self.implementation = "Python" if core is PyCore3 else "C"
        self._core = core(t, *self._initial(x0, xdot0, xddot0))
        # the core's step, bound once: no Python frame between the caller and the core
        self.step = self._core.step

    @staticmethod
    def _initial(x0, xdot0, xddot0) -> tuple[float, float, float]:
        return (_real("x0", x0, STATE_LIMIT), _real("xdot0", xdot0, STATE_LIMIT),
                _real("xddot0", xddot0, ACCEL_LIMIT))

    def reset(self, x0: float = 0.0, xdot0: float = 0.0, xddot0: float = 0.0) -> None:
        """Set the state ``(x_k, xdot_k, xddot_k)`` to ``x0`` [path units], ``xdot0`` [path units/s],
        ``xddot0`` [path units/s^2] and forget the reference and bound history; ValueError when one is not
        finite or beyond ``STATE_LIMIT`` (``ACCEL_LIMIT`` for ``xddot0``)."""
        self._core.reset(*self._initial(x0, xdot0, xddot0))

    @property
    def x(self) -> float:
        """The path position ``x_k`` [path units] that the next ``step`` starts from."""
        return self._core.x

    @property
    def xdot(self) -> float:
        """The path velocity ``xdot_k`` [path units/s] that the next ``step`` starts from."""
        return self._core.xdot

    @property
    def xddot(self) -> float:
        """The path acceleration ``xddot_k`` [path units/s^2] that the next ``step`` starts from."""
        return self._core.xddot

    @property
    def state(self) -> tuple[float, float, float]:
        """The state ``(x_k, xdot_k, xddot_k)`` that the next ``step`` starts from."""
        c = self._core
        return (c.x, c.xdot, c.xddot)

    def step(self, r: float, rdot: float, rddot: float, bounds: Bounds3, /) -> Sample3:  # replaced per instance
        """One sample: the jerk of :func:`jerk_law`, then the triple integrator's update.

        ``r``, ``rdot``, ``rddot``: the reference position [path units], velocity [path units/s] and
        acceleration [path units/s^2]; ``bounds``: this sample's :class:`Bounds3`.  Returns the
        :class:`Sample3` ``(x_k, xdot_k, xddot_k, xdddot_k, infeasible)`` of instant k."""
        return self._core.step(r, rdot, rddot, bounds)
