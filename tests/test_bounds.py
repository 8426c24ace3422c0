"""The KBE, eqs. (9)-(15), on the real robot, checked against MuJoCo's own dynamics."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
from conftest import ARM_XML
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atls.core.bounds import KBE, JointTorque, JointVelocity, acceleration_bounds, intersect, velocity_bound
from atls.core.paths import Ellipse
from atls.sim.robots import InverseDynamics, load_robot

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "cartesian_planar.xml"
KP = np.array([200.0, 200.0])
KV = np.array([60.0, 60.0])



def paper_ellipse() -> Ellipse:
    return Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])


@pytest.fixture(scope="module")
def robot():
    return load_robot(MODEL)


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    p = tmp_path_factory.mktemp("arm") / "arm.xml"
    p.write_text(ARM_XML)
    return load_robot(p)


def _setups(robot, arm):
    yield "cartesian", robot, paper_ellipse(), KP, KV
    yield "arm", arm, Ellipse([0.3, -0.5], [0.6, 0.2], [-0.1, 0.9]), np.array([100.0, 80.0]), np.array([20.0, 15.0])


def _mujoco_b1_b2(robot, g, xdot, q, qdot, kp, kv):
    """b1 = H(Gamma) Gamma' and eq. (11) assembled from MuJoCo at q = Gamma(x), qdot = Gamma' xdot."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = g[0]
    d.qvel[:] = g[1] * xdot
    mujoco.mj_forward(m, d)
    H = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, H)
    b1 = H @ g[1]
    b2 = (H @ g[2]) * xdot**2 + d.qfrc_bias - d.qfrc_damper + kp * (g[0] - q) + kv * (g[1] * xdot - qdot)
    return b1, b2


def test_b1_b2_equal_mujoco_terms(robot, arm):
    worst = 0.0
    for label, rob, path, kp, kv in _setups(robot, arm):
        kbe = KBE(InverseDynamics(rob), path, rob.limits, kp, kv)
        rng = np.random.default_rng(9)
        g = np.zeros((3, path.n))
        for _ in range(50):
            x = rng.uniform(-1.0, 7.5)
            xdot = rng.uniform(0.0, 3.0)
            path.evaluate(x, g)
            q = g[0] + rng.uniform(-0.05, 0.05, path.n)
            qdot = g[1] * xdot + rng.uniform(-0.2, 0.2, path.n)
            kbe.evaluate(x, xdot, q, qdot)
            b1, b2 = _mujoco_b1_b2(rob, g, xdot, q, qdot, kp, kv)
            d1 = np.abs(kbe.b1 - b1).max()
            d2 = np.abs(kbe.b2 - b2).max()
            assert d1 <= 1e-9 * max(1.0, np.abs(b1).max()), (label, d1)
            assert d2 <= 1e-9 * max(1.0, np.abs(b2).max()), (label, d2)
            worst = max(worst, d1, d2)
    print(f"\nKBE b1/b2 vs MuJoCo: largest difference {worst:.3e}")


def test_b1_b2_paper_robot_closed_form(robot):
    """For the Cartesian robot (11) is diag(m1+m2, m2) Gamma'' xdot^2 + F Gamma' xdot + feedback."""
    kbe = KBE(InverseDynamics(robot), paper_ellipse(), robot.limits, KP, KV)
    H = np.diag([23.90 + 3.88, 3.88])
    F = np.array([1.5e-3, 2.8e-3])
    x, xdot = 1.1, 0.7
    q, qdot = np.array([0.2, 0.6]), np.array([0.3, 0.1])
    G = np.array([0.4 * (1 - math.cos(x)), 0.8 * math.sin(x)])
    G1 = np.array([0.4 * math.sin(x), 0.8 * math.cos(x)])
    G2 = np.array([0.4 * math.cos(x), -0.8 * math.sin(x)])
    kbe.evaluate(x, xdot, q, qdot)
    np.testing.assert_allclose(kbe.b1, H @ G1, rtol=1e-13)
    np.testing.assert_allclose(kbe.b2, H @ G2 * xdot**2 + F * G1 * xdot + KP * (G - q) + KV * (G1 * xdot - qdot),
                               rtol=1e-12)


