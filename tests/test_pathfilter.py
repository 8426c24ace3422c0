"""The shared pieces of the path filters (atls/core/pathfilter.py), each against its stated rule,
and the exact-minimum oracle against an independent linear program (HiGHS).

The filters' own claims, which these pieces serve, are tests/test_filter.py (the ATLS filter),
tests/test_filter_core.py (C against Python) and tests/test_peers.py (the peers).
"""

from __future__ import annotations

import math
import random
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from atls.core import pathfilter as pf
from atls.core.filter import ATLSFilter, Bounds, PyCore
from atls.core.pathfilter import (
    ACCEL_CAP, ACCEL_LIMIT, V_LIMIT, VEL_RTOL, BoundConditioner, CompensatedState, PathState,
    ReferenceHold, accel_range, keep_velocity, midpoint_input, rest_to_rest_min_steps, two_sum, widen_to_zero,
    zero_margin,
)

INF = math.inf
NAN = math.nan

_any_float = st.floats(allow_nan=False, allow_infinity=False, width=64)


# ------------------------------------------------------------------ two_sum


@given(_any_float.filter(lambda v: abs(v) < 1e300), _any_float.filter(lambda v: abs(v) < 1e300))
def test_two_sum_is_error_free(a, b):
    s, e = two_sum(a, b)
    assert s == a + b
    assert Fraction(s) + Fraction(e) == Fraction(a) + Fraction(b)


# ------------------------------------------------------------ acceleration range


def test_accel_range_rules():
    # ordinary bounds pass unchanged, bit for bit
    assert accel_range(-2.5, 0.75) == (-2.5, 0.75)
    # tiny counts as zero, with its sign
    lo, hi = accel_range(-1e-101, 3.0)
    assert lo == 0.0 and math.copysign(1.0, lo) == -1.0 and hi == 3.0
    assert accel_range(2.0, 5e-324) == (2.0, 0.0)
    # infinite bounds: +-ACCEL_CAP, or the larger finite magnitude when that is larger
    assert accel_range(-INF, INF) == (-ACCEL_CAP, ACCEL_CAP)
    assert accel_range(-INF, 2.0) == (-ACCEL_CAP, 2.0)
    assert accel_range(-3.0, INF) == (-3.0, ACCEL_CAP)
    assert accel_range(INF, INF) == (ACCEL_CAP, ACCEL_CAP)
    assert accel_range(-INF, -INF) == (-ACCEL_CAP, -ACCEL_CAP)
    assert accel_range(1e12, INF) == (1e12, 1e12)  # [1e12, inf] stays feasible
    assert accel_range(-INF, -1e15) == (-1e15, -1e15)
    assert accel_range(-1e-8, INF) == (-1e-8, ACCEL_CAP)
    # finite bounds beyond ACCEL_LIMIT are clipped there, and not beyond
    assert accel_range(1e12, 2e12) == (1e12, 2e12)
    assert accel_range(-1e300, 1e40) == (-ACCEL_LIMIT, ACCEL_LIMIT)
    assert accel_range(-INF, 1e300) == (-ACCEL_LIMIT, ACCEL_LIMIT)


def test_zero_range_widening():
    """A range that excludes zero is widened by ZERO_MARGIN times its magnitude (at least ZERO_MARGIN)."""
    assert zero_margin(0.5, 3.0) == pf.ZERO_MARGIN * 3.0
    assert zero_margin(1e-3, 0.2) == pf.ZERO_MARGIN  # magnitude below 1: the margin is ZERO_MARGIN
    m = pf.ZERO_MARGIN * 3.0
    assert widen_to_zero(0.5, 3.0) == (-m, 3.0)
    assert widen_to_zero(-3.0, -0.5) == (-3.0, m)
    assert widen_to_zero(0.0, 0.0) == (-pf.ZERO_MARGIN, pf.ZERO_MARGIN)
    lo, hi = widen_to_zero(-2.0, 1.0)  # a range that contains zero is left as it is
    assert (lo, hi) == (-2.0, 1.0)


