"""The third-order KBE: with the torque and velocity bounds alone it gives the second-order KBE's bits; with
constraints on top it is their intersection (NaN kept); it shares one path evaluation and computes the
RNEA derivatives at most once an evaluation; it refuses a path without ``Gamma'''`` and a dynamics model
without what its constraints need, by name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atls.core.bounds import KBE, ReferenceEvaluator
from atls.core.constraints import (JointAcceleration, JointJerk, JointTorque3, JointVelocity3, ToolSpeed,
                                   TorqueRate)
from atls.core.filter3 import Bounds3
from atls.core.kbe3 import KBE3
from atls.core.paths import Ellipse, JointSpline, MissingDerivatives
from atls.core.scaler import CTTerms
from atls.sim.arms import load_arm
from atls.sim.dynamics3 import InverseDynamics3
from atls.sim.robots import InverseDynamics

PANDA_WAYPOINTS = [[0.0, -0.6, 0.0, -2.2, 0.0, 1.8, 0.785], [0.6, -0.3, 0.3, -1.7, 0.4, 2.2, 1.2],
                   [1.2, -0.5, -0.2, -1.3, -0.3, 2.6, 0.4], [1.6, -0.8, 0.1, -1.9, 0.2, 2.0, 0.9]]


class Setup:
    def __init__(self, name: str) -> None:
        self.robot = load_arm(name)
        n = self.robot.n
        self.dyn = InverseDynamics3(self.robot)
        self.path = JointSpline(PANDA_WAYPOINTS) if name == "panda" else Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
        self.kp, self.kv = np.linspace(50, 300, n), np.linspace(5, 30, n)
        self.frame = self.robot.pin_model.getFrameId("tool")
        self.all = (JointAcceleration(np.full(n, 8.0)), JointJerk(np.full(n, 400.0)),
                    TorqueRate(np.full(n, 300.0), margin=0.1), ToolSpeed(0.8, self.frame))

    def states(self, seed: int, count: int):
        """Random states and measurements near the path (feedback terms in b2)."""
        rng = np.random.default_rng(seed)
        g = np.zeros((3, self.path.n))
        for _ in range(count):
            x = float(rng.uniform(self.path.x_start, self.path.x_end))
            q = self.path.evaluate(x, g)[0] + rng.normal(0, 2e-3, self.path.n)
            yield x, float(rng.uniform(0, 1.5)), float(rng.uniform(-3, 3)), q, rng.normal(0, 2e-2, self.path.n)


@pytest.fixture(scope="module", params=["panda", "planar_2r"])
def setup(request) -> Setup:
    return Setup(request.param)


def _same_bits(a: float, b: float) -> bool:
    return a == b or (a != a and b != b)


@pytest.mark.parametrize("explicit", [False, True])
def test_torque_and_velocity_alone_give_the_kbe_bits(setup, explicit):
    lim = setup.robot.limits
    kbe = KBE(setup.dyn, setup.path, lim, setup.kp, setup.kv, 0.1)
    if explicit:  # the second-order constraints named as the KBE3's: they become its KBE's
        lo, hi = 0.9 * lim.tau_min, 0.9 * lim.tau_max  # the margin 0.1 about a centre of 0
        k3 = KBE3(setup.dyn, setup.path, lim, setup.kp, setup.kv, 0.0,
                  constraints=(JointTorque3(lo, hi), JointVelocity3(lim.qdot_min, lim.qdot_max)))
    else:
        k3 = KBE3(setup.dyn, setup.path, lim, setup.kp, setup.kv, 0.1)
    assert k3.kinds() == ("joint_torque", "joint_velocity") and k3.constraints == ()
    for x, xdot, xddot, q, qdot in setup.states(1, 200):
        b = kbe.evaluate(x, xdot, q, qdot)
        b3 = k3.evaluate(x, xdot, xddot, q, qdot)
        assert isinstance(b3, Bounds3)
        assert all(_same_bits(u, v) for u, v in zip((b.u_min, b.u_max, b.v_min, b.v_max), b3[:4]))
        assert (b3.j_min, b3.j_max) == (-math.inf, math.inf)
        t, t3 = kbe.terms(), k3.terms()
        for u, v in zip(t, t3):
            np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(k3.g3[:3], t.g)


def test_constraints_on_top_intersect(setup):
    k3 = KBE3(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, 0.05, constraints=setup.all)
    alone = [KBE3(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, 0.05, constraints=(c,))
             for c in setup.all]
    kbe = KBE(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, 0.05)
    bound = {name: 0 for name in ("u_min", "u_max", "v_max", "j_min", "j_max")}
    for x, xdot, xddot, q, qdot in setup.states(2, 150):
        b3 = k3.evaluate(x, xdot, xddot, q, qdot)
        b = kbe.evaluate(x, xdot, q, qdot)
        parts = [(b.u_min, b.u_max, b.v_max, -math.inf, math.inf)]
        for k, c in zip(alone, setup.all):
            k.evaluate(x, xdot, xddot, q, qdot)
            parts.append(c.bounds3(k.given))
        cols = list(zip(*parts))
        want = Bounds3(max(cols[0]), min(cols[1]), 0.0, min(cols[2]), max(cols[3]), min(cols[4]))
        assert b3 == want
        for name, col, pick in (("u_min", 0, max), ("u_max", 1, min), ("v_max", 2, min), ("j_min", 3, max),
                                ("j_max", 4, min)):
            bound[name] += pick(cols[col][1:]) == getattr(b3, name) != pick(cols[col][:1])  # set by one on top
    assert all(bound.values()), bound  # every bound is, somewhere, set by a constraint on top
    np.testing.assert_array_equal(k3.qddot_d, k3.g3[2] * (xdot * xdot) + k3.g3[1] * xddot)


class Unknown:
    """A constraint that does not know its upper acceleration bound (NaN)."""

    kind, needs, order = "unknown", frozenset(), 2

    def bounds3(self, given):
        return -math.inf, math.nan, math.inf, -1.0, 1.0


def test_nan_is_kept(setup):
    k3 = KBE3(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, constraints=(Unknown(),) + setup.all)
    x, xdot, xddot, q, qdot = next(setup.states(3, 1))
    b3 = k3.evaluate(x, xdot, xddot, q, qdot)
    assert math.isnan(b3.u_max) and not math.isnan(b3.u_min) and b3.j_min >= -1.0 and b3.j_max <= 1.0


class Counting(InverseDynamics3):
    """Counts the RNEA-derivative calls."""

    calls = 0

    def rnea_derivatives(self, q, v, a):
        Counting.calls += 1
        return super().rnea_derivatives(q, v, a)


def test_rnea_derivatives_once_and_only_when_needed(setup):
    dyn = Counting(setup.robot)
    two = KBE3(dyn, setup.path, setup.robot.limits, setup.kp, setup.kv,
               constraints=(TorqueRate(np.full(setup.robot.n, 100.0)), TorqueRate(np.full(setup.robot.n, 50.0))))
    none = KBE3(dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, constraints=setup.all[:2] + setup.all[3:])
    Counting.calls = 0
    for x, xdot, xddot, q, qdot in setup.states(4, 10):
        two.evaluate(x, xdot, xddot, q, qdot)
    assert Counting.calls == 10
    for x, xdot, xddot, q, qdot in setup.states(4, 10):
        none.evaluate(x, xdot, xddot, q, qdot)
    assert Counting.calls == 10


class CountingPath(JointSpline):
    """Counts the path evaluations of either kind."""

    count = 0

    def evaluate(self, x, out):
        CountingPath.count += 1
        return super().evaluate(x, out)


def test_one_path_evaluation_a_sample():
    s = Setup("panda")
    path = CountingPath(PANDA_WAYPOINTS)
    k3 = KBE3(s.dyn, path, s.robot.limits, s.kp, s.kv, constraints=s.all)
    CountingPath.count = 0
    for x, xdot, xddot, q, qdot in s.states(5, 7):
        k3.evaluate(x, xdot, xddot, q, qdot)
    assert CountingPath.count == 7  # evaluate3 runs evaluate once, on its first three rows


def test_using_another_evaluator(setup):
    k3 = KBE3(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, 0.05, constraints=setup.all)
    made = []

    def factory(kbe: KBE) -> ReferenceEvaluator:
        made.append(kbe)
        return ReferenceEvaluator(kbe.dynamics, kbe.path, kbe.kp, kbe.kv, kbe.constraints)

    other = k3.using(factory)
    assert made == [other.kbe] and other.kbe.path is other.view and other.constraints == k3.constraints
    for x, xdot, xddot, q, qdot in setup.states(6, 30):
        assert other.evaluate(x, xdot, xddot, q, qdot) == k3.evaluate(x, xdot, xddot, q, qdot)
        assert isinstance(other.terms(), CTTerms)


class TwoOnly:
    """A path kind of one's own that stops at Gamma''."""

    def __init__(self, path) -> None:
        self.inner, self.n, self.x_start, self.x_end = path, path.n, path.x_start, path.x_end

    def evaluate(self, x, out):
        return self.inner.evaluate(x, out)


