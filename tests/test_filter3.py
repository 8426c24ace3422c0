"""Tests of the third-order path filter (atls/core/filter3.py): the contract, every degenerate rule of the
module docstring, the dead-beat hold, the bounds at the samples on random moves, tracking of a ramp and a
parabola, the discrete rest position against a linear program, and the C core against the Python core bit
for bit.

Tolerances: positions ``1e-9 max(1, |r|)`` and velocities, accelerations ``1e-9`` where a target counts
as reached (the oracle's settle test); bounds at the samples: the jerk exactly, the velocity and the
acceleration to ``BOUND_RTOL = 1e-12`` of the bound's magnitude (the law works in normalised units,
whose rounding differs from the state update's by a few ulps).
"""

from __future__ import annotations

import doctest
import math
import os
import random
import struct
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.optimize import linprog

import atls.core.filter3 as f3
from atls.core.filter3 import (ACCEL_CAP, JERK_CAP, ATLSFilter3, Bounds3, BoundConditioner3, PyCore3, Sample3,
                               continuous_rest, discrete_rest, landing_jerks)
from atls.core.pathfilter import STATE_LIMIT, T_MAX, T_MIN

REPO_ROOT = Path(__file__).resolve().parents[1]
INF, NAN = math.inf, math.nan
T = 1e-3
BOUND_RTOL = 1e-12
SETTLE = 1e-9
B = Bounds3(u_min=-5.0, u_max=3.0, v_min=-1.0, v_max=0.8, j_min=-40.0, j_max=60.0)
C_BUILT = f3.IMPLEMENTATION == "C"


def _bits(values) -> bytes:
    return struct.pack(f"{len(values)}d", *values)


def _same(a: Sample3, b: Sample3) -> bool:
    return _bits(a[:4]) == _bits(b[:4]) and a[4] == b[4]


def _run(f, r, n, b=B, rdot=0.0, rddot=0.0):
    return [f.step(r, rdot, rddot, b) for _ in range(n)]


def _settled(f, r, scale=None) -> bool:
    x, v, a = f.state
    return abs(x - r) <= SETTLE * max(1.0, abs(r) if scale is None else scale) and abs(v) <= SETTLE and abs(a) <= SETTLE


def _within(value: float, lo: float, hi: float) -> bool:
    return lo - BOUND_RTOL * abs(lo) <= value <= hi + BOUND_RTOL * abs(hi)


# --------------------------------------------------------------------------- the contract


def test_contract_names_and_fields():
    assert Bounds3._fields == ("u_min", "u_max", "v_min", "v_max", "j_min", "j_max")
    assert Sample3._fields == ("x", "xdot", "xddot", "xdddot", "infeasible")
    for name in f3.__all__:
        assert hasattr(f3, name), name
    assert f3.IMPLEMENTATION in ("C", "Python")
    assert isinstance(f3.CORE_VERSION3, int)


def test_module_doctests():
    assert doctest.testmod(f3).failed == 0


@pytest.mark.parametrize("pure", [False, True])
def test_step_returns_the_pre_update_sample_and_integrates_the_jerk(pure):
    """The sample is the state before the update plus the jerk; the update is the triple integrator's
    (kept in double-word arithmetic: the doubles nearest the exact sum, so within an ulp of the plain one)."""
    f = ATLSFilter3(T, 0.1, -0.2, 0.3, pure_python=pure)
    rng = random.Random(1)
    for k in range(300):
        x, v, a = f.state
        s = f.step(0.5 + 0.1 * math.sin(k / 30), 0.0, 0.0, B)
        assert (s.x, s.xdot, s.xddot) == (x, v, a)
        j = s.xdddot
        nx, nv, na = f.state
        assert abs(na - (a + T * j)) <= 2 * math.ulp(max(abs(a), abs(na), 1e-300))
        assert abs(nv - (v + T * a + 0.5 * T * T * j)) <= 2 * math.ulp(max(abs(v), abs(nv), 1e-300)) + 1e-18
        plain = x + T * v + 0.5 * T * T * a + T ** 3 / 6 * j
        assert abs(nx - plain) <= 2 * math.ulp(max(abs(x), abs(nx), 1e-300)) + 1e-18
        if rng.random() < 0.1:
            assert f.x == nx and f.xdot == nv and f.xddot == na