def _check_contained(b1, b2, u_min, u_max, lo, hi, rng):
    """Returns 'feasible' or 'infeasible' after checking the bounds' meaning."""
    scale = max(1.0, np.abs(b2).max(), np.abs(hi).max())
    tol = 1e-9 * scale
    if u_min <= u_max:
        assert math.isfinite(u_min) and math.isfinite(u_max)
        us = np.concatenate([[u_min, u_max], rng.uniform(u_min, u_max, 20)])
        for u in us:
            tau = b1 * u + b2
            assert np.all(tau <= hi + tol) and np.all(tau >= lo - tol), (u, tau)
        # some joint is at its bound at each end of the range ...
        for u in (u_min, u_max):
            tau = b1 * u + b2
            assert np.min(np.minimum(np.abs(tau - hi), np.abs(tau - lo))) <= tol
        # ... and just beyond it some joint leaves its range
        # a step that moves every active joint's torque by at least 1e-6 * scale
        du = 1e-6 * scale / np.min(np.abs(b1[b1 != 0.0]))
        for u in (u_max + du + 1e-6 * abs(u_max), u_min - du - 1e-6 * abs(u_min)):
            tau = b1 * u + b2
            assert np.any(tau > hi + tol) or np.any(tau < lo - tol), u
        return "feasible"
    # empty range: no acceleration at all satisfies (12)
    for u in np.concatenate([[u_min, u_max, 0.5 * (u_min + u_max)], np.linspace(-1e3, 1e3, 201)]):
        tau = b1 * u + b2
        assert np.any(tau > hi + tol) or np.any(tau < lo - tol), u
    return "infeasible"


@pytest.mark.parametrize("margin", [0.0, 0.2])
def test_torque_within_bounds_for_u_in_range(robot, arm, margin):
    kinds = {"feasible": 0, "infeasible": 0}
    for label, rob, path, kp, kv in _setups(robot, arm):
        kbe = KBE(InverseDynamics(rob), path, rob.limits, kp, kv, torque_margin=margin)
        lim = rob.limits
        mid = 0.5 * (lim.tau_max + lim.tau_min)
        half = 0.5 * (lim.tau_max - lim.tau_min) * (1 - margin)
        lo, hi = mid - half, mid + half
        np.testing.assert_allclose(kbe.tau_min, lo)
        np.testing.assert_allclose(kbe.tau_max, hi)
        rng = np.random.default_rng(123)
        g = np.zeros((3, path.n))
        for i in range(300):
            x = rng.uniform(0.0, 2 * math.pi)
            path.evaluate(x, g)
            vmax = velocity_bound(g[1].tolist(), lim.qdot_min.tolist(), lim.qdot_max.tolist())
            xdot = rng.uniform(0.0, 1.5 * vmax)
            err = 0.002 if i % 3 else 0.05  # every third state far from the path
            q = g[0] + rng.uniform(-err, err, path.n)
            qdot = g[1] * xdot + rng.uniform(-10 * err, 10 * err, path.n)
            b = kbe.evaluate(x, xdot, q, qdot)
            assert b.v_min == 0.0
            kinds[_check_contained(kbe.b1, kbe.b2, b.u_min, b.u_max, lo, hi, rng)] += 1
    print(f"\nmargin {margin}: {kinds}")
    assert kinds["feasible"] > 100
    assert kinds["infeasible"] > 0  # both branches exercised