def test_midpoint_fallback():
    """u_max < u_min: the midpoint, clipped so that xdot_{k+1} stays in [v_min, v_max], then to +-ACCEL_LIMIT."""
    T = 1e-3
    assert midpoint_input(2.0, -1.0, 0.0, -1.0, 1.0, T) == 0.5
    assert midpoint_input(2.0, -1.0, 0.9995, -1.0, 1.0, T) == (1.0 - 0.9995) / T  # velocity first
    assert midpoint_input(2.0, -1.0, 0.0, -INF, INF, T) == 0.5
    # a huge velocity bound (issue 12, defect 2): (v - xdot) / T is not allowed to reach inf
    assert midpoint_input(1.0, -1.0, 0.0, 1e99, 1e99, T) == ACCEL_LIMIT
    assert midpoint_input(1.0, -1.0, 0.0, -INF, -1e99, T) == -ACCEL_LIMIT


# ------------------------------------------------------------------ velocity guard


def test_keep_velocity_acts_only_beyond_its_tolerance():
    T, v_max = 0.01, 3.0
    # the law overshoots v_max by 3.3e-7 (issue 12, defect 3): the step lands on it instead
    u = keep_velocity(400.000033, -1.0, 0.0, -1.0, 1e9, -1.0, v_max, T)
    assert u == (v_max - -1.0) / T
    # an overshoot of a few ulps is the law's own rounding: left alone
    tiny = 400.0 + 4 * math.ulp(400.0)
    assert keep_velocity(tiny, -1.0, 0.0, -1.0, 1e9, -1.0, v_max, T) == tiny
    # the lower side, and the acceleration bound wins when the range cannot be reached
    assert keep_velocity(-500.0, 1.0, 0.0, -800.0, 5.0, 0.0, 2.0, T) == (0.0 - 1.0) / T
    assert keep_velocity(-1.0, 5.0, 0.0, -1.0, 5.0, -1.0, 2.0, T) == -1.0  # already above: full braking stays
    # a velocity an ulp outside by rounding, that the step does not push further out: left alone
    assert keep_velocity(-0.0, -5e-17, 0.3, -2.0, 1.0, 0.0, 1.0, T) == -0.0


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(-10, 10), st.floats(-10, 10), st.floats(0.01, 1e9), st.floats(0.01, 1e9),
       st.floats(-10, 0), st.floats(0, 10), st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_keep_velocity_property(u, xdot, rdot, a, b, v_min, v_max, T):
    u_min, u_max = -a, b
    u = min(max(u, u_min), u_max)
    g = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T)
    assert u_min <= g <= u_max
    nxt = xdot + T * g
    tol = 4 * VEL_RTOL * (abs(xdot) + abs(rdot) + abs(T * u)) + 4 * math.ulp(max(abs(v_min), abs(v_max), abs(nxt)))
    assert nxt <= max(v_max, xdot) + tol or g == u_min
    assert nxt >= min(v_min, xdot) - tol or g == u_max


# ------------------------------------------------------------------ bound conditioning


def test_bound_conditioner_rules():
    c = BoundConditioner()
    assert c(NAN, NAN, NAN, NAN) == (0.0, 0.0, -INF, INF)  # nothing yet: coast
    assert c(-2.0, 1.0, 0.0, 0.5) == (-2.0, 1.0, 0.0, 0.5)
    assert c(NAN, 3.0, NAN, NAN) == (-2.0, 3.0, 0.0, 0.5)  # NaN keeps the previous value
    assert c(-2.0, 1.0, INF, -INF) == (-2.0, 1.0, 0.0, 0.5)  # wrong-side infinities too
    assert c(-2.0, 1.0, 1e306, -1e306) == (-2.0, 1.0, 0.0, 0.5)  # beyond V_LIMIT counts as infinite
    assert c(-2.0, 1.0, -V_LIMIT, V_LIMIT) == (-2.0, 1.0, -INF, INF)
    assert c(-2.0, 1.0, 0.7, 0.2) == (-2.0, 1.0, 0.7, 0.7)  # v_max < v_min: raised to v_min
    assert c(-INF, 2e12, 0.0, 1.0) == (-2e12, 2e12, 0.0, 1.0)
    c.reset()
    assert c(NAN, NAN, NAN, NAN) == (0.0, 0.0, -INF, INF)