def test_starts_at_rest_at_zero_and_reset():
    f = ATLSFilter3(T)
    assert f.state == (0.0, 0.0, 0.0)
    _run(f, 1.0, 50)
    assert f.state != (0.0, 0.0, 0.0)
    f.reset(0.25, 0.1, -0.5)
    assert f.state == (0.25, 0.1, -0.5)
    f.reset()
    assert f.state == (0.0, 0.0, 0.0)
    g = ATLSFilter3(T)
    assert all(_same(a, b) for a, b in zip(_run(f, 1.0, 200), _run(g, 1.0, 200)))  # history forgotten


# --------------------------------------------------------------------------- the law's pieces


def test_landing_jerks_land_exactly():
    rng = random.Random(2)
    for _ in range(200):
        E, V, A = (rng.uniform(-5, 5) for _ in range(3))
        s = (E, V, A)
        for j in landing_jerks(E, V, A):
            s = f3._advance(*s, j)
        assert max(abs(v) for v in s) <= 1e-12 * (1 + abs(E) + abs(V) + abs(A))
        # the landing started here is the one found at the next sample: (j2, j3, 0)
        j1, j2, j3 = landing_jerks(E, V, A)
        k = landing_jerks(*f3._advance(E, V, A, j1))
        scale = 1e-12 * (1 + abs(E) + abs(V) + abs(A))
        assert abs(k[0] - j2) <= scale and abs(k[1] - j3) <= scale and abs(k[2]) <= scale


def _lp_stop(V, A, jn, jp, an, N, sense, v_cap=None):
    """min (sense +1) or max (-1) of the rest position over N-sample stops with V_k >= 0 (and <= v_cap)
    (HiGHS)."""
    q = np.arange(N - 1, -1, -1, dtype=float)
    c = (1 + 3 * q + 3 * q * q) / 6
    rows, rhs = [], []
    for k in range(1, N):
        r = np.zeros(N)
        r[:k] = 1
        rows.append(-r)
        rhs.append(A - an)
        w = np.zeros(N)
        w[:k] = k - np.arange(k) - 0.5
        rows.append(-w)
        rhs.append(V + k * A)
        if v_cap is not None:
            rows.append(w)
            rhs.append(v_cap - V - k * A)
    res = linprog(sense * c, A_ub=np.array(rows) if rows else None, b_ub=np.array(rhs) if rows else None,
                  A_eq=np.vstack([np.ones(N), q + 0.5]),
                  b_eq=np.array([-A, -V - N * A]), bounds=[(jn, jp)] * N, method="highs")
    return None if res.status != 0 else N * V + N * N / 2 * A + sense * res.fun


def test_discrete_rest_is_the_linear_programs_minimum_time_nearest_and_farthest_stop():
    """The stop of :func:`discrete_rest` takes the LP's minimum number of samples, stops where the LP's
    nearest stop does, is reached exactly by its own profile, and :func:`_stop_far` is the LP's farthest."""
    rng = random.Random(3)
    checked = 0
    while checked < 60:
        jn, jp = -10 ** rng.uniform(-1, 2), 10 ** rng.uniform(-1, 2)
        an = -10 ** rng.uniform(-1, 2.5)
        V, A = 10 ** rng.uniform(0, 3), rng.choice([0.0, rng.uniform(0.9 * an, 2 * -an)])
        st_ = f3._stop(0.0, V, A, jn, jp, an, 1e300)
        if st_.sign < 0 or not 2 <= st_.N <= 120:
            continue
        checked += 1
        N = int(st_.N)
        assert _lp_stop(V, A, jn, jp, an, N - 1, 1) is None  # N - 1 samples cannot stop
        near = _lp_stop(V, A, jn, jp, an, N, 1)
        assert abs(st_.rest - near) <= 1e-7 * max(1.0, abs(near))
        rest, first = discrete_rest(0.0, V, A, jn, jp, an, 1e300)
        assert rest == st_.rest
        far, _, _, _ = f3._stop_far(0.0, V, A, jn, jp, an, st_.N)
        lp_far = _lp_stop(V, A, jn, jp, an, N, -1, v_cap=V if A <= 0 else None)
        assert near - 1e-9 * abs(near) <= far <= lp_far * (1 + 1e-9)
        if A == 0.0:  # from a cruise, with the velocity not above it: the farthest stop exactly
            assert abs(far - lp_far) <= 1e-7 * max(1.0, abs(lp_far))
        # the profile, followed by its own first jerks, lands at rest where it said
        s = (0.0, V, A)
        for _ in range(N):
            st_k = f3._stop(*s, jn, jp, an, 1e300)
            s = f3._advance(*s, st_k.sign * st_k.first)
        assert abs(s[0] - rest) <= 1e-7 * max(1.0, abs(rest)) and abs(s[1]) <= 1e-7 * V and abs(s[2]) <= 1e-7 * -an