def test_torque_margin_shrinks_the_range(robot):
    path = paper_ellipse()
    dyn = InverseDynamics(robot)
    full = KBE(dyn, path, robot.limits, KP, KV)
    rng = np.random.default_rng(4)
    g = np.zeros((3, 2))
    prev = None
    for margin in (0.0, 0.1, 0.3, 0.6, 0.9):
        k = KBE(dyn, path, robot.limits, KP, KV, torque_margin=margin)
        np.testing.assert_allclose(k.tau_max, 15.0 * (1 - margin))
        np.testing.assert_allclose(k.tau_min, -15.0 * (1 - margin))
        widths = []
        for _ in range(30):
            x = rng.uniform(0.3, 2.8)
            path.evaluate(x, g)
            b_full = full.evaluate(x, 0.3, g[0], g[1] * 0.3)
            b = k.evaluate(x, 0.3, g[0], g[1] * 0.3)
            assert b_full.u_min <= b.u_min <= b.u_max <= b_full.u_max
            assert b.v_max == b_full.v_max  # the margin touches torques only
            widths.append(b.u_max - b.u_min)
        if prev is not None:
            assert np.all(np.array(widths) < np.array(prev))
        prev = widths
        rng = np.random.default_rng(4)  # same states for each margin
    for bad in (-0.1, 1.0, 1.5):
        with pytest.raises(ValueError):
            KBE(dyn, path, robot.limits, KP, KV, torque_margin=bad)


def test_v_max_eq15_on_the_paper_path(robot):
    kbe = KBE(InverseDynamics(robot), paper_ellipse(), robot.limits, KP, KV)
    rng = np.random.default_rng(15)
    qmax = robot.limits.qdot_max
    for x in np.concatenate([rng.uniform(0, 2 * math.pi, 300), [0.0, math.pi / 2, math.pi]]):
        b = kbe.evaluate(x, 0.0, np.zeros(2), np.zeros(2))
        g1 = kbe.g[1]
        v = np.abs(g1 * b.v_max)
        assert np.all(v <= qmax * (1 + 1e-12))
        assert np.max(v / qmax) == pytest.approx(1.0, rel=1e-12)  # the binding joint is at its bound
        expected = min(0.65 / abs(gi) for gi in g1 if gi != 0.0)
        assert b.v_max == pytest.approx(expected, rel=1e-14)
    # at x = 0: Gamma'_1 = 0 exactly, the bound is joint 2's 0.65 / 0.8
    b = kbe.evaluate(0.0, 0.0, np.zeros(2), np.zeros(2))
    assert kbe.g[1][0] == 0.0
    assert b.v_max == pytest.approx(0.65 / 0.8, rel=1e-15)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.one_of(st.just(0.0), st.floats(1e-6, 5), st.floats(-5, -1e-6)),
                       st.floats(0.01, 3), st.floats(0.01, 3)), min_size=1, max_size=7),
)
def test_velocity_bound_asymmetric(rows):
    g1 = [r[0] for r in rows]
    lo = [-r[1] for r in rows]
    hi = [r[2] for r in rows]
    v = velocity_bound(g1, lo, hi)
    if all(gi == 0.0 for gi in g1):
        assert v == math.inf
        return
    assert v > 0
    qd = [gi * v for gi in g1]
    assert all(lo_i * (1 + 1e-12) <= q <= hi_i * (1 + 1e-12) for q, lo_i, hi_i in zip(qd, lo, hi))
    binding = [abs(q - hi_i) <= 1e-12 * hi_i or abs(q - lo_i) <= 1e-12 * -lo_i
               for q, lo_i, hi_i, gi in zip(qd, lo, hi, g1) if gi != 0.0]
    assert any(binding)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.one_of(st.just(0.0), st.floats(1e-6, 5), st.floats(-5, -1e-6)),
                       st.floats(-30, 30), st.floats(0.5, 20), st.floats(0.5, 20)),
             min_size=1, max_size=7),
    st.randoms(use_true_random=False),
)
def test_acceleration_bounds_random_vectors(rows, rnd):
    b1 = np.array([r[0] for r in rows])
    b2 = np.array([r[1] for r in rows])
    lo = np.array([-r[2] for r in rows])
    hi = np.array([r[3] for r in rows])
    u_min, u_max = acceleration_bounds(b1.tolist(), b2.tolist(), lo.tolist(), hi.tolist())
    active = b1 != 0.0
    if not np.all((b2[~active] >= lo[~active]) & (b2[~active] <= hi[~active])):
        # a joint with b1 = 0 whose b2 is already out of range: no acceleration helps
        assert (u_min, u_max) == (math.inf, -math.inf)
        return
    if not active.any():
        assert (u_min, u_max) == (-math.inf, math.inf)
        return
    sub = active
    _check_contained(b1[sub], b2[sub], u_min, u_max, lo[sub], hi[sub], np.random.default_rng(rnd.randint(0, 99)))


