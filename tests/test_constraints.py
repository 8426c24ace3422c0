"""Third-order constraints against independent oracles, the constraint registry, and the RNEA derivatives and
frame Jacobian of :class:`atls.sim.dynamics3.InverseDynamics3` against finite differences.

The oracle of each constraint is a simulated reference motion ``q(t) = Gamma(x(t))`` with the polynomial
``x(t) = x0 + xdot0 t + xddot0 t^2 / 2 + j t^3 / 6``: with the path derivative the constraint allows at the
bound (``xddot0 = u_max``, ``j = j_max``, ``xdot0 = v_max``, ...), the joint acceleration, jerk, torque rate or
tool speed computed numerically from that motion (finite differences in t of ``Gamma(x(t))`` alone, of the
torque (5) along it, of the tool's position) lies at the limit for the joint that binds and within it for
the others, on the Panda (a joint spline) and on the 2R arm (the paper's ellipse), at random states.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from atls.core.bounds import JointTorque, JointVelocity
from atls.core.constraints import (CONSTRAINTS, ConstraintError, JointAcceleration, JointJerk, JointTorque3,
                                   JointVelocity3, ToolSpeed, TorqueRate, build_constraint, from_limits)
from atls.core.dynamics import Limits
from atls.core.errors import ParamError
from atls.core.kbe3 import KBE3
from atls.core.paths import Ellipse, JointSpline
from atls.core.registry import UnknownName
from atls.sim.arms import load_arm
from atls.sim.dynamics3 import InverseDynamics3, fills_lower_triangle
from conftest import on_import_path

PANDA_WAYPOINTS = [[0.0, -0.6, 0.0, -2.2, 0.0, 1.8, 0.785], [0.6, -0.3, 0.3, -1.7, 0.4, 2.2, 1.2],
                   [1.2, -0.5, -0.2, -1.3, -0.3, 2.6, 0.4], [1.6, -0.8, 0.1, -1.9, 0.2, 2.0, 0.9]]
# Franka's interface limits (libfranka rate_limiting.h), the 2R arm's chosen to bind at moderate path speeds
LIMITS = {
    "panda": dict(qddot=[15, 7.5, 10, 12.5, 15, 20, 20], qdddot=[7500, 3750, 5000, 6250, 7500, 10000, 10000],
                  rate=[1000.0] * 7, speed=1.7),
    "planar_2r": dict(qddot=[6.0, 9.0], qdddot=[40.0, 60.0], rate=[60.0, 25.0], speed=0.5),
}


class Arm:
    """A robot, its path, its third-order dynamics and a KBE3 factory for one constraint."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.robot = load_arm(name)
        self.dyn = InverseDynamics3(self.robot)
        n = self.robot.n
        if name == "panda":
            self.path = JointSpline(PANDA_WAYPOINTS)
        else:
            self.path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
        self.frame = self.robot.pin_model.getFrameId("tool")
        self.kp, self.kv = np.full(n, 100.0), np.full(n, 20.0)
        self.limits = LIMITS[name]

    def kbe3(self, *constraints) -> KBE3:
        return KBE3(self.dyn, self.path, self.robot.limits, self.kp, self.kv, constraints=constraints)

    def states(self, seed: int, count: int):
        """Random ``(x, xdot, xddot)`` away from the spline's knots (no jump of Gamma''' inside a stencil)."""
        rng = np.random.default_rng(seed)
        knots = getattr(self.path, "knots", np.array([]))
        out = []
        while len(out) < count:
            x = float(rng.uniform(self.path.x_start, self.path.x_end))
            if knots.size and np.min(np.abs(knots - x)) < 0.02:
                continue
            out.append((x, float(rng.uniform(0.05, 1.0)), float(rng.uniform(-2.0, 2.0))))
        return out


@pytest.fixture(scope="module", params=["panda", "planar_2r"])
def arm(request) -> Arm:
    return Arm(request.param)


def _x(x0: float, v0: float, a0: float, j: float, t: float) -> tuple[float, float, float]:
    """``x(t)``, ``xdot(t)``, ``xddot(t)`` of the cubic ``x0 + v0 t + a0 t^2/2 + j t^3/6``."""
    return x0 + t * (v0 + t * (a0 / 2 + t * j / 6)), v0 + t * (a0 + t * j / 2), a0 + t * j


def _q(path, x0, v0, a0, j, t) -> np.ndarray:
    """``q(t) = Gamma(x(t))``: the position row only (the oracle uses no derivative of the path)."""
    return path.evaluate(_x(x0, v0, a0, j, t)[0], np.zeros((3, path.n)))[0].copy()