def test_discrete_rest_is_monotone_and_beyond_the_continuous_one():
    rng = random.Random(4)
    for _ in range(300):
        jn, jp = -10 ** rng.uniform(-1, 3), 10 ** rng.uniform(-1, 3)
        an, ap = -10 ** rng.uniform(-1, 3), 10 ** rng.uniform(-1, 3)
        V, A = rng.uniform(-1, 1) * 10 ** rng.uniform(0, 4), rng.uniform(-1, 1) * rng.choice([an, -ap])
        h = 10 ** rng.uniform(-6, 1)
        for dv, da in ((h, 0.0), (0.0, h)):
            xs = [discrete_rest(0.0, V + k * dv, A + k * da, jn, jp, an, ap)[0] for k in range(12)]
            assert all(b >= a - 1e-9 * max(1.0, abs(a)) for a, b in zip(xs, xs[1:]))
        d = discrete_rest(0.0, V, A, jn, jp, an, ap)[0]
        c = continuous_rest(0.0, V, A, jn, jp, an, ap)
        v0 = V + A * abs(A) / (-2 * jn if A > 0 else 2 * jp)
        if (v0 > 0) != (f3._stop(0.0, V, A, jn, jp, an, ap).sign > 0):
            continue  # a sample of acceleration moves the velocity across 0: the two stops go opposite ways
        if c > 0:
            assert d >= c - 1e-9 * abs(c)  # the sampled stop cannot stop shorter
        elif c < 0:
            assert d <= c + 1e-9 * abs(c)


# --------------------------------------------------------------------------- behaviour on moves


def test_dead_beat_hold_at_the_target():
    """At the target with the reference still the law gives exactly 0 and the state does not move."""
    f = ATLSFilter3(T, 0.7, 0.0, 0.0)
    for s in _run(f, 0.7, 500):
        assert s.xdddot == 0.0 and (s.x, s.xdot, s.xddot) == (0.7, 0.0, 0.0)
    g = ATLSFilter3(T)
    _run(g, 0.3, 1500)
    assert _settled(g, 0.3)
    held = g.state
    for s in _run(g, 0.3, 2000):
        assert abs(s.xdddot) <= 1e-6 and _settled(g, 0.3)
    assert abs(g.x - held[0]) <= 1e-15


def _random_bounds(rng) -> Bounds3:
    """Asymmetric bounds, each side log-uniform (velocity [0.01, 1], acceleration [1, 100], jerk [10, 1e4]):
    moves of at most about 3000 samples for distances up to the velocity bound times 1 s."""
    return Bounds3(u_min=-10 ** rng.uniform(0, 2), u_max=10 ** rng.uniform(0, 2), v_min=-10 ** rng.uniform(-2, 0),
                   v_max=10 ** rng.uniform(-2, 0), j_min=-10 ** rng.uniform(1, 4), j_max=10 ** rng.uniform(1, 4))


@pytest.mark.parametrize("seed", range(4))
def test_bounds_never_left_on_random_moves(seed):
    """Rest-to-rest moves and moves with bounds that change (never shrink below the state): the jerk in its
    range exactly, the velocity and acceleration in theirs at every sample, and every move settles."""
    rng = random.Random(seed)
    for _ in range(12):
        b = _random_bounds(rng)
        r = 10 ** rng.uniform(-3, 0) * (b.v_max if rng.random() < 0.5 else b.v_min)
        f = ATLSFilter3(T)
        for k in range(6000):
            s = f.step(r, 0.0, 0.0, b)
            assert b.j_min <= s.xdddot <= b.j_max
            assert _within(s.xddot, b.u_min, b.u_max) and _within(s.xdot, b.v_min, b.v_max)
            assert not s.infeasible
            if k % 200 == 199 and _settled(f, r):
                break
        assert _settled(f, r), (r, b)
    # widening bounds at random samples: still inside
    f = ATLSFilter3(T)
    b = _random_bounds(rng)
    for k in range(3000):
        if rng.random() < 0.01:
            g = rng.uniform(1.0, 3.0)
            b = Bounds3(*(v * g for v in b))
        s = f.step(math.sin(k / 500), 0.0, 0.0, b)
        assert b.j_min <= s.xdddot <= b.j_max and _within(s.xddot, b.u_min, b.u_max)
        assert _within(s.xdot, b.v_min, b.v_max)