def test_reference_hold():
    h = ReferenceHold()
    T = 0.01
    assert h(NAN, 1.0, 0.25, T) == (0.25, 0.0)  # before any finite sample: (x_k, 0)
    assert h(1.0, 0.5, 0.3, T) == (1.0, 0.5)
    assert h(INF, 0.5, 0.3, T) == (1.0 + T * 0.5, 0.5)  # extrapolated at its velocity
    assert h(NAN, NAN, 0.3, T) == (1.0 + T * 0.5 + T * 0.5, 0.5)
    assert h(2.0, 1e300, 0.3, T) == (2.0, V_LIMIT)  # |rdot| clipped to V_LIMIT
    assert h(NAN, 0.0, 0.3, T) == (2.0 + T * V_LIMIT, V_LIMIT)


# ------------------------------------------------------------------ the state (17)


def test_plain_state_is_the_paper_update():
    st_ = PathState(0.3, -0.2)
    x, xdot, T = 0.3, -0.2, 1e-3
    rng = random.Random(1)
    for _ in range(1000):
        u = rng.uniform(-5, 5)
        st_.advance(u, T)
        x, xdot = x + T * xdot + 0.5 * T * T * u, xdot + T * u
        assert (st_.x, st_.xdot) == (x, xdot)
    assert st_.error(0.1, 0.05) == (x - 0.1, xdot - 0.05)


def test_compensated_state_is_exact_to_the_increments():
    """After 20,000 steps the double-word state is within a few ulps of the exact (rational)
    trajectory of (17), where the plain double state drifts by hundreds; what is left is the
    rounding of the products ``T xdot``, ``T u`` (relative to the increments, not to x)."""
    T = 1e-3
    cs, ps = CompensatedState(9.0, 0.0), PathState(9.0, 0.0)
    x = Fraction(9.0)
    v = Fraction(0.0)
    rng = random.Random(2)
    for k in range(20000):
        u = -0.3 if k > 9000 else 0.4 + rng.random() * 1e-3
        # the exact state driven by the same inputs (rational arithmetic)
        x += Fraction(T) * v + Fraction(T) * Fraction(T) * Fraction(u) / 2
        v += Fraction(T) * Fraction(u)
        cs.advance(u, T)
        ps.advance(u, T)
    ulp = math.ulp(float(x))
    err_c = abs(Fraction(cs.x) + Fraction(cs.x_lo) - x)
    err_p = abs(Fraction(ps.x) - x)
    assert err_c < 4 * ulp, float(err_c / ulp)
    assert err_p > 50 * ulp, float(err_p / ulp)
    err_v = abs(Fraction(cs.xdot) + Fraction(cs.xdot_lo) - v)
    assert err_v < 20000 * math.ulp(T * 0.4) / 2  # the products' rounding, at most half an ulp each
    assert abs(Fraction(ps.xdot) - v) > 2 * err_v


def test_huge_position_moves_only_with_the_compensated_state():
    """x0 = 1e15 (issue 12, defect 5): T xdot = 1e-3 is under half an ulp of x (0.0625). The
    paper's double update freezes x while xdot cruises (documented); the compensated state moves."""
    T, xdot = 1e-3, 1.0
    plain, comp = PathState(1e15, xdot), CompensatedState(1e15, xdot)
    for _ in range(10000):
        plain.advance(0.0, T)
        comp.advance(0.0, T)
    assert plain.x == 1e15  # frozen: the documented behaviour of the default
    assert comp.x == 1e15 + 10.0  # 10 s at 1 /s, exact to the ulp of 1e15 (0.125)
    f = ATLSFilter(T, 1e15, xdot, compensated=True)
    for _ in range(10000):
        f.step(2e15, xdot, Bounds(-1.0, 1.0, -2.0, 1.0))
    assert f.x == 1e15 + 10.0


