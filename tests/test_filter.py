"""Tests of the ATLS filter (atls/core/filter.py) against the claims of Sec. III of
Gerelli & Guarino Lo Bianco, IEEE TIE 2009 (Problem 2 and eqs. 17-31) and the
behaviour on degenerate inputs documented in the module docstring.

Every claim is checked on many seeded random cases with asymmetric bounds; the
optimality claims are checked against an independent linear program over the
input sequence (scipy.optimize.linprog / HiGHS) and, for 2000 long rest-to-rest
moves, against the exact discrete minimum in rational arithmetic
(atls.core.pathfilter.rest_to_rest_min_steps, itself checked against HiGHS in
tests/test_pathfilter.py).  Section 8 holds every reproduction of issue 12.

Tolerances used throughout (``scale = max(1, |r|)``):

* reached / tracking: ``|x - r| <= 1e-12 scale`` and ``T |xdot - rdot| <= 1e-12 scale``.
  The velocity error is measured as the position error it makes in one sample:
  a dead-beat law that corrects a rounding error ``e`` in ``x`` within a step
  moves ``xdot`` by about ``e / T``, so ``|xdot - rdot|`` itself is only good to
  ``ulp(r) / T`` (measured: ``T |xdot - rdot| / scale <= 6e-15``).
* velocity bounds: ``V_TOL = 1e-12`` absolute (velocities are O(1) here; the
  filter lands on a bound to within a few ulps: measured <= 5 ulps of the larger bound).
* acceleration bounds: exact (no tolerance); the law multiplies a bound by a
  saturated factor of magnitude <= 1, which IEEE rounding cannot push outside.
"""

from __future__ import annotations

import doctest
import functools
import math
import random
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.optimize import linprog
from scipy.sparse import coo_matrix

import atls.core.filter as filter_module
from atls.core.filter import ACCEL_CAP, ACCEL_LIMIT, VEL_RTOL, ZERO_MARGIN, ATLSFilter, Bounds, Sample, control_law
from atls.core.pathfilter import rest_to_rest_min_steps

INF = math.inf
NAN = math.nan
REACH_RTOL = 1e-12
V_TOL = 1e-12
T_CHOICES = (0.01, 0.02, 0.05)


# --------------------------------------------------------------------------- LP
# The minimum number of steps is computed by a linear program in the error
# coordinates y = x - r, ydot = xdot - rdot of a reference moving at constant
# rdot (rdot = 0: a constant reference).  The discrete dynamics of the error
# are those of (17): y_{k+1} = y_k + T ydot_k + T^2/2 u_k, ydot_{k+1} = ydot_k + T u_k,
# and xdot in [v_min, v_max] becomes ydot in [v_min - rdot, v_max - rdot].
# Variables: u_0..u_{N-1}, ydot_1..ydot_N, y_1..y_N, t; minimise t subject to
# |y_N| <= t, |ydot_N| <= t.  The minimum residual is 0 exactly when the target
# can be reached in N steps; feasibility is monotone in N because from (0, 0)
# the input u = 0 keeps the error at (0, 0) (0 is in [v_lo, v_hi]).

LP_FEAS_TOL = 1e-9  # residual below this: reachable in N steps
LP_GAP_TOL = 1e-7  # residual of N* - 1 must exceed this to certify infeasibility
_HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def lp_residual(N, y0, yd0, u_min, u_max, v_lo, v_hi, T):
    """Smallest max(|y_N|, |ydot_N|) over admissible input sequences of length N."""
    if N == 0:
        return max(abs(y0), abs(yd0))
    k = np.arange(N)
    iu, iv, ip, it = k, N + k, 2 * N + k, 3 * N  # iv[k] is ydot_{k+1}, ip[k] is y_{k+1}
    ev, ep = 2 * k, 2 * k + 1  # equality rows of the velocity and position updates
    rows = np.concatenate([ev, ev, ev[1:], ep, ep, ep[1:], ep[1:]])
    cols = np.concatenate([iv, iu, iv[:-1], ip, iu, ip[:-1], iv[:-1]])
    vals = np.concatenate(
        [np.ones(N), np.full(N, -T), -np.ones(N - 1), np.ones(N), np.full(N, -0.5 * T * T), -np.ones(N - 1), np.full(N - 1, -T)]
    )
    a_eq = coo_matrix((vals, (rows, cols)), shape=(2 * N, 3 * N + 1)).tocsr()
    b_eq = np.zeros(2 * N)
    b_eq[0] = yd0
    b_eq[1] = y0 + T * yd0
    a_ub = coo_matrix(
        ([1.0, -1, -1, -1, 1, -1, -1, -1], ([0, 0, 1, 1, 2, 2, 3, 3], [ip[-1], it, ip[-1], it, iv[-1], it, iv[-1], it])),
        shape=(4, 3 * N + 1),
    ).tocsr()
    c = np.zeros(3 * N + 1)
    c[it] = 1.0
    v_bounds = (None if v_lo == -INF else v_lo, None if v_hi == INF else v_hi)
    bounds = [(u_min, u_max)] * N + [v_bounds] * N + [(None, None)] * N + [(0.0, None)]
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(4), A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs", options=_HIGHS)
    assert res.status == 0, res.message
    return float(res.fun)


def lp_min_steps(y0, yd0, u_min, u_max, v_lo, v_hi, T, cap=2048):
    """(N*, residual of N* - 1): the smallest N with an LP-feasible input sequence.

    Independent of the filter: doubling from 16 until feasible, then bisection.
    Returns (None, None) if not reachable within ``cap`` steps.
    """
    ok = lambda n: lp_residual(n, y0, yd0, u_min, u_max, v_lo, v_hi, T) <= LP_FEAS_TOL  # noqa: E731
    if ok(0):
        return 0, None
    lo, hi = 0, 16
    while not ok(hi):
        lo, hi = hi, 2 * hi
        if hi > cap:
            return None, None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi, lp_residual(hi - 1, y0, yd0, u_min, u_max, v_lo, v_hi, T)


# ------------------------------------------------------------------ helpers


def reached(x, xdot, r, rdot, T):
    scale = max(1.0, abs(r))
    return abs(x - r) <= REACH_RTOL * scale and T * abs(xdot - rdot) <= REACH_RTOL * scale


def is_level(u, level, b):
    """u equals level to 1e-9 relative to the larger acceleration bound."""
    return abs(u - level) <= 1e-9 * max(abs(b.u_min), abs(b.u_max))


def random_bounds(rng, robot):
    """Asymmetric bounds: |u_min| and u_max drawn independently; v_min = 0 (robot) or < 0."""
    u_min = -rng.uniform(0.3, 5.0)
    u_max = rng.uniform(0.3, 5.0)
    v_max = rng.uniform(0.3, 2.0)
    v_min = 0.0 if robot else -rng.uniform(0.3, 2.0)
    return Bounds(u_min, u_max, v_min, v_max)


def random_start(rng, b):
    """x0 and a feasible xdot0, on a bound or at rest in some cases."""
    p = rng.random()
    if p < 0.1:
        xd0 = b.v_max
    elif p < 0.2:
        xd0 = b.v_min
    elif p < 0.25:
        xd0 = 0.0
    else:
        xd0 = rng.uniform(b.v_min, b.v_max)
    return rng.uniform(-1.0, 1.0), float(xd0)


@functools.lru_cache(maxsize=None)
def constant_reference_case(seed):
    """A random transient toward a constant reference, certified by the LP.

    Returns (T, bounds, x0, xd0, r, N*).  In the robot case (v_min = 0) the
    reference is put ahead of the braking distance, so that it can be reached.
    Cases whose N* - 1 residual is too close to the LP's tolerance (the target
    almost on the boundary of the (N*-1)-step reachable set) are redrawn.
    """
    rng = np.random.default_rng([2009, seed])
    for _ in range(20):
        T = T_CHOICES[seed % len(T_CHOICES)]
        b = random_bounds(rng, robot=seed % 2 == 0)
        x0, xd0 = random_start(rng, b)
        if b.v_min == 0.0:
            r = x0 + xd0**2 / (2 * -b.u_min) + T * xd0 + rng.uniform(0.0, 1.0)
        else:
            r = x0 + rng.uniform(-1.0, 1.0)
        n_star, res_prev = lp_min_steps(x0 - r, xd0, b.u_min, b.u_max, b.v_min, b.v_max, T)
        assert n_star is not None, "test generator: reference not reachable"
        if n_star == 0 or res_prev > LP_GAP_TOL:
            return T, b, x0, xd0, float(r), n_star
    raise AssertionError("could not draw an unambiguous case")  # pragma: no cover