def test_velocity_bound_kept_with_an_acceleration_floor_nearer_than_one_samples_jerk():
    """Found by the oracle: u_min = -0.29 while the jerk moves the acceleration by 4.5 per sample; the
    sampled descent clips at u_min and peaks above the continuous one, so the ceiling is the sampled one."""
    b = Bounds3(u_min=-0.28629860975106564, u_max=18.8660762170614, v_min=-4.3660681096607385,
                v_max=0.15841116212220735, j_min=-4515.64384760895, j_max=4515.64384760895)
    f = ATLSFilter3(T)
    for s in _run(f, 0.20941849718204447, 2000, b=b):
        assert _within(s.xdot, b.v_min, b.v_max) and _within(s.xddot, b.u_min, b.u_max)
    assert _settled(f, 0.20941849718204447)


def test_a_ramp_is_reached_and_then_followed_exactly():
    """r(t) = r0 + c t, c inside the velocity range: reached in finite time, then followed to the
    settle tolerance at every sample (the error holds at 0: the landing of a moving reference)."""
    c = 0.4
    f = ATLSFilter3(T)
    reached = None
    for k in range(6000):
        r = 0.2 + c * k * T
        s = f.step(r, c, 0.0, B)
        x, v, a = s.x, s.xdot, s.xddot
        ok = abs(x - r) <= SETTLE * max(1.0, abs(r)) and abs(v - c) <= SETTLE and abs(a) <= SETTLE
        if reached is None and ok:
            reached = k
        if reached is not None:
            assert ok, (k, x - r, v - c, a)
    assert reached is not None and reached < 2000


def test_a_parabola_is_reached_and_then_followed_exactly():
    """r(t) = r0 + c t + q t^2/2 (q inside the acceleration range; the window keeps rdot inside the
    velocity range): reached, then followed exactly; the jerk is then 0 up to rounding."""
    c, q = -0.3, 0.25
    f = ATLSFilter3(T)
    reached = None
    for k in range(4000):
        t = k * T
        r, rd = 0.1 + c * t + 0.5 * q * t * t, c + q * t
        s = f.step(r, rd, q, B)
        ok = (abs(s.x - r) <= SETTLE * max(1.0, abs(r)) and abs(s.xdot - rd) <= SETTLE
              and abs(s.xddot - q) <= SETTLE)
        if reached is None and ok:
            reached = k
        if reached is not None:
            assert ok, (k, s.x - r, s.xdot - rd, s.xddot - q)
            assert abs(s.xdddot) <= 1e-3
    assert reached is not None and reached < 2500


def test_a_reference_beyond_the_velocity_bound_is_chased_at_the_bound():
    f = ATLSFilter3(T)
    for k in range(3000):
        s = f.step(5.0 + 2.0 * k * T, 2.0, 0.0, B)  # the reference runs at 2 > v_max = 0.8
        assert _within(s.xdot, B.v_min, B.v_max)
    assert abs(f.xdot - B.v_max) <= 1e-9 and abs(f.xddot) <= 1e-9


def test_shrinking_bounds_bring_the_state_back_as_fast_as_the_jerk_allows():
    f = ATLSFilter3(T)
    _run(f, 10.0, 2000)  # cruising at v_max = 0.8
    small = B._replace(v_max=0.2, u_min=-1.0)
    s = f.step(10.0, 0.0, 0.0, small)
    assert s.infeasible and s.xdddot == B.j_min  # outside the new range: back at the full jerk
    for _ in range(3000):
        s = f.step(10.0, 0.0, 0.0, small)
    assert _within(f.xdot, small.v_min, small.v_max) and _within(f.xddot, small.u_min, small.u_max)
    assert not s.infeasible


# --------------------------------------------------------------------------- degenerate inputs


def _pair(T_=T, x0=0.0, v0=0.0, a0=0.0):
    return ATLSFilter3(T_, x0, v0, a0), ATLSFilter3(T_, x0, v0, a0)