def test_a_path_without_the_third_derivative(setup):
    path = TwoOnly(setup.path)
    with pytest.raises(MissingDerivatives, match=r"path kind 'my_path' provides derivatives up to 2; the third-order "
                                                 r"KBE \(its constraints joint_jerk, torque_rate\) needs Gamma'''"):
        KBE3(setup.dyn, path, setup.robot.limits, setup.kp, setup.kv, constraints=setup.all, path_kind="my_path")
    # constraints of order 2 run on it, Gamma''' unknown
    k3 = KBE3(setup.dyn, path, setup.robot.limits, setup.kp, setup.kv,
              constraints=(setup.all[0], setup.all[3]), path_kind="my_path")
    on = KBE3(setup.dyn, setup.path, setup.robot.limits, setup.kp, setup.kv, constraints=(setup.all[0], setup.all[3]))
    x, xdot, xddot, q, qdot = next(setup.states(7, 1))
    assert k3.evaluate(x, xdot, xddot, q, qdot) == on.evaluate(x, xdot, xddot, q, qdot)
    assert np.isnan(k3.g3[3]).all() and not np.isnan(k3.g3[:3]).any()


def test_a_dynamics_model_without_what_the_constraints_need(setup):
    plain = InverseDynamics(setup.robot)
    with pytest.raises(TypeError, match="the KBE3's dynamics model has no rnea_derivatives, tool_jacobian "
                                        r"\(needed by its constraints tool_speed, torque_rate\)"):
        KBE3(plain, setup.path, setup.robot.limits, setup.kp, setup.kv, constraints=setup.all)
    KBE3(plain, setup.path, setup.robot.limits, setup.kp, setup.kv, constraints=setup.all[:2])  # those need nothing