# ------------------------------------------------------- 1. acceleration bounds


def _bound_sequence(rng, mode, n):
    """Bounds for n steps: held, redrawn every step, piecewise constant, or smooth."""

    def draw():
        u_min, u_max = -rng.uniform(0.05, 5.0), rng.uniform(0.05, 5.0)
        p = rng.random()
        if p < 0.08:  # range that excludes zero (u_min <= u_max), e.g. gravity
            u_min, u_max = sorted(rng.uniform(0.0, 3.0, 2))
        elif p < 0.16:
            u_min, u_max = sorted(-rng.uniform(0.0, 3.0, 2))
        v_min = 0.0 if rng.random() < 0.5 else -rng.uniform(0.0, 2.0)
        return Bounds(float(u_min), float(u_max), v_min, rng.uniform(0.0, 2.0))

    if mode == "held":
        return [draw()] * n
    if mode == "every_step":
        return [draw() for _ in range(n)]
    if mode == "piecewise":
        out, b = [], draw()
        for _ in range(n):
            if rng.random() < 0.05:
                b = draw()
            out.append(b)
        return out
    t = np.arange(n) * 0.01
    ph = rng.uniform(0, 2 * np.pi, 4)
    return [
        Bounds(-(1.0 + 0.9 * math.sin(3 * tk + ph[0])), 1.5 + 1.4 * math.cos(5 * tk + ph[1]), 0.0, 0.8 + 0.7 * math.sin(2 * tk + ph[2]))
        for tk in t
    ]


MODES = ["held", "every_step", "piecewise", "smooth"]


@pytest.mark.parametrize("mode", MODES)
def test_xddot_within_acceleration_bounds_every_step(mode):
    """Requirement 1 of Problem 2: U^- <= xddot <= U^+ at every step, bounds changing or not."""
    rng = np.random.default_rng([1, MODES.index(mode)])
    n_seq, n_steps = 60, 400
    for _ in range(n_seq):
        T = float(rng.choice([1e-3, 1e-2, 5e-2]))
        f = ATLSFilter(T, rng.uniform(-1, 1), rng.uniform(-1, 1))
        r, rdot = rng.uniform(-1, 1), rng.uniform(-3, 3)
        for b in _bound_sequence(rng, mode, n_steps):
            if rng.random() < 0.05:
                rdot = rng.uniform(-3, 3)  # reference velocity jumps, often outside [v_min, v_max]
            if rng.random() < 0.01:
                r += rng.uniform(-1, 1)  # reference position jumps
            s = f.step(r, rdot, b)
            r += T * rdot
            assert b.u_min <= s.xddot <= b.u_max, (b, s)
            assert not s.infeasible
            assert all(math.isfinite(v) for v in (s.x, s.xdot, s.xddot))


def test_control_law_output_within_bounds():
    """control_law returns u in [u_min, u_max] for any state (rdot inside the velocity range, as (31) ensures)."""
    rng = np.random.default_rng(3)
    for _ in range(20000):
        u_min, u_max = -(10 ** rng.uniform(-3, 3)), 10 ** rng.uniform(-3, 3)
        v_min, v_max = sorted(rng.normal(0, 2, 2))
        rdot = rng.uniform(v_min, v_max)
        T = 10 ** rng.uniform(-4, -1)
        y, ydot = rng.normal(0, 10 ** rng.uniform(-6, 2)), rng.normal(0, 10 ** rng.uniform(-6, 2))
        u = control_law(y, ydot, rdot, u_min, u_max, v_min, v_max, T)
        assert u_min <= u <= u_max


# ------------------------------------------------------- 2. minimum time (LP)


@pytest.mark.parametrize("compensated", [False, True], ids=["plain", "compensated"])
@pytest.mark.parametrize("seed", range(240))
def test_constant_reference_reached_in_lp_minimum_steps(seed, compensated):
    """Requirement 4 with rdot = 0: x = r, xdot = 0 reached in exactly the LP's N* steps, then held.

    Even seeds are the robot case v_min = 0, odd seeds have v_min < 0; T cycles over T_CHOICES.
    The LP certifies N* (feasible with residual <= 1e-9, N* - 1 infeasible with residual > 1e-7).
    These transients are short (at most a few hundred steps): the drift of the plain double
    state is far below the tolerance here (see test_rest_to_rest_exact_minimum for long moves).
    """
    T, b, x0, xd0, r, n_star = constant_reference_case(seed)
    f = ATLSFilter(T, x0, xd0, compensated=compensated)
    n_reached = None
    hold = 200
    for k in range(n_star + hold + 1):
        x, xdot = f.state
        if k > 0:  # the state after each step respects the velocity bounds
            assert b.v_min - V_TOL <= xdot <= b.v_max + V_TOL, (k, xdot)
        if n_reached is None and reached(x, xdot, r, 0.0, T):
            n_reached = k
        if n_reached is not None:  # once reached, it stays there exactly
            assert reached(x, xdot, r, 0.0, T), (k, x - r, xdot)
        s = f.step(r, 0.0, b)
        assert b.u_min <= s.xddot <= b.u_max
    assert n_reached == n_star, f"filter reached in {n_reached} steps, LP minimum is {n_star}"


@pytest.mark.parametrize("from_above", [True, False])
def test_dead_beat_from_the_switching_line(from_above):
    """s = y/T + ydot/2 == 0 exactly, the state of the last step of every landing
    (one step of u = -ydot/T reaches the origin).  (24) puts s == 0 on the left side,
    and (29) must use that same side; the paper's literal test ``z >= 0`` (z is -0.0
    there) takes the other branch and, with asymmetric bounds, overshoots.

    Random cases with a dyadic T and dyadic ydot, so that s is computed exactly 0;
    the landing must take exactly one step (the minimum: y != 0).
    """
    rng = np.random.default_rng(17 + from_above)
    used = 0
    for _ in range(400):
        T = 2.0 ** -int(rng.integers(1, 8))
        b = random_bounds(rng, robot=not from_above)
        a_max = abs(b.u_max if from_above else b.u_min)  # the one step needs u = -ydot/T
        ydot = float(np.float32(rng.uniform(0.05, 0.999) * a_max * T))  # short mantissa
        ydot = -ydot if from_above else ydot
        y = -T * ydot / 2  # exact: T is a power of two
        r = float(np.float32(rng.uniform(-1, 1)))
        c = 0.0 if rng.random() < 0.5 else float(np.float32(rng.uniform(b.v_min, b.v_max)))
        x0, xd0 = r + y, c + ydot
        if x0 - r != y or xd0 - c != ydot or not b.v_min <= xd0 <= b.v_max:
            continue  # s would not be computed as exactly 0, or xdot0 infeasible
        assert y / T + ydot / 2 == 0.0
        f = ATLSFilter(T, x0, xd0)
        s = f.step(r, c, b)
        assert reached(*f.state, r + T * c, c, T), (T, b, y, ydot, c, s, f.state)
        used += 1
    assert used >= 200


# ------------------------------ 2b. minimum time against the exact discrete optimum
# Rest to rest, the exact minimum N* is a closed formula in rational arithmetic
# (atls.core.pathfilter.rest_to_rest_min_steps, checked against HiGHS in test_pathfilter.py).
# "Settled at k": |x_j - r| <= SETTLE_RTOL max(1, |r|) and T |xdot_j| <= SETTLE_RTOL max(1, |r|)
# for every j >= k (checked over the window up to N* + 3; the filter is dead-beat after it).