def test_nan_bound_keeps_the_previous_value():
    """Each of the six bounds NaN in turn, every other step: the step is the one with that bound at its
    previous value (the bounds change at an odd step, which has no NaN)."""
    for i in range(6):
        f, g = _pair()
        for k in range(1, 600):
            b = B._replace(u_max=2.0, j_min=-30.0) if k >= 301 else B
            nan_b = Bounds3(*(NAN if q == i else v for q, v in enumerate(b))) if k % 2 == 0 else b
            assert _same(f.step(1.0, 0.0, 0.0, nan_b), g.step(1.0, 0.0, 0.0, b))


def test_nan_bounds_before_any_finite_bound_coast():
    """Initially the jerk range is [0, 0]: the filter coasts at its acceleration."""
    f = ATLSFilter3(T, 0.0, 0.1, 0.2)
    for s in _run(f, 5.0, 100, b=Bounds3(*[NAN] * 6)):
        assert s.xdddot == 0.0 and s.xddot == 0.2
    assert BoundConditioner3()(NAN, NAN, NAN, NAN, NAN, NAN, T)[4:6] == (0.0, 0.0)


def test_infinite_jerk_bounds_stand_for_a_sweep_of_the_acceleration_range():
    b = Bounds3(u_min=-2.0, u_max=1.0, v_min=-1.0, v_max=1.0, j_min=-INF, j_max=INF)
    cond = BoundConditioner3()
    lo, hi = cond(*b, T)[4:6]
    assert (lo, hi) == (-JERK_CAP, JERK_CAP)  # (|u_min| + |u_max|)/T = 3000 < JERK_CAP
    assert BoundConditioner3()(-2.0, 1.0, -1.0, 1.0, -INF, 5e12, T)[4:6] == (-5e12, 5e12)
    assert BoundConditioner3()(-2e9, 2e9, -1.0, 1.0, -INF, INF, 1e-3)[4:6] == (-4e12, 4e12)
    f = ATLSFilter3(T)
    s = f.step(10.0, 0.0, 0.0, b)
    assert s.xdddot == 1000.0 and f.xddot == 1.0  # the acceleration bound in one sample: acceleration-limited


def test_infinite_acceleration_bounds_are_capped():
    cond = BoundConditioner3()
    assert cond(-INF, INF, -1.0, 1.0, -1.0, 1.0, T)[:2] == (-ACCEL_CAP, ACCEL_CAP)
    assert BoundConditioner3()(-INF, 5e12, -1.0, 1.0, -1.0, 1.0, T)[:2] == (-5e12, 5e12)
    f = ATLSFilter3(T)
    for s in _run(f, 1.0, 300, b=B._replace(u_min=-INF, u_max=INF)):
        assert math.isfinite(s.xddot) and abs(s.xddot) <= ACCEL_CAP


def test_infinite_velocity_bound_is_no_bound():
    f, g = _pair()
    a = _run(f, 50.0, 3000, b=B._replace(v_max=INF))
    b = _run(g, 50.0, 3000, b=B._replace(v_max=1e101))  # beyond V_LIMIT counts as infinite
    assert all(_same(p, q) for p, q in zip(a, b))
    assert max(s.xdot for s in a) > 5.0


@pytest.mark.parametrize("which", ["u", "j"])
def test_empty_acceleration_and_jerk_ranges_become_their_midpoint(which):
    if which == "u":
        b = B._replace(u_min=2.0, u_max=-1.0)  # midpoint 0.5
    else:
        b = B._replace(j_min=30.0, j_max=-10.0)  # midpoint 10
    f = ATLSFilter3(T)
    out = _run(f, 1.0, 400, b=b)
    assert all(s.infeasible for s in out)
    if which == "u":
        assert f.xddot == pytest.approx(0.5, abs=1e-12)
    else:
        assert all(s.xdddot == 10.0 for s in out)


def test_empty_velocity_range_raises_v_max_to_v_min():
    f, g = _pair()
    a = _run(f, 1.0, 600, b=B._replace(v_min=0.3, v_max=-0.2))
    b = _run(g, 1.0, 600, b=B._replace(v_min=0.3, v_max=0.3))
    assert all(_same(p, q) for p, q in zip(a, b))