# ------------------------------------------------------------------ the cores use these pieces


def test_python_core_is_built_from_these_pieces():
    core = PyCore(1e-3, 0.0, 0.0, None)  # the default: the compensated state
    assert type(core.state) is CompensatedState and isinstance(core.bounds, BoundConditioner)
    assert isinstance(core.ref, ReferenceHold)
    assert type(PyCore(1e-3, 0.0, 0.0, None, False).state) is PathState


# ------------------------------------------------------------------ the exact-minimum oracle


def _lp_feasible(N, d, u_min, u_max, v_min, v_max, T):
    """Independent check with HiGHS: is there an admissible N-step input sequence from rest to rest over d?"""
    from scipy.optimize import linprog

    # variables u_0..u_{N-1}; xdot_k = T sum_{j<k} u_j; x_N = sum_k (T xdot_k + T^2/2 u_k)
    L = np.tril(np.ones((N, N)), -1) * T  # xdot_k for k = 0..N-1 as rows
    pos = T * L.sum(axis=0) + 0.5 * T * T  # coefficient of u_j in x_N
    a_eq = np.vstack([pos, np.full(N, T)])
    b_eq = np.array([d, 0.0])
    L1 = np.tril(np.ones((N, N))) * T  # xdot_{k+1}
    a_ub = np.vstack([L1, -L1])
    b_ub = np.concatenate([np.full(N, v_max), np.full(N, -v_min)])
    res = linprog(np.zeros(N), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=[(u_min, u_max)] * N,
                  method="highs")
    return res.status == 0


@pytest.mark.parametrize("seed", range(30))
def test_oracle_against_linear_program(seed):
    """N* of the rational formula is LP-feasible and N* - 1 is not (cases whose shortfall is
    within 1e-9 of the distance are skipped: the LP cannot tell them apart)."""
    rng = np.random.default_rng([12, seed])
    T = 0.02
    for _ in range(20):
        b = Bounds(-rng.uniform(0.3, 5), rng.uniform(0.3, 5), -rng.uniform(0.3, 2), rng.uniform(0.3, 2))
        d = float(rng.uniform(-1.0, 1.0))  # at most a few hundred steps: the LP is dense
        n, short = rest_to_rest_min_steps(d, *b, T)
        if abs(short) > 1e-7 * max(1.0, abs(d)):
            break
    assert short < 0
    assert _lp_feasible(n, d, *b, T)
    assert not _lp_feasible(n - 1, d, *b, T)


def test_oracle_small_cases_by_hand():
    # T = 1, u in [-1, 1], no velocity bound: S(N) = sum_k min(k, N - k); S(2) = 1, S(3) = 2, S(4) = 4
    assert rest_to_rest_min_steps(1.0, -1.0, 1.0, -INF, INF, 1.0) == (2, Fraction(-1))
    assert rest_to_rest_min_steps(2.0, -1.0, 1.0, -INF, INF, 1.0) == (3, Fraction(-1))
    assert rest_to_rest_min_steps(2.5, -1.0, 1.0, -INF, INF, 1.0) == (4, Fraction(-1, 2))
    # velocity cap 1: S(N) = N - 1
    assert rest_to_rest_min_steps(-5.0, -1.0, 1.0, -1.0, 1.0, 1.0) == (6, Fraction(-1))
    assert rest_to_rest_min_steps(0.0, -1.0, 1.0, -1.0, 1.0, 1.0)[0] == 0
    with pytest.raises(ValueError):
        rest_to_rest_min_steps(1.0, -1.0, 1.0, -1.0, 0.0, 1.0)  # no velocity to move with
    with pytest.raises(ValueError):
        rest_to_rest_min_steps(1.0, 0.5, 1.0, -1.0, 1.0, 1.0)