SETTLE_RTOL = 1e-13
MOVES = 2000


def _issue_move(rng):
    """A rest-to-rest move as issue 12 drew them: T = 1e-3, from x = 0 to r in [-10, 10]."""
    r = rng.uniform(-10, 10)
    b = Bounds(rng.uniform(-10, -0.1), rng.uniform(0.1, 10), rng.uniform(-3, -0.05), rng.uniform(0.05, 3))
    return r, b


def settle_offset(r, b, T, compensated, x0=0.0):
    """(settle index - N*, N*, shortfall of N* - 1 steps) of one rest-to-rest move."""
    n_star, short = rest_to_rest_min_steps(r - x0, *b, T)
    f = ATLSFilter(T, x0, 0.0, compensated=compensated)
    step = f.step
    for _ in range(n_star - 2):
        step(r, 0.0, b)
    tol = SETTLE_RTOL * max(1.0, abs(r))
    ok = []
    for _ in range(6):  # states N* - 2 .. N* + 3
        x, xdot = f.state
        ok.append(abs(x - r) <= tol and T * abs(xdot) <= tol)
        step(r, 0.0, b)
    j = len(ok)
    while j > 0 and ok[j - 1]:
        j -= 1
    assert j < len(ok), "not settled by N* + 3"
    return j - 2, n_star, short


@functools.lru_cache(maxsize=None)
def _moves_outcome(compensated):
    rng = random.Random(2009)
    out = []
    for _ in range(MOVES):
        r, b = _issue_move(rng)
        out.append((settle_offset(r, b, 1e-3, compensated), r, b))
    return out


def test_rest_to_rest_exact_minimum_compensated():
    """The claim: with the double-word state every move settles at exactly N* (2000 moves as
    issue 12 drew them; the soak, benchmarks/filter_soak.py, runs 100,000)."""
    for (off, n_star, short), r, b in _moves_outcome(True):
        early_ok = off == -1 and -short <= 2 * SETTLE_RTOL * max(1.0, abs(r))  # N* - 1 within tolerance
        assert off == 0 or early_ok, (off, n_star, r, b)


def test_rest_to_rest_plain_state_is_late_by_one_step_at_most():
    """The paper's arithmetic in doubles (the default): law C brakes at U^- on the boundary of
    what it can still stop from, so the rounding drift of (17) accumulated while braking is
    not corrected and the landing takes one step more.  Measured here: 36 moves of 2000
    (1.8 %), each exactly one step late; never early, never later."""
    offs = [off for (off, _, _), _, _ in _moves_outcome(False)]
    assert set(offs) <= {0, 1}
    late = offs.count(1)
    assert 0 < late <= 0.04 * MOVES, late


def test_worked_example_of_a_late_settle():
    """Issue 12's example.  N* = 6555 (shortfall of 6554 steps: 2.7 % of a cruise step T v+).
    Plain state: after 2870 steps braking at U^- the drift of x is 1.3e-12 = 720 ulp(r); at
    k = 6554 the one-step landing needs y = -T ydot / 2 and misses it by that drift, so x is
    within 6.4e-13 at N* but xdot = -1.28e-9, zeroed at N* + 1.  Compensated: N* exactly."""
    T, r = 1e-3, 9.953771759583030
    b = Bounds(-0.6937585482947113, 8.163840553531978, -0.19863225188908373, 1.992293296516101)
    n_star, short = rest_to_rest_min_steps(r, *b, T)
    assert n_star == 6555 and 0.02 < float(-short) / (T * b.v_max) < 0.03
    f = ATLSFilter(T, compensated=False)
    for _ in range(n_star - 1):
        f.step(r, 0.0, b)
    x, xdot = f.state
    assert abs((x - r) + T * xdot / 2) > 1e-12  # off the one-step landing line by the drift
    f.step(r, 0.0, b)
    assert abs(f.x - r) < 1e-12 and abs(f.xdot) > 1e-9  # "reached" to 1e-12, but still moving
    f.step(r, 0.0, b)
    assert abs(f.x - r) <= 2e-15 and abs(f.xdot) < 1e-12
    assert settle_offset(r, b, T, False)[0] == 1
    assert settle_offset(r, b, T, True)[0] == 0
    # the issue's second example: feasible in 5402 steps (HiGHS), the plain state takes 5403
    r2 = 9.481192735380741
    b2 = Bounds(-1.5193918351902325, 3.922833404352007, -1.0575453999057458, 2.1434223450889838)
    assert settle_offset(r2, b2, T, True)[:2] == (0, 5402)
    assert settle_offset(r2, b2, T, False)[:2] == (1, 5402)


# ----------------------------------------- 3. tracking, abandon and re-hook


def _run_segment(f, r, c, b, n, T):
    """Feed the ramp r_k = r + c k T for n steps; return r after it and the samples."""
    samples = []
    for _ in range(n):
        s = f.step(r, c, b)
        samples.append((r, s))
        r += T * c
    return r, samples


def _hook_and_follow(f, r, c, b, T, follow=120):
    """Check requirement 4/5 for a ramp at velocity c in [v_min, v_max].

    From the filter's current state, the LP in error coordinates gives N*; the
    filter must hook (x = r, xdot = c) after exactly N* samples and then follow
    the ramp exactly.  Returns r after the segment and N*.
    """
    x, xdot = f.state
    n_star, res_prev = lp_min_steps(x - r, xdot - c, b.u_min, b.u_max, b.v_min - c, b.v_max - c, T)
    assert n_star is not None, "test generator: ramp not reachable within the LP cap"
    certain = n_star == 0 or res_prev > LP_GAP_TOL
    n_hook = None
    for k in range(n_star + follow):
        x, xdot = f.state
        if n_hook is None and reached(x, xdot, r, c, T):
            n_hook = k
        if n_hook is not None:
            assert reached(x, xdot, r, c, T), ("lost a feasible ramp", k, x - r, xdot - c)
        s = f.step(r, c, b)
        assert b.u_min <= s.xddot <= b.u_max
        assert b.v_min - V_TOL <= f.state[1] <= b.v_max + V_TOL
        r += T * c
    if certain:
        assert n_hook == n_star, f"hooked after {n_hook} steps, LP minimum is {n_star}"
    else:  # N* - 1 within the LP's tolerance of feasible: either answer is right
        assert n_hook in (n_star - 1, n_star)
    return r, n_star


@pytest.mark.parametrize("seed", range(40))
def test_ramp_hooked_followed_abandoned_and_rehooked_in_minimum_time(seed):
    """Requirements 4 and 5 of Problem 2 on a piecewise-constant-velocity reference.

    Segments: (A) a feasible ramp, hooked from a random state; (B) a ramp too fast
    for the bounds (rdot > v_max, or rdot < v_min < 0), during which x falls
    further behind at every step; (C) a feasible ramp again, re-hooked; (D) a
    jump of rdot inside the bounds (a discontinuous reference derivative),
    re-hooked.  Every (re-)hook takes exactly the LP's minimum number of steps,
    and between hooks x == r, xdot == rdot.
    """
    rng = np.random.default_rng([31, seed])
    T = T_CHOICES[seed % len(T_CHOICES)]
    b = random_bounds(rng, robot=seed % 2 == 0)
    span = b.v_max - b.v_min
    inside = lambda lo, hi: float(rng.uniform(b.v_min + lo * span, b.v_max - hi * span))  # noqa: E731
    x0, xd0 = random_start(rng, b)
    f = ATLSFilter(T, x0, xd0)

    r = x0 + rng.uniform(-0.3, 0.5)
    r, _ = _hook_and_follow(f, r, inside(0.15, 0.1), b, T)  # (A)

    backwards = b.v_min < 0 and seed % 4 == 1
    c_fast = b.v_min * rng.uniform(1.3, 2.5) if backwards else b.v_max * rng.uniform(1.3, 2.5)
    lag = [abs(r - f.state[0])]
    n_fast = max(5, math.ceil(rng.uniform(0.1, 0.6) / (T * abs(c_fast - (b.v_min if backwards else b.v_max)))))
    r, samples = _run_segment(f, r, c_fast, b, n_fast, T)  # (B)
    for r_k, s in samples:
        assert b.v_min - V_TOL <= s.xdot <= b.v_max + V_TOL
        assert b.u_min <= s.xddot <= b.u_max
    lag += [abs(r_k - s.x) for r_k, s in samples[1:]] + [abs(r - f.state[0])]
    assert all(l2 > l1 for l1, l2 in zip(lag, lag[1:])), "x must fall further behind a too-fast reference"

    # (C): slow enough to catch up in a reasonable number of steps
    c_back = inside(0.35, 0.1) if backwards else inside(0.1, 0.35)
    r, _ = _hook_and_follow(f, r, c_back, b, T)
    r, _ = _hook_and_follow(f, r, inside(0.1, 0.1), b, T)  # (D)