def test_zero_width_ranges():
    f = ATLSFilter3(T)
    assert all(s.xdddot == 7.0 for s in _run(f, 1.0, 50, b=B._replace(j_min=7.0, j_max=7.0)))
    f = ATLSFilter3(T)
    out = _run(f, 1.0, 400, b=B._replace(u_min=0.5, u_max=0.5))  # reached at the full jerk, then held
    assert f.xddot == pytest.approx(0.5, abs=1e-12) and out[-1].xdddot == pytest.approx(0.0, abs=1e-6)
    f = ATLSFilter3(T)
    assert all(s.xdddot == 0.0 and s.xddot == 0.0 for s in _run(f, 1.0, 50, b=B._replace(j_min=0.0, j_max=0.0)))


def test_a_jerk_range_that_excludes_zero_is_obeyed():
    f = ATLSFilter3(T)
    out = _run(f, 1.0, 300, b=B._replace(j_min=5.0, j_max=20.0))
    assert all(5.0 <= s.xdddot <= 20.0 for s in out)


def _settle_count(f, r, b, scale):
    for k in range(5000):
        x, v, a = f.state
        if abs(x - r) <= SETTLE * scale and abs(v) <= SETTLE * scale and abs(a) <= SETTLE * scale:
            return k
        s = f.step(r, 0.0, 0.0, b)
        assert all(math.isfinite(q) for q in s[:4]) and b.j_min <= s.xdddot <= b.j_max
    return None


def test_wrong_side_infinite_velocity_bound_keeps_the_previous_value():
    f, g = _pair()
    for k in range(400):
        bad = B._replace(v_min=INF, v_max=-INF) if k % 3 == 2 else B
        assert _same(f.step(1.0, 0.0, 0.0, bad), g.step(1.0, 0.0, 0.0, B))


def test_tiny_bounds_count_as_zero():
    """|j| or |u| below U_TINY counts as zero: [-40, 1e-200] is the jerk range [-40, 0]."""
    assert BoundConditioner3()(-5.0, 1e-200, -1.0, 1.0, -40.0, 1e-200, T)[0:2] == (-5.0, 0.0)
    assert BoundConditioner3()(-5.0, 3.0, -1.0, 1.0, -40.0, 1e-200, T)[4:6] == (-40.0, 0.0)
    f = ATLSFilter3(T, 0.0, 0.5, 1.0)
    for s in _run(f, 10.0, 200, b=B._replace(j_max=1e-200)):
        assert -40.0 <= s.xdddot <= 0.0 and math.isfinite(s.x)


def test_a_reference_beyond_far_is_headed_for_at_the_velocity_bound():
    f = ATLSFilter3(T)
    for s in _run(f, 1e300, 3000):
        assert all(math.isfinite(q) for q in s[:4]) and _within(s.xdot, B.v_min, B.v_max)
    assert f.xdot == pytest.approx(B.v_max, abs=1e-12)
    g = ATLSFilter3(T)
    for s in _run(g, -INF, 10):  # before any finite reference: the position, at rest
        assert s.xdddot == 0.0


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_bounds_of_magnitude_1e_minus_9_and_1e9(scale):
    """The same move in scaled units (distance and every bound times ``scale``: the same move in
    samples): it settles, at the same sample to within two."""
    base = Bounds3(u_min=-2.0, u_max=1.5, v_min=-1.0, v_max=0.7, j_min=-30.0, j_max=20.0)
    n0 = _settle_count(ATLSFilter3(T), 0.4, base, 1.0)
    n1 = _settle_count(ATLSFilter3(T), 0.4 * scale, Bounds3(*(v * scale for v in base)), scale)
    assert n0 is not None and n1 is not None and abs(n1 - n0) <= 2


@pytest.mark.parametrize("T_", [T_MIN, 1e-6, 1.0, T_MAX])
def test_sampling_time_range(T_):
    f = ATLSFilter3(T_)
    b = Bounds3(-1.0, 1.0, -1.0, 1.0, -1.0, 1.0)
    for s in _run(f, 1.0, 300, b=b):
        assert all(math.isfinite(q) for q in s[:4]) and -1.0 <= s.xdddot <= 1.0


@pytest.mark.parametrize("T_", [0.0, -1e-3, T_MIN / 2, T_MAX * 2, NAN, INF, "1e-3", True])
def test_bad_sampling_time_raises(T_):
    with pytest.raises(ValueError):
        ATLSFilter3(T_)


@pytest.mark.parametrize("name,value", [("x0", NAN), ("x0", INF), ("xdot0", 2 * STATE_LIMIT), ("xddot0", 1e31),
                                        ("xddot0", -INF), ("x0", "0")])
