"""Time-laws: the paper's eq. (32) and the trapezoidal profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from atls.core.timelaws import PiecewisePolynomial, Trapezoidal, paper_timelaw

PI = math.pi


def eq32(t: float) -> tuple[float, float, float]:
    """Eq. (32) written out by hand, right-continuous at the breaks."""
    if t < 0:
        return 0.0, 0.0, 0.0
    if t < 2:
        return PI / 12 * t * t, PI / 6 * t, PI / 6
    if t < 6:
        return PI / 3 * (t - 1), PI / 3, 0.0
    if t < 8:
        return PI / 6 * (t + 4), PI / 6, 0.0
    return 2 * PI, 0.0, 0.0


def test_paper_timelaw_matches_eq32_everywhere():
    law = paper_timelaw()
    rng = np.random.default_rng(32)
    ts = np.concatenate([rng.uniform(-1, 12, 2000), np.arange(0, 12.0001, 0.001),
                         [0.0, 2.0, 6.0, 8.0, 2 - 1e-12, 6 - 1e-12, 8 - 1e-12]])
    for t in ts:
        got = law.evaluate(float(t))
        want = eq32(float(t))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=f"t={t}")
    assert law.t_end == 8.0
    assert law.r_end == pytest.approx(2 * PI, abs=1e-15)


def test_paper_timelaw_rdot_jump_at_6_is_right_continuous():
    law = paper_timelaw()
    r_left, rd_left, _ = law.evaluate(math.nextafter(6.0, 0.0))
    r_at, rd_at, _ = law.evaluate(6.0)
    assert rd_left == pytest.approx(PI / 3, rel=1e-14)
    assert rd_at == pytest.approx(PI / 6, rel=1e-14)  # the value of the right segment
    assert r_at == pytest.approx(5 * PI / 3, rel=1e-14)
    assert r_left == pytest.approx(r_at, rel=1e-12)  # r itself is continuous
    # continuous rdot at 2 s
    assert law.evaluate(math.nextafter(2.0, 0.0))[1] == pytest.approx(law.evaluate(2.0)[1], rel=1e-12)
    # rddot jumps from pi/6 to 0 at 2 s
    assert law.evaluate(math.nextafter(2.0, 0.0))[2] == pytest.approx(PI / 6)
    assert law.evaluate(2.0)[2] == 0.0


def test_paper_timelaw_holds_after_8s():
    law = paper_timelaw()
    for t in [8.0, 8.0 + 1e-9, 9.0, 14.0, 1e6]:
        assert law.evaluate(t) == (pytest.approx(2 * PI, abs=1e-15), 0.0, 0.0)
    assert law.evaluate(-3.0) == (0.0, 0.0, 0.0)


def test_paper_timelaw_derivatives_match_finite_differences():
    law = paper_timelaw()
    rng = np.random.default_rng(7)
    h = 1e-6
    segments = [(0, 2), (2, 6), (6, 8)]
    for lo, hi in segments:
        for t in rng.uniform(lo + 1e-3, hi - 1e-3, 200):
            rp, rdp, _ = law.evaluate(t + h)
            rm, rdm, _ = law.evaluate(t - h)
            _, rd, rdd = law.evaluate(t)
            assert (rp - rm) / (2 * h) == pytest.approx(rd, abs=1e-8)
            assert (rdp - rdm) / (2 * h) == pytest.approx(rdd, abs=1e-6)


@pytest.mark.parametrize("scale", [0.25, 0.5, 2.0])
def test_time_scale_plays_faster_or_slower(scale):
    base = paper_timelaw()
    fast = paper_timelaw(time_scale=scale)
    assert fast.t_end == pytest.approx(8.0 * scale)
    assert fast.r_end == base.r_end
    rng = np.random.default_rng(int(scale * 100))
    for t in rng.uniform(0, 10 * scale, 500):
        r, rd, rdd = fast.evaluate(t)
        r0, rd0, rdd0 = base.evaluate(t / scale)
        assert r == pytest.approx(r0, rel=1e-12, abs=1e-12)
        assert rd == pytest.approx(rd0 / scale, rel=1e-12, abs=1e-12)
        assert rdd == pytest.approx(rdd0 / scale**2, rel=1e-12, abs=1e-12)
    if scale == 0.25:
        # 4x faster: r(1.5) = r(6) of (32), cruise speed 4 pi/3 at t = 1, done at 2 s
        assert fast.evaluate(1.5)[0] == pytest.approx(5 * PI / 3, rel=1e-12)  # t / 0.25 = 6 s
        assert fast.evaluate(1.0)[1] == pytest.approx(4 * PI / 3, rel=1e-12)
        assert fast.evaluate(2.0)[0] == pytest.approx(2 * PI)
        assert fast.evaluate(2.0)[1] == 0.0


def test_piecewise_polynomial_validation():
    with pytest.raises(ValueError):
        PiecewisePolynomial([0.0, 1.0], [[0.0], [1.0]])
    with pytest.raises(ValueError):
        PiecewisePolynomial([0.0, 0.0], [[0.0]])
    with pytest.raises(ValueError):
        PiecewisePolynomial([0.0, 1.0], [[0.0]], time_scale=0.0)
    with pytest.raises(ValueError):
        PiecewisePolynomial([0.0, 1.0], [[0.0]], time_scale=math.inf)


def test_piecewise_polynomial_cubic_against_numpy():
    rng = np.random.default_rng(3)
    breaks = np.cumsum(rng.uniform(0.1, 1.0, 5))
    coeffs = rng.uniform(-2, 2, (4, 4))
    law = PiecewisePolynomial(breaks.tolist(), coeffs.tolist(), scale=1.5)
    for t in rng.uniform(breaks[0], breaks[-1], 300):
        i = int(np.searchsorted(breaks, t, side="right") - 1)
        p = np.polynomial.Polynomial(coeffs[i] * 1.5)
        tau = t - breaks[i]
        np.testing.assert_allclose(law.evaluate(t), [p(tau), p.deriv()(tau), p.deriv(2)(tau)], rtol=1e-12, atol=1e-12)


# --- trapezoidal ------------------------------------------------------------------


def _check_trapezoid(law: Trapezoidal, start, end, vel, acc, dec, t_start):
    d = end - start
    eps = 1e-9
    # continuity of r and rdot at every corner
    for tc in (law.t0, law.t0 + law.t1, law.t0 + law.t1 + law.t2, law.t_end):
        a, b = law.evaluate(tc - eps), law.evaluate(tc + eps)
        scale = max(1.0, acc, dec)
        assert a[0] == pytest.approx(b[0], abs=1e-7 * scale * max(1.0, law.v))
        assert a[1] == pytest.approx(b[1], abs=1e-7 * scale)
    # end reached at t_end (to rounding; exactness is test_trapezoid_holds_end_exactly_at_t_end) and held
    r_end, rd_end, _ = law.evaluate(law.t_end)
    assert r_end == pytest.approx(end, abs=1e-12 * max(1.0, abs(end)))
    assert rd_end == pytest.approx(0.0, abs=1e-12 * max(1.0, dec))
    assert law.evaluate(law.t_end + 1e-9 * max(1.0, law.t_end)) == (end, 0.0, 0.0)
    assert law.evaluate(law.t_end + 10.0) == (end, 0.0, 0.0)
    assert law.evaluate(t_start) == (start, 0.0, 0.0)
    assert law.evaluate(t_start - 1.0) == (start, 0.0, 0.0)
    r_before, _, _ = law.evaluate(math.nextafter(law.t_end, -math.inf))
    assert r_before == pytest.approx(end, abs=1e-9 * max(1.0, abs(end)))
    # bounds and monotonicity
    ts = np.linspace(t_start, law.t_end, 400)
    vals = np.array([law.evaluate(t) for t in ts])
    assert np.all(np.diff(vals[:, 0]) >= -1e-12 * max(1.0, abs(end)))
    assert np.all(vals[:, 1] <= vel * (1 + 1e-12))
    assert np.all(vals[:, 1] >= -1e-12)
    for rdd in vals[:, 2]:
        assert rdd in (acc, 0.0, -dec)
    # the distance and the duration of the ramps
    assert law.t1 == pytest.approx(law.v / acc)
    assert law.t3 == pytest.approx(law.v / dec)
    ramps = law.v**2 / (2 * acc) + law.v**2 / (2 * dec)
    assert ramps + law.v * law.t2 == pytest.approx(d, rel=1e-9)


def test_trapezoid_with_cruise():
    law = Trapezoidal(end=10.0, velocity=2.0, accel=1.0, start=1.0, decel=4.0, t_start=0.5)
    assert law.v == 2.0
    assert law.t1 == pytest.approx(2.0)
    assert law.t3 == pytest.approx(0.5)  # asymmetric deceleration
    # 9 = 2 + 0.5 + 2 t2  ->  t2 = 3.25
    assert law.t2 == pytest.approx(3.25)
    assert law.t_end == pytest.approx(0.5 + 2.0 + 3.25 + 0.5)
    assert law.evaluate(0.5 + 1.0) == pytest.approx((1.5, 1.0, 1.0))
    assert law.evaluate(0.5 + 2.0 + 1.0) == pytest.approx((1.0 + 2.0 + 2.0, 2.0, 0.0))
    # 0.25 s into the deceleration: v = 2 - 4*0.25 = 1
    tdec = 0.5 + 2.0 + 3.25 + 0.25
    assert law.evaluate(tdec) == pytest.approx((10.0 - 0.5 * 4 * 0.25**2, 1.0, -4.0))
    _check_trapezoid(law, 1.0, 10.0, 2.0, 1.0, 4.0, 0.5)


def test_trapezoid_triangle_case():
    law = Trapezoidal(end=1.0, velocity=10.0, accel=2.0, decel=2.0)
    # too short to cruise: peak sqrt(d a) = sqrt(2), t1 = t3 = sqrt(2)/2, no cruise
    assert law.v == pytest.approx(math.sqrt(2.0))
    assert law.t2 == pytest.approx(0.0, abs=1e-12)
    assert law.t_end == pytest.approx(math.sqrt(2.0))
    _check_trapezoid(law, 0.0, 1.0, 10.0, 2.0, 2.0, 0.0)
    # asymmetric triangle
    law = Trapezoidal(end=3.0, velocity=100.0, accel=1.0, decel=3.0)
    # v^2/2 + v^2/6 = 3 -> v = 3/sqrt(2)
    assert law.v == pytest.approx(3.0 / math.sqrt(2.0))
    _check_trapezoid(law, 0.0, 3.0, 100.0, 1.0, 3.0, 0.0)


@settings(max_examples=150, deadline=None)
@given(
    start=st.floats(-5, 5),
    dist=st.floats(1e-2, 50),
    vel=st.floats(0.05, 10),
    acc=st.floats(0.05, 20),
    dec=st.floats(0.05, 20),
    t_start=st.floats(0, 3),
)
def test_trapezoid_random(start, dist, vel, acc, dec, t_start):
    end = start + dist
    assume(end > start)
    law = Trapezoidal(end=end, velocity=vel, accel=acc, start=start, decel=dec, t_start=t_start)
    assert law.v <= vel * (1 + 1e-12)
    _check_trapezoid(law, start, end, vel, acc, dec, t_start)
    # rdot is the derivative of r inside the segments
    h = 1e-7
    for frac in (0.5,):
        for a, b in ((law.t0, law.t0 + law.t1), (law.t0 + law.t1, law.t0 + law.t1 + law.t2),
                     (law.t0 + law.t1 + law.t2, law.t_end)):
            if b - a < 1e-4:
                continue
            t = a + frac * (b - a)
            fd = (law.evaluate(t + h)[0] - law.evaluate(t - h)[0]) / (2 * h)
            assert fd == pytest.approx(law.evaluate(t)[1], rel=1e-5, abs=1e-5 * max(1.0, abs(end)))


@pytest.mark.parametrize("args", [
    dict(end=1.0, velocity=10.0, accel=2.0, decel=2.0),        # triangle
    dict(end=1.0, velocity=0.375, accel=1.0, t_start=1.0),     # cruise
    dict(end=10.0, velocity=2.0, accel=1.0, start=1.0, decel=4.0, t_start=0.5),
])
def test_trapezoid_holds_end_exactly_at_t_end(args):
    """At t = t_end the law is at rest at its end, as PiecewisePolynomial is at its last break
    (r = end, rdot = 0, rddot = 0; right-continuous), whatever the rounding of t1 + t2 + t3."""
    law = Trapezoidal(**args)
    assert law.evaluate(law.t_end) == (law.end, 0.0, 0.0)


def test_trapezoid_validation():
    with pytest.raises(ValueError):
        Trapezoidal(end=1.0, velocity=0.0, accel=1.0)
    with pytest.raises(ValueError):
        Trapezoidal(end=1.0, velocity=1.0, accel=-1.0)
    with pytest.raises(ValueError):
        Trapezoidal(end=1.0, velocity=1.0, accel=1.0, decel=0.0)
    with pytest.raises(ValueError):
        Trapezoidal(end=1.0, velocity=1.0, accel=1.0, start=1.0)