# --------------------------------------------- 4. velocity saturation (31), req. 3


@pytest.mark.parametrize("seed", range(60))
def test_velocity_saturation_and_shrinking_bound(seed):
    """(31) and requirement 3 of Problem 2.

    1. rdot > v_max held: xdot reaches v_max in ceil((v_max - xdot0)/(T U^+)) steps with
       u = U^+ on all but the last, never exceeds it, and stays on it.
    2. v_max then shrinks below xdot: xdot is back inside after exactly
       n = ceil((xdot - v_max_new)/(T |U^-|)) steps, with u = U^- on the first n - 1
       and U^- <= u <= 0 on the last, and stays inside.
    3. The mirror image with rdot < v_min < 0 and v_min raised (seeds = 3 mod 4).
    """
    rng = np.random.default_rng([41, seed])
    T = T_CHOICES[seed % len(T_CHOICES)]
    b = random_bounds(rng, robot=seed % 2 == 0)
    up = seed % 2 == 0 or seed % 4 == 1  # direction of the too-fast reference
    sgn = 1.0 if up else -1.0
    v_lim = b.v_max if up else b.v_min  # the bound that rdot exceeds
    u_push, u_back = (b.u_max, b.u_min) if up else (b.u_min, b.u_max)
    x0 = rng.uniform(-1, 1)
    xd0 = float(rng.uniform(b.v_min, b.v_max - 0.05 * (b.v_max - b.v_min))) if up else float(rng.uniform(b.v_min + 0.05 * (b.v_max - b.v_min), b.v_max))
    c = v_lim + sgn * rng.uniform(0.1, 2.0)
    f = ATLSFilter(T, x0, xd0)
    r = x0 + sgn * rng.uniform(0.0, 0.5)

    n_up = math.ceil(abs(v_lim - xd0) / (T * abs(u_push)))
    r, samples = _run_segment(f, r, c, b, n_up + 200, T)
    xdots = [s.xdot for _, s in samples] + [f.state[1]]
    assert all(b.v_min - V_TOL <= v <= b.v_max + V_TOL for v in xdots), "velocity bound exceeded"
    assert all(s.xddot == u_push for _, s in samples[: n_up - 1]), "not at full acceleration"
    assert all(abs(v - v_lim) <= V_TOL for v in xdots[n_up:]), (n_up, xdots[n_up - 2 : n_up + 2], v_lim)
    assert abs(xdots[n_up - 1] - v_lim) > V_TOL  # and not earlier (it cannot be, with |u| <= |U|)

    # 2./3.: the bound that is active moves inside, past the current velocity
    xdot = f.state[1]
    if up:
        v_new = float(rng.uniform(b.v_min, xdot - 0.02))
        b2 = b._replace(v_max=v_new)
    else:
        v_new = float(rng.uniform(xdot + 0.02, b.v_max))
        b2 = b._replace(v_min=v_new)
    n = math.ceil(abs(xdot - v_new) / (T * abs(u_back)))
    r, samples = _run_segment(f, r, c, b2, n + 100, T)
    xdots = [s.xdot for _, s in samples] + [f.state[1]]
    assert all(s.xddot == u_back for _, s in samples[: n - 1]), "not braking at full U toward the new bound"
    last = samples[n - 1][1].xddot
    assert min(u_back, 0.0) <= last <= max(u_back, 0.0)
    assert all(b2.v_min - V_TOL <= v <= b2.v_max + V_TOL for v in xdots[n:]), "not inside after n steps"
    assert all(abs(v - v_new) <= V_TOL for v in xdots[n:]), "does not stay on the new bound"


@pytest.mark.parametrize("seed", range(60))
def test_initial_velocity_outside_bounds_brought_inside_in_minimum_time(seed):
    """Requirement 3 for the initial conditions: xdot0 > v_max (or < v_min), any reference."""
    rng = np.random.default_rng([43, seed])
    T = T_CHOICES[seed % len(T_CHOICES)]
    b = random_bounds(rng, robot=seed % 2 == 0)
    above = seed % 4 != 3 or b.v_min == 0.0
    xd0 = b.v_max + rng.uniform(0.01, 2.0) if above else b.v_min - rng.uniform(0.01, 2.0)
    u_back = b.u_min if above else b.u_max
    n = math.ceil(abs(xd0 - (b.v_max if above else b.v_min)) / (T * abs(u_back)))
    x0 = rng.uniform(-1, 1)
    r, c = x0 + rng.uniform(-2, 2), float(rng.uniform(-3, 3))
    f = ATLSFilter(T, x0, float(xd0))
    r, samples = _run_segment(f, r, c, b, n + 100, T)
    xdots = [s.xdot for _, s in samples] + [f.state[1]]
    assert all(s.xddot == u_back for _, s in samples[: n - 1])
    assert min(u_back, 0.0) <= samples[n - 1][1].xddot <= max(u_back, 0.0)
    assert all(b.v_min - V_TOL <= v <= b.v_max + V_TOL for v in xdots[n:])


# ------------------------------------------------------- 5. bang-zero-bang


def _transient_profile(f, r, c, b, T, max_steps):
    """Inputs of one transient until (x, xdot) = (r, c), whether xdot_k was on a bound, final r."""
    us, at_bound = [], []
    for _ in range(max_steps):
        x, xdot = f.state
        if reached(x, xdot, r, c, T):
            return us, at_bound, r
        touching = abs(xdot - b.v_max) <= V_TOL or abs(xdot - b.v_min) <= V_TOL
        at_bound.append(touching)
        us.append(f.step(r, c, b).xddot)
        r += T * c
    raise AssertionError("transient did not end")


def test_bang_zero_bang_structure():
    """Sec. III: "apart from the single-step transients, u is in {U^-, 0, U^+}".

    Counted on 400 random transients toward a constant reference and 200 re-hooks
    of a ramp after a jump of rdot inside the bounds (the jump starts a transient
    in the error coordinates), u is counted as U^-, 0 or U^+ within 1e-9 of the
    larger bound.

    The number of other steps is 2 + (1 if xdot touched a velocity bound):
    one step that lands xdot exactly on the velocity bound (R1 -> R2, then u = 0
    while sliding along it), one step onto the braking surface (R2 -> R3), and the
    last step, which lands exactly on the origin: the braking surface (28) is
    linear between the integer points m(m-1)/2 of the discrete parabola, so
    the final step of a dead-beat landing is in general a fraction of U.  (The
    minimum-time LP says the same: a vertex solution has at most 2 + #active
    velocity rows inputs strictly inside (U^-, U^+).)  Measured on these cases:
    exactly 2 without touching a bound, exactly 3 with it.  The tolerance 1e-9
    needs T >= 0.01: with T = 1e-3 and thousands of steps z in (25) is ~1e6-1e7,
    and the rounding of (28)-(29) moves u by ~1e-9 relative.
    A u = 0 step before the transient ends occurs only while xdot is on a bound.
    """
    rng = np.random.default_rng(5)
    counts = []
    for seed in range(600):
        T = T_CHOICES[seed % len(T_CHOICES)]
        b = random_bounds(rng, robot=seed % 2 == 0)
        x0, xd0 = random_start(rng, b)
        f = ATLSFilter(T, x0, xd0)
        if seed < 400:
            c = 0.0
            r = x0 + (xd0**2 / (2 * -b.u_min) + T * xd0 + rng.uniform(0.0, 1.0) if b.v_min == 0.0 else rng.uniform(-1, 1))
        else:  # hook a ramp first, then jump rdot inside the bounds and watch the re-hook
            span = b.v_max - b.v_min
            c0 = rng.uniform(b.v_min + 0.15 * span, b.v_max - 0.1 * span)
            _, _, r = _transient_profile(f, x0 + rng.uniform(-0.2, 0.5), c0, b, T, 5000)
            c = float(rng.uniform(b.v_min + 0.1 * span, b.v_max - 0.1 * span))
        us, at_bound, _ = _transient_profile(f, r, c, b, T, 5000)
        touched = any(at_bound[1:])
        odd = [k for k, u in enumerate(us) if not (is_level(u, b.u_min, b) or is_level(u, 0.0, b) or is_level(u, b.u_max, b))]
        assert len(odd) <= 2 + touched, (seed, T, b, x0, xd0, r, c, odd, [us[k] for k in odd])
        zeros = [k for k, u in enumerate(us) if is_level(u, 0.0, b)]
        assert all(at_bound[k] for k in zeros), "u = 0 away from a velocity bound"
        counts.append(len(odd))
    assert max(counts) <= 3