def test_bad_initial_state_raises(name, value):
    with pytest.raises(ValueError):
        ATLSFilter3(T, **{name: value})
    f = ATLSFilter3(T)
    with pytest.raises(ValueError):
        f.reset(**{name: value})


@pytest.mark.parametrize("bad", ["r", "rdot", "rddot", "all"])
def test_nonfinite_reference_is_extrapolated(bad):
    """NaN or inf in any of the three: the last finite reference continued at its acceleration,
    ``r' + T rdot' + T^2/2 rddot'``, ``rdot' + T rddot'``, ``rddot'``."""
    f, g = _pair()
    r, rd, rdd = 0.2, 0.1, 0.05
    for k in range(200):
        t = k * T
        ref = (r + rd * t + 0.5 * rdd * t * t, rd + rdd * t, rdd)
        assert _same(f.step(*ref, B), g.step(*ref, B))
    er, erd, erdd = ref
    for k in range(200):
        args = [NAN if bad in ("r", "all") else 1.0, INF if bad in ("rdot", "all") else 1.0,
                -INF if bad in ("rddot", "all") else 1.0]
        er, erd = er + T * erd + 0.5 * T * T * erdd, erd + T * erdd
        assert _same(f.step(*args, B), g.step(er, erd, erdd, B))


def test_nonfinite_reference_before_any_finite_one_is_the_position_at_rest():
    f = ATLSFilter3(T, 0.3, 0.2, 0.0)
    for s in _run(f, NAN, 3000):
        assert _within(s.xdot, B.v_min, B.v_max)
    assert abs(f.xdot) <= 1e-9 and abs(f.xddot) <= 1e-9


_num = st.one_of(
    st.floats(-1e3, 1e3), st.floats(-1e-3, 1e-3),
    st.sampled_from([0.0, -0.0, NAN, INF, -INF, 1e-101, -1e-101, 1e-9, -1e9, 1e120, -1e120, 1e308, 5e-324]),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([T_MIN, 1e-6, 1e-3, 1e-2, 1.0, T_MAX]),
       st.lists(st.tuples(_num, _num, _num, st.tuples(*[_num] * 6)), min_size=1, max_size=25))
def test_property_outputs_finite_and_jerk_in_range(T_, steps):
    f = ATLSFilter3(T_, pure_python=True)
    cond = BoundConditioner3()
    for r, rd, rdd, b in steps:
        s = f.step(r, rd, rdd, b)
        assert all(math.isfinite(q) for q in (*s[:4], *f.state))
        _, _, _, _, j_lo, j_hi, empty = cond(*b, T_)
        if not empty:
            assert j_lo <= s.xdddot <= j_hi


@pytest.mark.parametrize("pure", [False, True])
def test_argument_types(pure):
    f = ATLSFilter3(T, pure_python=pure)
    f.step(1, np.float64(0.0), np.int32(0), [np.float32(-1), 1, -1, 1, -5, 5])  # any real numbers, any 6-iterable
    before = f.state
    for args in [("1", 0.0, 0.0, B), (1.0, None, 0.0, B), (1.0, 0.0, 0.0, (1.0, 2.0)), (1.0, 0.0, 0.0, 5),
                 (1.0, 0.0, 0.0, [-1, 1, -1, 1, -5, "x"]), (1.0, 0.0, 0.0, tuple(B) + (1.0,)), (1.0, 0.0, B)]:
        with pytest.raises(TypeError):
            f.step(*args)
        assert f.state == before


# --------------------------------------------------------------------------- the two cores

needs_c = pytest.mark.skipif(not C_BUILT, reason="the C core is not built here")


@needs_c
def test_default_is_the_c_core():
    assert ATLSFilter3(T).implementation == "C"
    assert ATLSFilter3(T, pure_python=True).implementation == "Python"


def _cores(T_=T, *state):
    return ATLSFilter3(T_, *state), ATLSFilter3(T_, *state, pure_python=True)


@needs_c
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([T_MIN, 1e-6, 1e-3, 1e-2, 1.0, T_MAX]), st.floats(-10, 10), st.floats(-5, 5),
       st.floats(-5, 5), st.lists(st.tuples(_num, _num, _num, st.tuples(*[_num] * 6)), min_size=1, max_size=25))
