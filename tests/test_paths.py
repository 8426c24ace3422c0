"""Ellipse paths Gamma(x) and the joint reference of eqs. (1), (3), (4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atls.core.paths import Ellipse, joint_reference


def _random_ellipse(rng: np.random.Generator, n: int) -> Ellipse:
    return Ellipse(rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n),
                   x_start=0.0, x_end=2 * math.pi)


def _gamma(path: Ellipse, x: float) -> np.ndarray:
    out = np.zeros((3, path.n))
    return path.evaluate(x, out).copy()


@pytest.mark.parametrize("n", range(1, 8))
def test_derivatives_match_central_differences(n):
    rng = np.random.default_rng(100 + n)
    h = 1e-5
    worst1 = worst2 = 0.0
    for _ in range(20):
        path = _random_ellipse(rng, n)
        for x in rng.uniform(-10.0, 10.0, 25):
            g = _gamma(path, x)
            gp, gm = _gamma(path, x + h), _gamma(path, x - h)
            fd1 = (gp[0] - gm[0]) / (2 * h)
            fd2 = (gp[0] - 2 * g[0] + gm[0]) / (h * h)
            fd2b = (gp[1] - gm[1]) / (2 * h)  # Gamma'' as the derivative of Gamma'
            worst1 = max(worst1, np.abs(fd1 - g[1]).max())
            worst2 = max(worst2, np.abs(fd2 - g[2]).max(), np.abs(fd2b - g[2]).max())
    # central differences: O(h^2) truncation (~1e-10 here) plus rounding eps/h (~1e-11)
    # and eps/h^2 (~1e-6) for the second difference
    assert worst1 < 1e-8, worst1
    assert worst2 < 5e-5, worst2


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 7).flatmap(lambda n: st.lists(st.floats(-5, 5), min_size=3 * n, max_size=3 * n)),
    st.floats(-20, 20),
)
def test_closed_form(coeffs, x):
    n = len(coeffs) // 3
    c, a, b = (np.array(coeffs[i * n:(i + 1) * n]) for i in range(3))
    path = Ellipse(c, a, b)
    g = _gamma(path, x)
    cx, sx = math.cos(x), math.sin(x)
    np.testing.assert_allclose(g[0], c + a * cx + b * sx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g[1], -a * sx + b * cx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g[2], -a * cx - b * sx, rtol=1e-12, atol=1e-12)
    # Gamma'' = -(Gamma - c) for an ellipse about its centre
    np.testing.assert_allclose(g[2], -(g[0] - c), rtol=1e-12, atol=1e-11)


def test_paper_ellipse_values():
    path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
    assert path.n == 2
    assert path.x_start == 0.0 and path.x_end == 2 * math.pi
    rng = np.random.default_rng(5)
    for x in np.concatenate([[0.0, math.pi / 2, math.pi, 3 * math.pi / 2, 2 * math.pi],
                             rng.uniform(0, 2 * math.pi, 50)]):
        g = _gamma(path, x)
        np.testing.assert_allclose(g[0], [0.4 * (1 - math.cos(x)), 0.8 * math.sin(x)], atol=1e-15)
        np.testing.assert_allclose(g[1], [0.4 * math.sin(x), 0.8 * math.cos(x)], atol=1e-15)
        np.testing.assert_allclose(g[2], [0.4 * math.cos(x), -0.8 * math.sin(x)], atol=1e-15)
    # landmarks: start at the origin, widest at x = pi
    np.testing.assert_array_equal(_gamma(path, 0.0)[0], [0.0, 0.0])
    np.testing.assert_allclose(_gamma(path, math.pi)[0], [0.8, 0.0], atol=1e-15)
    np.testing.assert_allclose(_gamma(path, math.pi / 2)[0], [0.4, 0.8], atol=1e-15)
    np.testing.assert_allclose(_gamma(path, 2 * math.pi)[0], [0.0, 0.0], atol=1e-15)


def test_evaluate_writes_into_out_and_returns_it():
    path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
    out = np.full((3, 2), np.nan)
    res = path.evaluate(1.0, out)
    assert res is out
    assert np.all(np.isfinite(out))
    first = out.copy()
    path.evaluate(2.0, out)
    path.evaluate(1.0, out)
    np.testing.assert_array_equal(out, first)  # no state kept between calls


def test_invalid_ellipses_rejected():
    with pytest.raises(ValueError):
        Ellipse([0.0, 0.0], [1.0], [0.0, 1.0])
    with pytest.raises(ValueError):
        Ellipse([[0.0]], [[1.0]], [[0.0]])
    with pytest.raises(ValueError):
        Ellipse([0.0], [1.0], [0.0], x_start=1.0, x_end=1.0)


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_joint_reference_is_eqs_3_4(n):
    rng = np.random.default_rng(n)
    path = _random_ellipse(rng, n)
    g = np.zeros((3, n))
    out = np.zeros((3, n))
    for _ in range(100):
        x, xdot, xddot = rng.uniform(-7, 7), rng.uniform(-3, 3), rng.uniform(-10, 10)
        res = joint_reference(path, x, xdot, xddot, g, out)
        assert res is out
        G = _gamma(path, x)
        np.testing.assert_array_equal(g, G)  # g receives path.evaluate(x)
        np.testing.assert_allclose(out[0], G[0], rtol=0, atol=0)  # (1)
        np.testing.assert_allclose(out[1], G[1] * xdot, rtol=1e-14, atol=1e-14)  # (3)
        np.testing.assert_allclose(out[2], G[2] * xdot**2 + G[1] * xddot, rtol=1e-13, atol=1e-13)  # (4)


def test_joint_reference_is_the_time_derivative_of_gamma_x_t():
    """q_d(t) = Gamma(x(t)) for x(t) = sin(t) + t^2: qdot_d, qddot_d equal its time derivatives."""
    rng = np.random.default_rng(42)
    path = _random_ellipse(rng, 3)
    g, out = np.zeros((3, 3)), np.zeros((3, 3))

    def x_of(t):
        return math.sin(t) + t * t, math.cos(t) + 2 * t, -math.sin(t) + 2

    h = 1e-4
    for t in rng.uniform(-2, 2, 30):
        qs = []
        for tt in (t - h, t, t + h):
            x, _, _ = x_of(tt)
            qs.append(_gamma(path, x)[0])
        x, xd, xdd = x_of(t)
        joint_reference(path, x, xd, xdd, g, out)
        np.testing.assert_allclose(out[1], (qs[2] - qs[0]) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(out[2], (qs[2] - 2 * qs[1] + qs[0]) / h**2, atol=1e-4)