# ------------------------------------------------- 6. property-based (hypothesis)


def _model_bounds(raw, last):
    """The documented substitutions: NaN keeps the previous value; caps; v_max raised to v_min."""
    held = tuple(v if v == v else p for v, p in zip(raw, last))
    u_min, u_max, v_min, v_max = held
    u_min = min(max(u_min, -ACCEL_CAP), ACCEL_CAP)
    u_max = min(max(u_max, -ACCEL_CAP), ACCEL_CAP)
    return held, (u_min, u_max, v_min, max(v_max, v_min))


def _tiny_to_zero(v):
    # magnitudes below 1e-100 are left to test_tiny_acceleration_bound_does_not_crash
    return 0.0 if abs(v) < 1e-100 else v


_finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False).map(_tiny_to_zero)
_accel = st.one_of(st.floats(min_value=-1e3, max_value=1e3).map(_tiny_to_zero), st.sampled_from([NAN, INF, -INF, 0.0]))
# infinities on the meaningful side only (no lower bound, no upper bound); the
# meaningless ones (v_min = +inf, v_max = -inf) are test_wrong_side_infinite_velocity_bound.
_vmin = st.one_of(st.floats(min_value=-1e3, max_value=1e3).map(_tiny_to_zero), st.sampled_from([NAN, -INF, 0.0]))
_vmax = st.one_of(st.floats(min_value=-1e3, max_value=1e3).map(_tiny_to_zero), st.sampled_from([NAN, INF, 0.0]))
_bounds = st.builds(Bounds, _accel, _accel, _vmin, _vmax)
_ref = st.one_of(_finite, st.sampled_from([NAN, INF, -INF]))


@st.composite
def _episodes(draw):
    T = draw(st.sampled_from([1e-4, 1e-3, 1e-2, 0.1]))
    x0, xd0 = draw(_finite), draw(_finite)
    n = draw(st.integers(1, 40))
    if draw(st.booleans()):  # bounds change at every step
        bounds = draw(st.lists(_bounds, min_size=n, max_size=n))
    else:
        bounds = [draw(_bounds)] * n
    refs = draw(st.lists(st.tuples(_ref, _ref), min_size=n, max_size=n))
    return T, x0, xd0, bounds, refs


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_episodes())
def test_property_outputs_finite_and_accel_within_bounds(episode):
    T, x0, xd0, bounds, refs = episode
    f = ATLSFilter(T, x0, xd0)
    last = (0.0, 0.0, -INF, INF)
    for (r, rdot), raw in zip(refs, bounds):
        last, (u_min, u_max, v_min, v_max) = _model_bounds(raw, last)
        xdot = f.xdot
        s = f.step(r, rdot, raw)
        assert all(math.isfinite(v) for v in (s.x, s.xdot, s.xddot)), s
        assert all(math.isfinite(v) for v in f.state)
        if u_min <= u_max:
            assert u_min <= s.xddot <= u_max, (raw, s)
            assert not s.infeasible
        else:  # midpoint fallback: the next velocity stays inside [v_min, v_max]
            assert s.infeasible
            tol = 1e-12 * max(1.0, abs(xdot), abs(f.xdot))
            assert v_min - tol <= f.xdot <= v_max + tol, (raw, xdot, f.xdot)


_pos = st.floats(min_value=1e-3, max_value=1e3)
_clean_bounds = st.builds(
    lambda a, b, v1, v2: Bounds(-a, b, min(v1, v2), max(v1, v2)), _pos, _pos, st.floats(-1e2, 1e2), st.floats(-1e2, 1e2)
)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from([1e-3, 1e-2, 0.1]),
    st.floats(-1e2, 1e2),
    st.floats(-1e2, 1e2),
    st.lists(st.tuples(st.floats(-1e2, 1e2), st.floats(-1e2, 1e2), _clean_bounds), min_size=1, max_size=40),
)
def test_property_velocity_bound_invariance(T, x0, xd0, steps):
    """With U^- < 0 < U^+ (any bounds changing every step, any reference): if xdot_k is inside
    this step's velocity bounds, so is xdot_{k+1}; if it is outside, the step pushes it back
    with the full acceleration or lands inside (requirement 3)."""
    f = ATLSFilter(T, x0, xd0)
    for r, rdot, b in steps:
        xdot = f.xdot
        s = f.step(r, rdot, b)
        nxt = f.xdot
        tol = 1e-12 * max(1.0, abs(b.v_min), abs(b.v_max), abs(xdot))
        assert b.u_min <= s.xddot <= b.u_max
        if b.v_min <= xdot <= b.v_max:
            assert b.v_min - tol <= nxt <= b.v_max + tol, (xdot, nxt, b)
        elif xdot > b.v_max:
            assert nxt <= b.v_max + tol or s.xddot == b.u_min, (xdot, nxt, b, s)
        else:
            assert nxt >= b.v_min - tol or s.xddot == b.u_max, (xdot, nxt, b, s)


# ------------------------------------------------------- 7. degenerate inputs


@pytest.mark.parametrize("kind", ["v_max=inf", "v_min=-inf", "both"])
def test_infinite_velocity_bound_is_no_bound(kind):
    """v_max = +inf / v_min = -inf: no velocity bound on that side; still minimum time (LP
    without that bound), output finite."""
    rng = np.random.default_rng([7, len(kind)])
    for case in range(12):
        T = T_CHOICES[case % 3]
        b = random_bounds(rng, robot=kind == "v_max=inf")
        b = b._replace(
            v_max=INF if kind != "v_min=-inf" else b.v_max, v_min=-INF if kind != "v_max=inf" else b.v_min
        )
        x0 = rng.uniform(-1, 1)
        xd0 = float(rng.uniform(0, 1) if kind == "v_max=inf" else min(rng.uniform(-1, 1), b.v_max))
        r = x0 + (xd0**2 / (2 * -b.u_min) + T * xd0 + rng.uniform(0, 1) if kind == "v_max=inf" else rng.uniform(-1, 1))
        n_star, res_prev = lp_min_steps(x0 - r, xd0, b.u_min, b.u_max, b.v_min, b.v_max, T)
        f = ATLSFilter(T, x0, xd0)
        for k in range(n_star + 50):
            if reached(*f.state, r, 0.0, T):
                break
            s = f.step(r, 0.0, b)
            assert b.u_min <= s.xddot <= b.u_max and math.isfinite(s.x) and math.isfinite(s.xdot)
        assert k == n_star or (res_prev <= LP_GAP_TOL and k == n_star - 1), (k, n_star)