def test_c_and_python_agree_bit_for_bit(T_, x0, v0, a0, steps):
    c, p = _cores(T_, x0, v0, a0)
    for r, rd, rdd, b in steps:
        sc, sp = c.step(r, rd, rdd, b), p.step(r, rd, rdd, b)
        assert _same(sc, sp), (r, rd, rdd, b, sc, sp)
        assert _bits(c.state) == _bits(p.state)


@needs_c
def test_long_random_streams_agree():
    rng = random.Random(7)
    for _ in range(6):
        c, p = _cores(T, rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), 0.0)
        b = _random_bounds(rng)
        for k in range(3000):
            if rng.random() < 0.003:
                b = _random_bounds(rng)
            t = k * T
            args = (math.sin(t) * 0.3, math.cos(t) * 0.3, -math.sin(t) * 0.3, b)
            assert _same(c.step(*args), p.step(*args))
        assert _bits(c.state) == _bits(p.state)


@needs_c
def test_c_core_functions_agree():
    from atls.core import _cfilter3

    rng = random.Random(8)
    for _ in range(3000):
        jn, jp = -10 ** rng.uniform(-2, 4), 10 ** rng.uniform(-2, 4)
        an, ap = -10 ** rng.uniform(-2, 4), 10 ** rng.uniform(-2, 4)
        E, V, A = rng.uniform(-1, 1) * 10 ** rng.uniform(0, 8), rng.uniform(-1, 1) * 10 ** rng.uniform(0, 5), \
            rng.uniform(-1.5, 1.5) * rng.choice([an, -ap])
        assert _bits(_cfilter3.discrete_rest(E, V, A, jn, jp, an, ap)) == _bits(discrete_rest(E, V, A, jn, jp, an, ap))
        vx, ax = V + rng.uniform(-1, 1) * 1e3, A + rng.uniform(-1, 1) * 10
        args = (E, V, A, vx, ax, jn, jp, an, ap, an, ap, an, ap, -rng.choice([INF, 1e6]), rng.choice([INF, 1e6]),
                vx - V, ax - A)
        jc, cc = _cfilter3.jerk_law(*args)
        jp_, cp = f3.jerk_law(*args)
        assert _bits((jc,)) == _bits((jp_,)) and cc == cp


@needs_c
def test_import_check_rejects_a_core_with_other_bits(monkeypatch):
    class Contracted(PyCore3):
        def step(self, r, rdot, rddot, bounds):
            s = super().step(r, rdot, rddot, bounds)
            return s._replace(xdddot=math.nextafter(s.xdddot, INF)) if s.xdddot else s

    assert f3._cores_agree(f3._Core)
    assert not f3._cores_agree(Contracted)
    from atls.core import _cfilter3

    monkeypatch.setattr(_cfilter3, "CONSTANTS", {**_cfilter3.CONSTANTS, "JERK_LIMIT": 1e9})
    core, name, problem = f3._load_core()
    assert core is PyCore3 and name == "Python" and "constants" in problem
    monkeypatch.setattr(_cfilter3, "CORE_VERSION3", f3.CORE_VERSION3 - 1)
    core, name, problem = f3._load_core()
    assert core is PyCore3 and name == "Python" and "stale" in problem


def test_fallback_warns_and_pure_python_is_silent():
    code = ("import sys, warnings; warnings.simplefilter('error'); sys.modules['atls.core._cfilter3'] = None\n"
            "try:\n    import atls.core.filter3 as f; f.IMPLEMENTATION\nexcept Warning as w:\n"
            "    print(type(w).__name__, w)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("CoreFallbackWarning") and "atls.core._cfilter3 does not import" in out
    code = ("import warnings; warnings.simplefilter('error'); import atls.core.filter3 as f; "
            "print(f.IMPLEMENTATION, f.C_CORE_PROBLEM, f.ATLSFilter3(1e-3).implementation)")
    env = {**os.environ, "ATLS_PURE_PYTHON": "1"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert out.split() == ["Python", "None", "Python"]


def test_compiled_without_contraction():
    """Identical bits need IEEE doubles without fused multiply-add."""
    ext = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["ext-modules"]
    block = next(e for e in ext if e["name"] == "atls.core._cfilter3")
    assert block["sources"] == ["atls/core/_cfilter3.c"] and block["optional"] is True
    assert "-ffp-contract=off" in block["extra-compile-args"]
    if C_BUILT:
        from atls.core import _cfilter3

        assert _cfilter3.CORE_VERSION3 == f3.CORE_VERSION3