def _joint_reference(path, x0, v0, a0, j, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q, qdot, qddot`` of the reference at t by eqs. (1), (3), (4) (second-order terms only)."""
    x, xd, xdd = _x(x0, v0, a0, j, t)
    g = path.evaluate(x, np.zeros((3, path.n)))
    return g[0].copy(), g[1] * xd, g[2] * xd * xd + g[1] * xdd


def _at_bound(value: np.ndarray, limit: np.ndarray) -> tuple[float, float]:
    """``(closest |value_i| / limit_i to 1 minus 1, largest |value_i| / limit_i)``."""
    ratio = np.abs(value) / limit
    return float(np.min(np.abs(ratio - 1.0))), float(np.max(ratio))


def _check(ratios: list[tuple[float, float]], tol: float, least: int) -> None:
    """Each feasible state at the bound (one joint at its limit, none beyond), and enough of them."""
    assert len(ratios) >= least, len(ratios)
    worst_gap = max(r[0] for r in ratios)
    worst_over = max(r[1] for r in ratios)
    assert worst_gap < tol, worst_gap
    assert worst_over < 1.0 + tol, worst_over


def test_joint_acceleration_at_its_bound(arm):
    limit = np.array(arm.limits["qddot"], float)
    c = JointAcceleration(limit)
    k = arm.kbe3(c)
    h = 1e-3
    ratios = []
    for x0, v0, a0 in arm.states(1, 40):
        k.evaluate(x0, v0, a0, arm.path.evaluate(x0, np.zeros((3, arm.path.n)))[0], np.zeros(arm.robot.n))
        u_min, u_max, v_max, j_min, j_max = c.bounds3(k.given)
        assert (v_max, j_min, j_max) == (math.inf, -math.inf, math.inf)
        if not u_min <= u_max:
            continue
        for u in (u_min, u_max):
            q2m, qm, q0, qp, q2p = (_q(arm.path, x0, v0, u, 0.0, t) for t in (-2 * h, -h, 0.0, h, 2 * h))
            ratios.append(_at_bound((16 * (qp + qm) - (q2p + q2m) - 30 * q0) / (12 * h * h), limit))
    # fourth-order second difference: O(h^4) truncation, eps |q| / h^2 ~ 1e-9 rad/s^2 rounding
    _check(ratios, 1e-6, 30)


def test_joint_jerk_at_its_bound(arm):
    limit = np.array(arm.limits["qdddot"], float)
    c = JointJerk(limit)
    k = arm.kbe3(c)
    ratios = []
    for x0, v0, a0 in arm.states(2, 40):
        k.evaluate(x0, v0, a0, arm.path.evaluate(x0, np.zeros((3, arm.path.n)))[0], np.zeros(arm.robot.n))
        u_min, u_max, v_max, j_min, j_max = c.bounds3(k.given)
        assert (u_min, u_max, v_max) == (-math.inf, math.inf, math.inf)
        if not j_min <= j_max:
            continue
        for j in (j_min, j_max):
            h = 1e-3 / max(1.0, abs(j)) ** (1 / 3)  # keeps j h^3 small against x
            q2m, qm, qp, q2p = (_q(arm.path, x0, v0, a0, j, t) for t in (-2 * h, -h, h, 2 * h))
            ratios.append(_at_bound((q2p - 2 * qp + 2 * qm - q2m) / (2 * h ** 3), limit))
    # third difference: O(h^2) truncation ~1e-7 relative, eps |q| / h^3 rounding ~1e-7 rad/s^3
    _check(ratios, 1e-5, 30)


@pytest.mark.parametrize("margin", [0.0, 0.2])
def test_torque_rate_at_its_bound(arm, margin):
    limit = np.array(arm.limits["rate"], float)
    c = TorqueRate(limit, margin=margin)
    k = arm.kbe3(c)
    tau = arm.dyn.tau  # eq. (5) by RNEA, friction included: no RNEA derivative in the oracle
    h = 1e-5
    ratios = []
    for x0, v0, a0 in arm.states(3, 40):
        k.evaluate(x0, v0, a0, arm.path.evaluate(x0, np.zeros((3, arm.path.n)))[0], np.zeros(arm.robot.n))
        u_min, u_max, v_max, j_min, j_max = c.bounds3(k.given)
        assert (u_min, u_max, v_max) == (-math.inf, math.inf, math.inf)
        if not j_min <= j_max:
            continue
        for j in (j_min, j_max):
            tp = tau(*_joint_reference(arm.path, x0, v0, a0, j, h)).copy()
            tm = tau(*_joint_reference(arm.path, x0, v0, a0, j, -h)).copy()
            ratios.append(_at_bound((tp - tm) / (2 * h), limit * (1 - margin)))
    # central difference of tau: O(h^2) truncation and eps |tau| / h rounding, both ~1e-9 N m/s
    _check(ratios, 1e-6, 30)


def test_tool_speed_at_its_bound(arm):
    s = arm.limits["speed"]
    c = ToolSpeed(s, arm.frame)
    k = arm.kbe3(c)
    model = arm.robot.pin_model
    data = model.createData()

    def tool(q):
        pin.framesForwardKinematics(model, data, q)
        return data.oMf[arm.frame].translation.copy()

    h = 1e-6
    speeds = []
    for x0, v0, a0 in arm.states(4, 30):
        k.evaluate(x0, v0, a0, arm.path.evaluate(x0, np.zeros((3, arm.path.n)))[0], np.zeros(arm.robot.n))
        u_min, u_max, v_max, j_min, j_max = c.bounds3(k.given)
        assert (u_min, u_max, j_min, j_max) == (-math.inf, math.inf, -math.inf, math.inf)
        assert 0 < v_max < math.inf
        pp, pm = tool(_q(arm.path, x0, v_max, 0.0, 0.0, h)), tool(_q(arm.path, x0, v_max, 0.0, 0.0, -h))
        speeds.append(float(np.linalg.norm(pp - pm)) / (2 * h))
    np.testing.assert_allclose(speeds, s, rtol=1e-7)


def test_tool_speed_unbounded_where_the_tool_does_not_move():
    class Still:
        """A model whose tool frame does not move (a zero Jacobian)."""

        def tool_jacobian(self, q, frame_id):
            return np.zeros((3, q.size))

    class Given:
        g = np.ones((4, 2))
        dynamics = Still()

    assert ToolSpeed(1.0, 3).bounds3(Given())[2] == math.inf
    Given.g = np.full((4, 2), np.nan)
    assert math.isnan(ToolSpeed(1.0, 3).bounds3(Given())[2])  # unknown stays unknown


def test_second_order_constraints_give_the_kbe_bits(arm):
    lim = arm.robot.limits
    t3, v3 = JointTorque3(lim.tau_min, lim.tau_max), JointVelocity3(lim.qdot_min, lim.qdot_max)
    t2, v2 = JointTorque(lim.tau_min.tolist(), lim.tau_max.tolist()), JointVelocity(lim.qdot_min.tolist(),
                                                                                      lim.qdot_max.tolist())
    # on top of the KBE (a plugin-like wrapper keeps them from becoming the KBE's own)
    k = arm.kbe3(*(_OnTop(c) for c in (t3, v3)))
    rng = np.random.default_rng(5)
    for x0, v0, a0 in arm.states(5, 20):
        q = arm.path.evaluate(x0, np.zeros((3, arm.path.n)))[0] + rng.normal(0, 1e-3, arm.robot.n)
        k.evaluate(x0, v0, a0, q, rng.normal(0, 1e-2, arm.robot.n))
        lo, hi, _ = t2.bounds(k.kbe.evaluator)
        assert t3.bounds3(k.given) == (lo, hi, math.inf, -math.inf, math.inf)
        assert v3.bounds3(k.given) == (-math.inf, math.inf, v2.bounds(k.kbe.evaluator)[2], -math.inf, math.inf)
    assert type(t3.second_order()) is JointTorque and type(v3.second_order()) is JointVelocity


class _OnTop:
    """A constraint passed through unchanged, without ``second_order`` (so evaluated on top of the KBE)."""

    def __init__(self, c) -> None:
        self.c, self.kind, self.needs, self.order = c, c.kind, c.needs, c.order

    def bounds3(self, given):
        return self.c.bounds3(given)


# ---- InverseDynamics3 against finite differences


def test_rnea_derivatives_against_finite_differences(arm):
    dyn = arm.dyn
    n = arm.robot.n
    rng = np.random.default_rng(6)
    assert fills_lower_triangle(dyn.model, dyn.model.createData())  # Pinocchio 4.1 writes both triangles
    h = 1e-6
    buffers = None
    for _ in range(5):
        q, v, a = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        dq, dv, m = dyn.rnea_derivatives(q, v, a)
        if buffers is None:
            buffers = (dq, dv, m)
        assert all(x is y for x, y in zip((dq, dv, m), buffers))  # the same buffers at every call
        dq, dv, m = dq.copy(), dv.copy(), m.copy()
        eye = np.eye(n)
        fd_q = np.column_stack([(dyn.tau(q + h * e, v, a) - dyn.tau(q - h * e, v, a)) / (2 * h) for e in eye])
        fd_v = np.column_stack([(dyn.tau(q, v + h * e, a) - dyn.tau(q, v - h * e, a)) / (2 * h) for e in eye])
        fd_a = np.column_stack([(dyn.tau(q, v, a + h * e) - dyn.tau(q, v, a - h * e)) / (2 * h) for e in eye])
        scale = 1.0 + np.abs(dyn.tau(q, v, a)).max()
        assert np.abs(fd_q - dq).max() / scale < 1e-7
        assert np.abs(fd_v - dv).max() / scale < 1e-7  # the friction F on the diagonal included
        assert np.abs(fd_a - m).max() / scale < 1e-7
        np.testing.assert_array_equal(m, m.T)
        np.testing.assert_allclose(m, pin.crba(dyn.model, dyn.model.createData(), q), rtol=0, atol=1e-12)
    assert np.any(arm.robot.friction > 0)


def test_tool_jacobian_against_finite_differences(arm):
    dyn, fid = arm.dyn, arm.frame
    model, data = arm.robot.pin_model, arm.robot.pin_model.createData()
    n = arm.robot.n
    rng = np.random.default_rng(7)
    h = 1e-6

    def tool(q):
        pin.framesForwardKinematics(model, data, q)
        return data.oMf[fid].translation.copy()

    for _ in range(5):
        q = rng.uniform(-1, 1, n)
        jac = dyn.tool_jacobian(q, fid)
        assert jac.shape == (3, n)
        fd = np.column_stack([(tool(q + h * e) - tool(q - h * e)) / (2 * h) for e in np.eye(n)])
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


def test_derivatives_leave_the_torque_arrays_alone(arm):
    # rnea_derivatives and tool_jacobian run on data of their own: tau's and inertia_times' are untouched
    dyn, n = arm.dyn, arm.robot.n
    q, v, a = np.full(n, 0.3), np.full(n, 0.2), np.full(n, 0.1)
    before = dyn.tau(q, v, a).copy(), dyn.inertia_times(q, a).copy()
    tau_data = dyn.data.tau.copy()
    dyn.rnea_derivatives(q + 1, v + 1, a + 1)
    dyn.tool_jacobian(q + 1, arm.frame)
    np.testing.assert_array_equal(dyn.data.tau, tau_data)
    np.testing.assert_array_equal(dyn.tau(q, v, a), before[0])
    np.testing.assert_array_equal(dyn.inertia_times(q, a), before[1])


# ---- the registry and building by name


class SpeedCap:
    """A constraint of one's own: ``xdot <= cap`` everywhere."""

    kind = "speed_cap"
    needs: frozenset[str] = frozenset()
    order = 2

    def __init__(self, cap: float) -> None:
        if not cap > 0:
            raise ParamError("cap", f"must be > 0, got {cap}")
        self.cap = cap

    def bounds3(self, given):
        return -math.inf, math.inf, self.cap, -math.inf, math.inf


def test_builtins_are_registered():
    assert set(CONSTRAINTS.builtin_names()) == {"joint_torque", "joint_velocity", "joint_acceleration", "joint_jerk",
                                                "torque_rate", "tool_speed"}
    for name in CONSTRAINTS.builtin_names():
        assert CONSTRAINTS.resolve(name).kind == name


def test_build_by_name_and_its_errors():
    c = build_constraint("joint_jerk", {"qdddot_max": [1.0, 2.0]})
    assert isinstance(c, JointJerk) and c.qdddot_max.tolist() == [1.0, 2.0]
    rate = build_constraint("torque_rate", {"tau_rate_max": [10.0, 20.0], "margin": 0.5})
    assert rate.tau_rate_max.tolist() == [5.0, 10.0]
    with pytest.raises(ConstraintError) as info:
        build_constraint("joint_jerk", {"qdddot_max": [1.0, -2.0]})
    assert (info.value.kind, info.value.param) == ("joint_jerk", "qdddot_max")
    assert str(info.value).startswith("constraint 'joint_jerk': qdddot_max: must be finite and > 0")
    with pytest.raises(ConstraintError, match=r"constraint 'joint_jerk': jerk_max: unknown parameter \(known: "
                                              r"qdddot_max\)"):
        build_constraint("joint_jerk", {"jerk_max": [1.0]})
    with pytest.raises(ConstraintError, match="constraint 'tool_speed': frame_id: missing"):
        build_constraint("tool_speed", {"tool_speed_max": 1.0})
    with pytest.raises(ConstraintError, match="constraint 'torque_rate': margin: must be a fraction in"):
        build_constraint("torque_rate", {"tau_rate_max": [1.0], "margin": 1.0})
    with pytest.raises(ConstraintError, match="constraint 'joint_torque': tau_min: must be below tau_max"):
        build_constraint("joint_torque", {"tau_min": [1.0], "tau_max": [-1.0]})
    with pytest.raises(UnknownName, match="unknown constraint 'joint_snap'; known: joint_acceleration"):
        build_constraint("joint_snap", {})


def test_a_constraint_of_ones_own_by_reference():
    arm = Arm("planar_2r")
    ref = f"{__name__}:SpeedCap"
    cap = build_constraint(ref, {"cap": 0.05})
    assert isinstance(cap, SpeedCap)
    with pytest.raises(ConstraintError, match=f"constraint '{ref}': cap: must be > 0"):
        build_constraint(ref, {"cap": 0.0})
    with pytest.raises(ConstraintError, match="is not a constraint: it has no kind, needs, order, bounds3"):
        build_constraint(f"{__name__}:Arm", {"name": "planar_2r"})
    free, capped = arm.kbe3(), arm.kbe3(cap)
    q0 = arm.path.evaluate(1.0, np.zeros((3, 2)))[0]
    b_free = free.evaluate(1.0, 0.3, 0.0, q0, np.zeros(2))
    b = capped.evaluate(1.0, 0.3, 0.0, q0, np.zeros(2))
    assert b_free.v_max > 0.05 and b.v_max == 0.05
    assert b._replace(v_max=b_free.v_max) == b_free
    CONSTRAINTS.discard(ref)  # resolving a reference remembers it
    CONSTRAINTS.discard(f"{__name__}:Arm")


ENTRY_POINTS = "[atls.constraints]\nspeed_cap = atls_c3_plugin:SpeedCap\nbroken = atls_c3_plugin:Missing\n"
PLUGIN = '''
import math


class SpeedCap:
    """xdot <= cap."""

    kind = "speed_cap"
    needs = frozenset()
    order = 2

    def __init__(self, cap):
        self.cap = cap

    def bounds3(self, given):
        return -math.inf, math.inf, self.cap, -math.inf, math.inf
'''


def test_a_constraint_of_ones_own_by_entry_point(tmp_path):
    (tmp_path / "atls_c3_plugin.py").write_text(PLUGIN)
    info = tmp_path / "atls_c3_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: atls-c3-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    with on_import_path(tmp_path, "atls_c3_plugin"):
        assert {"speed_cap", "broken"} <= set(CONSTRAINTS.plugin_names())
        c = build_constraint("speed_cap", {"cap": 0.2})
        assert type(c).__module__ == "atls_c3_plugin" and c.cap == 0.2
        with pytest.raises(UnknownName, match="constraint 'broken' .* cannot be loaded"):
            build_constraint("broken", {})
        CONSTRAINTS.discard("speed_cap")


def test_from_limits():
    n = 2
    base = dict(tau_min=-np.ones(n), tau_max=np.ones(n), qdot_min=-np.ones(n), qdot_max=np.ones(n))
    assert from_limits(Limits(**base)) == ()
    full = Limits(**base, qddot_max=np.array([1.0, 2.0]), qdddot_max=np.array([3.0, 4.0]),
                  tau_rate_max=np.array([5.0, 6.0]), tool_speed_max=0.25)
    cs = from_limits(full, frame_id=4, rate_margin=0.5)
    assert [c.kind for c in cs] == ["joint_acceleration", "joint_jerk", "torque_rate", "tool_speed"]
    assert cs[2].tau_rate_max.tolist() == [2.5, 3.0] and (cs[3].tool_speed_max, cs[3].frame_id) == (0.25, 4)
    with pytest.raises(ValueError, match="needs the tool frame's id"):
        from_limits(full)
    assert [c.kind for c in from_limits(Limits(**base, qdddot_max=np.array([3.0, 4.0])))] == ["joint_jerk"]