def test_empty_velocity_range_raises_v_max_to_v_min():
    """v_max < v_min: the filter behaves exactly as with v_max = v_min."""
    rng = np.random.default_rng(8)
    for _ in range(30):
        T = T_CHOICES[int(rng.integers(3))]
        v_min = float(rng.uniform(-1, 1))
        b_bad = Bounds(-rng.uniform(0.3, 5), rng.uniform(0.3, 5), v_min, v_min - rng.uniform(0.01, 2))
        b_eq = b_bad._replace(v_max=v_min)
        x0, xd0 = rng.uniform(-1, 1), rng.uniform(-2, 2)
        f1, f2 = ATLSFilter(T, x0, xd0), ATLSFilter(T, x0, xd0)
        r, c = rng.uniform(-1, 1), rng.uniform(-2, 2)
        for _ in range(1000):  # long enough for |u| >= 0.3 to bring xdot to v_min
            assert f1.step(r, c, b_bad) == f2.step(r, c, b_eq)
            r += T * c
        assert abs(f1.xdot - v_min) <= V_TOL  # the velocity ends on the single admissible value


@pytest.mark.parametrize("side", ["u_max<=0", "u_min>=0"])
def test_acceleration_range_excluding_zero(side):
    """u_max <= 0 or u_min >= 0 (u_min <= u_max): law C on the range widened by ZERO_MARGIN
    times its magnitude, output clipped back, so xddot stays in [u_min, u_max]."""
    rng = np.random.default_rng([9, len(side)])
    for _ in range(40):
        T = T_CHOICES[int(rng.integers(3))]
        a, c_ = sorted(rng.uniform(0, 3, 2))
        if rng.random() < 0.2:
            a = 0.0  # the range touches zero: u_max == 0 or u_min == 0
        u_min, u_max = (-c_, -a) if side == "u_max<=0" else (a, c_)
        v_min = 0.0 if rng.random() < 0.5 else -rng.uniform(0.1, 2)
        b = Bounds(u_min, u_max, v_min, rng.uniform(0.1, 2))
        # the law's output compared with the plain state (the compensated one steers from x + its error)
        f = ATLSFilter(T, rng.uniform(-1, 1), rng.uniform(b.v_min, b.v_max), compensated=False)
        r, rdot = rng.uniform(-1, 1), rng.uniform(-1, 1)
        for _ in range(100):
            x, xdot = f.state
            rd = min(max(rdot, b.v_min), b.v_max)
            margin = ZERO_MARGIN * max(abs(u_min), abs(u_max), 1.0)
            u_law = control_law(x - r, xdot - rd, rd, min(u_min, -margin), max(u_max, margin), b.v_min, b.v_max, T)
            s = f.step(r, rdot, b)
            assert u_min <= s.xddot <= u_max
            assert s.xddot == min(max(u_law, u_min), u_max)
            assert not s.infeasible
            r += T * rdot


def test_infeasible_acceleration_range_midpoint_fallback():
    """u_max < u_min: u is the midpoint, clipped so that the next velocity stays in
    [v_min, v_max]; infeasible=True (and False again once the range is feasible)."""
    rng = np.random.default_rng(10)
    for _ in range(300):
        T = float(rng.choice([1e-3, 1e-2, 5e-2]))
        u_max = rng.uniform(-3, 3)
        u_min = u_max + rng.uniform(1e-6, 3)
        v_min = 0.0 if rng.random() < 0.5 else -rng.uniform(0.0, 2)
        b = Bounds(u_min, u_max, v_min, rng.uniform(0.0, 2))
        xd0 = rng.uniform(-3, 3)
        f = ATLSFilter(T, rng.uniform(-1, 1), xd0)
        s = f.step(rng.uniform(-1, 1), rng.uniform(-2, 2), b)
        expected = min(max(0.5 * (u_min + u_max), (b.v_min - xd0) / T), (b.v_max - xd0) / T)
        assert s.infeasible
        assert s.xddot == expected
        assert b.v_min - 1e-12 <= f.xdot <= b.v_max + 1e-12
        assert not f.step(0.0, 0.0, Bounds(-1.0, 1.0, b.v_min, b.v_max)).infeasible
    # velocity range unbounded: the plain midpoint
    f = ATLSFilter(0.01, 0.0, 5.0)
    assert f.step(0.0, 0.0, Bounds(2.0, -1.0, -INF, INF)).xddot == 0.5


def test_infinite_acceleration_bound_capped():
    """+-inf acceleration bounds act exactly as +-ACCEL_CAP; the output stays finite."""
    rng = np.random.default_rng(13)
    cases = [
        (Bounds(-INF, INF, -INF, INF), Bounds(-ACCEL_CAP, ACCEL_CAP, -INF, INF)),
        (Bounds(-INF, 2.0, -1.0, 1.0), Bounds(-ACCEL_CAP, 2.0, -1.0, 1.0)),
        (Bounds(-3.0, INF, 0.0, 1.0), Bounds(-3.0, ACCEL_CAP, 0.0, 1.0)),
        (Bounds(INF, INF, -INF, INF), Bounds(ACCEL_CAP, ACCEL_CAP, -INF, INF)),  # u_min = +inf
        (Bounds(-INF, -INF, -INF, INF), Bounds(-ACCEL_CAP, -ACCEL_CAP, -INF, INF)),  # u_max = -inf
    ]
    for b_inf, b_cap in cases:
        for T in (1e-3, 1e-2):
            x0, xd0 = rng.uniform(-1, 1), rng.uniform(-1, 1)
            f1, f2 = ATLSFilter(T, x0, xd0), ATLSFilter(T, x0, xd0)
            for k in range(50):
                r, rdot = math.sin(0.1 * k), 0.3
                s1, s2 = f1.step(r, rdot, b_inf), f2.step(r, rdot, b_cap)
                assert s1 == s2
                assert abs(s1.xddot) <= ACCEL_CAP and all(math.isfinite(v) for v in s1[:3])


