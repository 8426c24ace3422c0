"""Paths declare their derivatives: ``evaluate3`` writes ``[Gamma, Gamma', Gamma'', Gamma''']`` (the first three
rows ``evaluate``'s bits), ``Gamma'''`` agrees with finite differences of ``evaluate``'s ``Gamma''``, and a
path kind without ``Gamma'''`` is refused by name."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from atls.core.paths import (KINDS, Ellipse, JointSpline, MissingDerivatives, derivatives_of,
                             require_derivatives)
from atls.sim.robots import load_robot
from atls.sim.taskpaths import TaskEllipse, TaskLine

REPO_ROOT = Path(__file__).resolve().parents[1]
PANDA_WAYPOINTS = [[0.0, -0.6, 0.0, -2.2, 0.0, 1.8, 0.785], [0.6, -0.3, 0.3, -1.7, 0.4, 2.2, 1.2],
                   [1.2, -0.5, -0.2, -1.3, -0.3, 2.6, 0.4], [1.6, -0.8, 0.1, -1.9, 0.2, 2.0, 0.9]]


def _rows(path, x: float) -> tuple[np.ndarray, np.ndarray]:
    """``evaluate`` and ``evaluate3`` at x, each into a fresh buffer."""
    g = path.evaluate(x, np.zeros((3, path.n))).copy()
    g3 = path.evaluate3(x, np.full((4, path.n), np.nan)).copy()
    return g, g3


def _check_third(path, xs, h: float = 1e-5) -> float:
    """The largest difference between ``Gamma'''`` and the central difference of ``Gamma''``, relative to
    ``1 + |Gamma'''|``; the first three rows of ``evaluate3`` are asserted to be ``evaluate``'s bits."""
    worst = 0.0
    for x in xs:
        g, g3 = _rows(path, float(x))
        assert np.array_equal(g, g3[:3]), x
        gp, gm = _rows(path, float(x) + h)[0], _rows(path, float(x) - h)[0]
        fd = (gp[2] - gm[2]) / (2 * h)
        worst = max(worst, float(np.abs(fd - g3[3]).max() / (1.0 + np.abs(g3[3]).max())))
    return worst


@pytest.mark.parametrize("n", [1, 2, 7])
def test_ellipse_third_derivative(n):
    rng = np.random.default_rng(n)
    path = Ellipse(rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n))
    assert derivatives_of(path) == 3
    # central difference of Gamma'': O(h^2) ~ 1e-10 truncation, eps/h ~ 1e-11 rounding
    assert _check_third(path, rng.uniform(-10, 10, 200)) < 1e-8
    _, g3 = _rows(path, 0.7)
    np.testing.assert_array_equal(g3[3], -g3[1])  # a sin x - b cos x = -Gamma'


@pytest.mark.parametrize("bc", ["clamped", "natural", "not-a-knot"])
def test_spline_third_derivative_is_piecewise_constant(bc):
    rng = np.random.default_rng(7)
    path = JointSpline(rng.uniform(-1, 1, (6, 3)), x_end=2.0, bc=bc)
    assert derivatives_of(path) == 3
    knots = path.knots
    xs = [x for x in rng.uniform(-0.5, 2.5, 400) if np.min(np.abs(knots - x)) > 1e-3]  # no knot inside the stencil
    assert _check_third(path, xs) < 1e-7
    for a, b in zip(knots[:-1], knots[1:]):  # constant on each piece, jumping at the inner knots
        g3s = [_rows(path, float(x))[1][3] for x in np.linspace(a + 1e-9, b - 1e-9, 5)]
        assert all(np.array_equal(g3s[0], g) for g in g3s)
    before, after = _rows(path, float(knots[0]) - 0.3)[1][3], _rows(path, float(knots[0]) + 1e-6)[1][3]
    np.testing.assert_array_equal(before, after)  # past the start: the first piece goes on


def test_first_three_rows_are_evaluate_bits_everywhere():
    rng = np.random.default_rng(3)
    paths = [Ellipse(rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7)),
             JointSpline(PANDA_WAYPOINTS), JointSpline(rng.uniform(-1, 1, (9, 7)), bc="not-a-knot")]
    for path in paths:
        for x in rng.uniform(-1.0, 7.0, 3000):
            g, g3 = _rows(path, float(x))
            assert np.array_equal(g, g3[:3])


@pytest.fixture(scope="module")
def panda_line():
    return TaskLine(load_robot(REPO_ROOT / "models" / "panda.xml"), PANDA_WAYPOINTS[0], displacement=[0.0, 0.3, -0.1])


def test_task_paths_provide_the_third_derivative(panda_line):
    # task paths are joint splines through IK points: they inherit evaluate3
    p2r = load_robot(REPO_ROOT / "models" / "planar_2r.xml")
    ellipse = TaskEllipse(p2r, [0.3, 1.2], a=[0.05, 0.0, 0.0], b=[0.0, 0.0, 0.08], orientation="free")
    for path in (panda_line, ellipse):
        assert derivatives_of(path) == 3
        require_derivatives(path, 3, "task_path")
        xs = [x for x in np.linspace(path.x_start, path.x_end, 157) if np.min(np.abs(path.knots - x)) > 1e-4]
        assert _check_third(path, xs, h=1e-6) < 1e-5


def test_builtin_kinds_declare_three():
    for name in ("ellipse", "joint_spline", "task_ellipse", "task_line"):
        cls = KINDS.resolve(name)
        assert cls.derivatives == 3 and callable(cls.evaluate3), name


class TwoOnly:
    """A path kind of one's own that provides Gamma'' at most (no ``derivatives``)."""

    n, x_start, x_end = 1, 0.0, 1.0

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        out[:, 0] = (x * x, 2 * x, 2.0)
        return out


class ClaimsThree(TwoOnly):
    """Declares 3, but has no evaluate3."""

    derivatives = 3


def test_a_kind_without_the_third_derivative_is_refused_by_name():
    assert derivatives_of(TwoOnly()) == 2
    require_derivatives(TwoOnly(), 2, "my_path")
    with pytest.raises(MissingDerivatives) as info:
        require_derivatives(TwoOnly(), 3, "my_path", "the scaler 'atls3'")
    assert isinstance(info.value, ValueError)
    assert str(info.value).startswith("path kind 'my_path' provides derivatives up to 2; the scaler 'atls3' needs "
                                      "Gamma'''")
    assert (info.value.kind, info.value.provides, info.value.needs) == ("my_path", 2, 3)
    with pytest.raises(MissingDerivatives, match="path kind 'ClaimsThree' provides derivatives up to 2"):
        require_derivatives(ClaimsThree(), 3)


def test_the_paper_ellipse_third_derivative_closed_form():
    path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
    for x in np.linspace(0, 2 * math.pi, 13):
        g3 = path.evaluate3(float(x), np.zeros((4, 2)))
        np.testing.assert_allclose(g3[3], [-0.4 * math.sin(x), -0.8 * math.cos(x)], rtol=0, atol=1e-15)