def test_acceleration_bounds_degenerate_inputs():
    inf = math.inf
    lo, hi = [-15.0, -15.0], [15.0, 15.0]
    # a joint with b1 = 0 gives (-inf, inf): only the other joint counts
    assert acceleration_bounds([0.0, 2.0], [5.0, 1.0], lo, hi) == ((-15.0 - 1.0) / 2.0, (15.0 - 1.0) / 2.0)
    # negative b1 swaps the roles of the bounds
    assert acceleration_bounds([-2.0, 0.0], [1.0, 0.0], lo, hi) == ((15.0 - 1.0) / -2.0, (-15.0 - 1.0) / -2.0)
    # all zero: no bound at all
    assert acceleration_bounds([0.0, 0.0], [3.0, -4.0], lo, hi) == (-inf, inf)
    # a zero-b1 joint already beyond its range: empty
    assert acceleration_bounds([0.0, 2.0], [16.0, 1.0], lo, hi) == (inf, -inf)
    assert acceleration_bounds([], [], [], []) == (-inf, inf)
    # NaN in b2 or b1 (a NaN measurement): (nan, nan)
    for b1, b2 in (([1.0, 2.0], [math.nan, 0.0]), ([1.0, 2.0], [0.0, math.nan]),
                   ([math.nan, 2.0], [0.0, 0.0]), ([0.0, 2.0], [math.nan, 0.0])):
        u_min, u_max = acceleration_bounds(b1, b2, lo, hi)
        assert math.isnan(u_min) and math.isnan(u_max)
    # asymmetric torque range: U- = (lo - b2)/b1, U+ = (hi - b2)/b1
    assert acceleration_bounds([4.0], [2.0], [-6.0], [10.0]) == (-2.0, 2.0)
    # empty intersection reported as U+ < U-
    u_min, u_max = acceleration_bounds([1.0, 1.0], [20.0, -20.0], lo, hi)
    assert u_max < u_min


def test_velocity_bound_degenerate_inputs():
    assert velocity_bound([0.0, 0.0], [-1.0, -1.0], [1.0, 1.0]) == math.inf
    assert velocity_bound([], [], []) == math.inf
    assert velocity_bound([0.0, 0.5], [-1.0, -1.0], [1.0, 2.0]) == 4.0
    assert velocity_bound([-0.5, 0.0], [-1.0, -1.0], [1.0, 2.0]) == 2.0  # qdot_min / Gamma'
    assert velocity_bound([-0.5, 0.25], [-0.1, -1.0], [1.0, 2.0]) == pytest.approx(0.2)


def test_kbe_nan_measurement_gives_nan_acceleration_bounds(robot):
    kbe = KBE(InverseDynamics(robot), paper_ellipse(), robot.limits, KP, KV)
    b = kbe.evaluate(1.0, 0.2, np.array([math.nan, 0.0]), np.zeros(2))
    assert math.isnan(b.u_min) and math.isnan(b.u_max)
    assert b.v_max == pytest.approx(velocity_bound(kbe.g[1].tolist(), [-0.65] * 2, [0.65] * 2))
    b = kbe.evaluate(1.0, 0.2, np.zeros(2), np.array([0.0, math.nan]))
    assert math.isnan(b.u_min) and math.isnan(b.u_max)