def test_nan_bound_keeps_previous_value():
    """NaN in a bound: that bound keeps the value it had at the previous step."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        T = T_CHOICES[int(rng.integers(3))]
        x0, xd0 = rng.uniform(-1, 1), rng.uniform(0, 1)
        f_nan, f_ref = ATLSFilter(T, x0, xd0), ATLSFilter(T, x0, xd0)
        fresh = random_bounds(rng, robot=True)
        used = list(fresh)  # what the filter must use: the last non-NaN value of each bound
        r = rng.uniform(0, 2)
        for k in range(300):
            if rng.random() < 0.1:
                fresh = random_bounds(rng, robot=bool(rng.random() < 0.5))
            mask = rng.random(4) < 0.3 if k > 0 else np.zeros(4, bool)
            fed = Bounds(*(NAN if m else v for m, v in zip(mask, fresh)))
            used = [u if m else v for m, u, v in zip(mask, used, fresh)]
            s_nan = f_nan.step(r, 0.3, fed)
            s_ref = f_ref.step(r, 0.3, Bounds(*used))
            assert s_nan == s_ref, (k, fed, used)
            r += T * 0.3


def test_nan_bounds_before_any_finite_bound_coast():
    """Initially u_min = u_max = 0, v in (-inf, inf): with all-NaN bounds the filter coasts."""
    f = ATLSFilter(0.01, 0.5, 0.7)
    for k in range(5):
        s = f.step(3.0, 1.0, Bounds(NAN, NAN, NAN, NAN))
        assert s.xddot == 0.0 and s.xdot == 0.7 and not s.infeasible
        assert s.x == pytest.approx(0.5 + 0.007 * k, abs=1e-15)
    # then a finite u_min arrives; u_max stays at its initial 0 (range [u_min, 0] excludes (0, inf))
    s = f.step(-3.0, 0.0, Bounds(-2.0, NAN, NAN, NAN))
    assert -2.0 <= s.xddot <= 0.0


@pytest.mark.parametrize("bad", [("r", NAN), ("r", INF), ("r", -INF), ("rdot", NAN), ("rdot", INF), ("both", NAN)])
def test_nonfinite_reference_is_extrapolated(bad):
    """NaN/inf in r or rdot: r = r_prev + T rdot_prev, rdot = rdot_prev; before any finite
    sample the reference is (x_k, 0)."""
    which, value = bad
    rng = np.random.default_rng(12)
    T = 0.01
    b = Bounds(-1.5, 0.8, 0.0, 1.2)
    for _ in range(20):
        x0, xd0 = rng.uniform(-1, 1), rng.uniform(0, 1)
        f_bad, f_ref = ATLSFilter(T, x0, xd0), ATLSFilter(T, x0, xd0)
        r, rdot = x0 + 0.5, 0.4
        r_prev = rdot_prev = None
        for k in range(200):
            corrupt = k >= 3 and rng.random() < 0.3
            fed_r = value if corrupt and which in ("r", "both") else r
            fed_rd = value if corrupt and which in ("rdot", "both") else rdot
            if corrupt:
                exp_r, exp_rd = r_prev + T * rdot_prev, rdot_prev
            else:
                exp_r, exp_rd = r, rdot
            s_bad = f_bad.step(fed_r, fed_rd, b)
            s_ref = f_ref.step(exp_r, exp_rd, b)
            assert s_bad == s_ref and math.isfinite(s_bad.x)
            r_prev, rdot_prev = exp_r, exp_rd
            r += T * rdot
            if rng.random() < 0.05:
                rdot = rng.uniform(-0.5, 1.5)
    # before any finite sample: the filter's own state (x_k, 0)
    f_bad, f_ref = ATLSFilter(T, 0.2, 0.9), ATLSFilter(T, 0.2, 0.9)
    for _ in range(30):
        x = f_ref.x
        assert f_bad.step(NAN, NAN, b) == f_ref.step(x, 0.0, b)


def test_wrong_side_infinite_velocity_bound():
    """The module docstring: "The output therefore never holds NaN or inf."

    v_min = +inf or v_max = -inf (or beyond V_LIMIT on that side) keeps the previous
    value of that bound: no non-finite output, no exception.
    """
    failures = []
    for b in [
        Bounds(-1.0, 1.0, INF, 1.0),
        Bounds(-1.0, 1.0, -INF, -INF),
        Bounds(1.0, -1.0, INF, 2.0),
        Bounds(1.0, -1.0, -INF, -INF),
        Bounds(1.0, -1.0, 1e306, 0.0),
        Bounds(-1.0, 1.0, 1e306, -1e306),
    ]:
        f = ATLSFilter(0.01, 0.0, 0.5)
        try:
            outs = [f.step(1.0, 0.2, b) for _ in range(2)]
            if not all(math.isfinite(v) for s in outs for v in s[:3]):
                failures.append((b, outs))
        except (ValueError, OverflowError) as e:
            failures.append((b, repr(e)))
    assert not failures, failures


def test_tiny_acceleration_bound_does_not_crash():
    """A nonzero acceleration bound so small that T*U underflows (or (v - rdot)/(T U)
    overflows) counts as zero (U_TINY): no exception, finite output."""
    failures = []
    for u in (5e-324, 1e-310, 1e-306):
        for b in (Bounds(-1.0, u, -1.0, 1.0), Bounds(-u, 1.0, -1.0, 1.0)):
            f = ATLSFilter(1e-3, 0.0, 0.0)
            try:
                s = f.step(1.0, 0.0, b)
                if not all(math.isfinite(v) for v in s[:3]):
                    failures.append((b, s))
            except (ValueError, OverflowError, ZeroDivisionError) as e:
                failures.append((b, repr(e)))
    assert not failures, failures


@pytest.mark.parametrize("T", [0.0, -1e-3, NAN, INF, -INF, "0.01", None, 5e-324, 1e-300, 1e-10, 1e4])
def test_bad_sampling_time_raises(T):
    with pytest.raises(ValueError, match=r"\bT\b"):
        ATLSFilter(T)


@pytest.mark.parametrize("name", ["x0", "xdot0"])
@pytest.mark.parametrize("value", [NAN, INF, -INF, None, 1e101, -1e308])
def test_bad_initial_state_raises(name, value):
    with pytest.raises(ValueError, match=rf"\b{name}\b") as info:
        ATLSFilter(1e-3, **{name: value})
    other = "xdot0" if name == "x0" else "x0"
    assert not re.search(rf"\b{other}\b", str(info.value))
    f = ATLSFilter(1e-3, 0.25, -0.5)
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        f.reset(**{name: value})
    assert f.state == (0.25, -0.5)  # a rejected reset leaves the state alone


def test_state_and_reset():
    """`state` is the (x_k, xdot_k) the next step starts from; reset() sets it and forgets
    the reference and bound history, so a reset filter repeats a fresh one exactly."""
    T = 0.01
    f = ATLSFilter(T, 0.1, 0.2)
    assert f.state == (0.1, 0.2)
    b = Bounds(-1.0, 2.0, 0.0, 1.0)
    s = f.step(1.0, 0.5, b)
    assert (s.x, s.xdot) == (0.1, 0.2)
    assert f.state == (0.1 + T * 0.2 + 0.5 * T * T * s.xddot, 0.2 + T * s.xddot)
    for _ in range(50):
        f.step(1.0, 0.5, b)
    f.step(NAN, NAN, Bounds(NAN, NAN, NAN, NAN))

    def script(g):
        out = [g.step(NAN, NAN, Bounds(NAN, NAN, NAN, NAN))]  # no history: coasts, r = x
        out += [g.step(0.7, 0.1, Bounds(-0.5, 1.5, -0.2, 0.9)) for _ in range(30)]
        out += [g.step(NAN, 0.1, Bounds(NAN, 1.0, NAN, NAN)) for _ in range(30)]
        return out

    f.reset(-0.3, 0.05)
    assert f.state == (-0.3, 0.05)
    assert script(f) == script(ATLSFilter(T, -0.3, 0.05))
    f.reset()
    assert f.state == (0.0, 0.0)
    assert isinstance(f.step(0.0, 0.0, b), Sample)


# ------------------------------------------------------- 8. issue 12, each reproduction


def test_no_nan_from_an_empty_range_with_a_huge_velocity_bound():
    """Defect 2: ATLSFilter(1e-3).step(0, 0, Bounds(1.0, -1.0, 1e306, 0.0)) gave xddot = inf,
    then a NaN state for good.  v_min = 1e306 is beyond V_LIMIT: wrong-side infinite, so it
    keeps its previous value; and the midpoint's velocity clip never exceeds ACCEL_LIMIT."""
    for pure in (False, True):
        f = ATLSFilter(1e-3, pure_python=pure)
        s = f.step(0, 0, Bounds(1.0, -1.0, 1e306, 0.0))
        assert s.infeasible and s.xddot == 0.0 and f.state == (0.0, 0.0)
        g = ATLSFilter(1e-3, pure_python=pure)
        s = g.step(0, 0, Bounds(1.0, -1.0, 1e99, 1e99))  # finite and huge: capped, finite
        assert s.xddot == ACCEL_LIMIT and all(math.isfinite(v) for v in g.state)
        for _ in range(50):  # sane bounds again: the state is sane
            s = f.step(1.0, 0.0, Bounds(-1.0, 1.0, -1.0, 1.0))
            assert all(math.isfinite(v) for v in (*s[:3], *f.state))


def _velocity_kept(xdot, nxt, b, s, rdot=0.0):
    tol = VEL_RTOL * (abs(xdot) + abs(rdot) + abs(nxt - xdot)) * 4
    return (nxt <= max(b.v_max, xdot) + tol or s.xddot == b.u_min) and (nxt >= min(b.v_min, xdot) - tol)