def test_zero_b1_joint_out_of_range_is_infeasible(robot):
    """b1_i = 0 gives phi_i = inf, psi_i = -inf in the paper's (12)-(13); but when that
    joint's b2_i is itself beyond its torque range no path acceleration can satisfy (12):
    the KBE reports an empty range, (inf, -inf), instead of ignoring the joint.

    At x = 0 on the paper ellipse Gamma'_1 = 0, so b1_1 = 0 exactly.
    """
    kbe = KBE(InverseDynamics(robot), paper_ellipse(), robot.limits, KP, KV)
    b = kbe.evaluate(0.0, 0.0, np.array([-0.1, 0.0]), np.zeros(2))  # b2_1 = Kp * 0.1 = 20 N
    assert kbe.b1[0] == 0.0
    assert kbe.b2[0] == pytest.approx(20.0)
    assert (b.u_min, b.u_max) == (math.inf, -math.inf)
    # within range, joint 1 sets no bound: only joint 2 bounds the acceleration
    b = kbe.evaluate(0.0, 0.0, np.array([-0.05, 0.0]), np.zeros(2))  # b2_1 = 10 N
    b1_2 = 3.88 * 0.8
    assert (b.u_min, b.u_max) == (pytest.approx(-15.0 / b1_2), pytest.approx(15.0 / b1_2))

def test_the_kbe_intersects_its_list_of_constraints(robot):
    """The KBE holds its constraints as a list, (6) then (7); another list is intersected: a tighter
    velocity range lowers xdot^+ and leaves the acceleration bounds' bits as they were."""
    path, x, xdot, q, qdot = paper_ellipse(), 1.1, 0.7, np.array([0.2, 0.6]), np.array([0.3, 0.1])
    kbe = KBE(InverseDynamics(robot), path, robot.limits, KP, KV)
    assert kbe.kinds() == ("joint_torque", "joint_velocity")
    assert [type(c) for c in kbe.constraints] == [JointTorque, JointVelocity]
    b = kbe.evaluate(x, xdot, q, qdot)
    want = acceleration_bounds(kbe.b1.tolist(), kbe.b2.tolist(), kbe.tau_min, kbe.tau_max)
    assert (b.u_min, b.u_max, b.v_min) == (*want, 0.0)
    assert b.v_max == velocity_bound(kbe.g[1].tolist(), kbe.qdot_min, kbe.qdot_max)
    tight = JointVelocity((0.5 * robot.limits.qdot_min).tolist(), (0.5 * robot.limits.qdot_max).tolist())
    listed = KBE(InverseDynamics(robot), path, robot.limits, KP, KV, constraints=kbe.constraints + (tight,))
    c = listed.evaluate(x, xdot, q, qdot)
    assert (c.u_min, c.u_max) == (b.u_min, b.u_max) and c.v_max == pytest.approx(0.5 * b.v_max, rel=1e-15)


def test_intersect_keeps_unknown_and_infeasible_bounds():
    inf, nan = math.inf, math.nan
    assert intersect([(-1.0, 2.0, inf), (-inf, inf, 3.0), (-0.5, 5.0, 4.0)]) == (-0.5, 2.0, 0.0, 3.0)
    u_min, u_max, _, v_max = intersect([(nan, nan, inf), (-inf, inf, 3.0)])
    assert math.isnan(u_min) and math.isnan(u_max) and v_max == 3.0
    assert intersect([(-inf, inf, 3.0), (inf, -inf, inf)])[:2] == (inf, -inf)


def test_a_constraint_needing_what_the_model_lacks_is_refused(robot):
    class Positions:  # a dynamics model with no inertia_times, which the torque constraint needs
        def tau(self, q, v, a):
            return a

    with pytest.raises(TypeError, match="no inertia_times"):
        KBE(Positions(), paper_ellipse(), robot.limits, KP, KV)