@pytest.mark.parametrize("pure", [False, True])
def test_next_velocity_bound_kept_under_extreme_acceleration_bounds(pure):
    """Defect 3: with u- = -1e-8 and u+ = inf (capped at 1e9), law C's landing on v+ missed by
    a factor of 100 (xdot = 40.9 against v+ = 0.43) and never came back; with u- = -1 it
    missed by 3.3e-7.  The velocity guard lands the step on the bound instead."""
    f = ATLSFilter(1e-4, 3.979187172613514, -3.956487314124275, pure_python=pure)
    b = Bounds(-1e-8, INF, -3.9564873141242756, 0.4307369425757729)
    for k in range(2000):
        s = f.step(3.923543797093913, 0.0, b)
        assert f.xdot <= b.v_max * (1 + 1e-12), (k, f.xdot)
        assert -1e-8 <= s.xddot <= ACCEL_CAP
    f = ATLSFilter(0.01, 0.0, -1.0, pure_python=pure)
    f.step(5.0, 0.0, Bounds(-1.0, INF, -1.0, 3.0))
    assert f.xdot <= 3.0 * (1 + 1e-12)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([1e-4, 1e-3, 1e-2]), st.floats(-5, 5), st.floats(-4, 4),
       st.floats(-12, 12), st.floats(-12, 12), st.floats(-5, 0), st.floats(0, 5), st.floats(-10, 10),
       st.floats(-6, 6))
def test_property_velocity_kept_for_acceleration_ratios_up_to_1e24(T, x0, xd0, la, lb, v_min, v_max, r, rdot):
    """Acceleration bounds 10^la and 10^lb apart by up to 24 orders of magnitude, some infinite:
    the next velocity never leaves the velocity range further (to VEL_RTOL) unless the full
    acceleration bound pushes back; xddot never leaves the range."""
    b = Bounds(-(10.0 ** la), 10.0 ** lb if lb < 11.5 else INF, v_min, v_max)
    f = ATLSFilter(T, x0, xd0)
    for _ in range(40):
        xdot = f.xdot
        s = f.step(r, rdot, b)
        hi = max(ACCEL_CAP, 10.0 ** la) if b.u_max == INF else b.u_max
        assert b.u_min <= s.xddot <= hi
        assert _velocity_kept(xdot, f.xdot, b, s, min(max(rdot, v_min), v_max)), (xdot, f.xdot, b, s)
        r += T * rdot


def test_python_core_raises_where_the_c_core_did_not():
    """Defect 4 (values): each of these raised OverflowError or ZeroDivisionError in the Python
    core, where the C core returned a value.  Now neither raises, and they agree (test_filter_core)."""
    fmax = sys.float_info.max
    t_min = filter_module.T_MIN
    cases = [
        (1e-3, 1.0, 0.0, Bounds(-2.0, 1.0, -0.5, fmax)),
        (1e-3, 1.0, 0.0, Bounds(-2.0, 1.0, -0.5, 1e306)),
        (1e-3, 1.0, 0.0, Bounds(-2.0, 1.0, -fmax, 1.0)),
        (1e-3, 1.0, 1e308, Bounds(-2.0, 1.0, -0.5, INF)),
        (1e-3, 1e308, -1e308, Bounds(-1e-99, 1e30, -INF, INF)),
        (t_min, 1.0, 0.0, Bounds(-1e-99, 1.0, -1.0, 1.0)),
        (t_min, 1e99, 0.0, Bounds(-1e-99, 1e30, -1e99, 1e99)),
    ]
    for T, r, rdot, b in cases:
        f = ATLSFilter(T, pure_python=True)
        for _ in range(20):
            s = f.step(r, rdot, b)
            assert all(math.isfinite(v) for v in (*s[:3], *f.state)), (T, r, rdot, b, s)
    for T in (5e-324, 1e-300):  # sampling times below T_MIN: refused at construction
        with pytest.raises(ValueError, match=r"\bT\b"):
            ATLSFilter(T)


@pytest.mark.parametrize("pure", [False, True])
def test_argument_types(pure):
    """Defect 4 (types): one behaviour for both cores.  r, rdot and the bounds are real numbers
    (float, int, bool, numpy scalars, anything with __float__ or __index__); a string is a
    TypeError (the Python core used to accept '1.0'); bounds hold exactly 4 values, else
    TypeError (the Python core used to raise ValueError).  A step that raises changes nothing."""
    f = ATLSFilter(1e-3, 0.1, 0.2, pure_python=pure)
    b = Bounds(-1.0, 1.0, 0.0, 1.0)
    for bad in [("1.0", 0.0, b), (1.0, b"0", b), (1.0, None, b), (1.0, 1j, b), (1.0, 0.0, (1.0, 2.0)),
                (1.0, 0.0, (-1.0, 1.0, 0.0, 1.0, 5.0)), (1.0, 0.0, 7), (1.0, 0.0, (-1.0, "1", 0.0, 1.0))]:
        with pytest.raises(TypeError):
            f.step(*bad)
        assert f.state == (0.1, 0.2)
    ref = ATLSFilter(1e-3, 0.1, 0.2, pure_python=pure)
    for args in [(1, 0, [-1, 1, 0, 1]), (np.float32(1.0), np.int64(0), np.array([-1.0, 1.0, 0.0, 1.0])),
                 (True, False, iter([-1.0, 1.0, False, True]))]:
        assert f.step(*args) == ref.step(1.0, 0.0, Bounds(-1.0, 1.0, 0.0, 1.0))
        assert all(type(v) is float for v in f.step(1.0, 0.0, b)[:3])
        ref.step(1.0, 0.0, b)


def test_acceleration_bounds_beyond_the_cap():
    """Defect 5: Bounds(1e12, 2e12, -inf, inf) gave xddot = 1e9, below u-.  Finite bounds are
    used up to ACCEL_LIMIT (1e30); an infinite bound stands for max(ACCEL_CAP, the other)."""
    f = ATLSFilter(1e-3)
    s = f.step(0.0, 0.0, Bounds(1e12, 2e12, -INF, INF))
    assert 1e12 <= s.xddot <= 2e12
    s = f.step(0.0, 0.0, Bounds(1e12, INF, -INF, INF))
    assert s.xddot == 1e12
    s = ATLSFilter(1e-3).step(1.0, 0.0, Bounds(-1e35, 1e35, -INF, INF))
    assert abs(s.xddot) <= ACCEL_LIMIT


def test_huge_initial_state_refused_and_huge_position_frozen_only_without_compensation():
    """Defect 5: x0 = xdot0 = 1e308 with T = 1e3 overflowed at k = 1: refused now (STATE_LIMIT).
    x0 = 1e15 with xdot = 1: the plain state does not move (T xdot is under half an ulp of x;
    documented in atls.core.pathfilter.PathState); the compensated state moves."""
    with pytest.raises(ValueError, match=r"\bx0\b"):
        ATLSFilter(1e3, 1e308, 1e308)
    with pytest.raises(ValueError, match=r"\bxdot0\b"):
        ATLSFilter(1e3, 1.0, 1e308)
    b = Bounds(-1.0, 1.0, -2.0, 1.0)
    plain, comp = ATLSFilter(1e-3, 1e15, 1.0, compensated=False), ATLSFilter(1e-3, 1e15, 1.0)
    for _ in range(2000):
        plain.step(2e15, 1.0, b)
        comp.step(2e15, 1.0, b)
    assert plain.x == 1e15 and plain.xdot == 1.0
    assert comp.x == 1e15 + 2.0


def test_core_in_use_is_exported_and_a_fallback_warns():
    """Defect 6: the core in use is atls.core.filter.IMPLEMENTATION; a C core that was expected but
    does not load (or is stale) gives a CoreFallbackWarning on first use; ATLS_PURE_PYTHON=1 gives none."""
    assert filter_module.IMPLEMENTATION in ("C", "Python")
    code = ("import sys, warnings; warnings.simplefilter('error'); sys.modules['atls.core._cfilter'] = None\n"
            "try:\n    import atls.core.filter as f; f.IMPLEMENTATION\nexcept Warning as w:\n    print(type(w).__name__, w)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("CoreFallbackWarning") and "atls.core._cfilter does not import" in out
    code = ("import warnings; warnings.simplefilter('error'); import atls.core.filter as f; "
            "print(f.IMPLEMENTATION, f.C_CORE_PROBLEM)")
    env = {**__import__("os").environ, "ATLS_PURE_PYTHON": "1"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert out.split() == ["Python", "None"]


def test_module_doctests():
    assert doctest.testmod(filter_module).failed == 0
