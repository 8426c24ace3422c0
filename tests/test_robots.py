"""load_robot and InverseDynamics against MuJoCo itself (real MuJoCo, real Pinocchio).

MuJoCo is the plant and Pinocchio the KBE/controller model: both must see the
same H(q), c(q, qdot) + g(q) and friction F, or the "exact model" computed
torque is not exact.  The paper's Cartesian robot has no bias forces at all
(horizontal plane, prismatic joints), so two variants written on the fly add
what it lacks: gravity along the joints and a hinge arm with Coriolis terms.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from conftest import ARM_XML
import pytest

from atls.sim.robots import CLOCK_SENSOR, InverseDynamics, load_robot

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "cartesian_planar.xml"

M1, M2 = 23.90, 3.88
FRICTION = np.array([1.5e-3, 2.8e-3])
TOL = 1e-9



def _variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = MODEL.read_text()
    assert old in text, old
    p = tmp_path / name
    p.write_text(text.replace(old, new))
    return p


@pytest.fixture(scope="module")
def robot():
    return load_robot(MODEL)


def _mujoco_terms(m, d, q, v):
    """Dense H, qfrc_bias and the friction torque F v (= -qfrc_damper) at (q, v)."""
    d.qpos[:] = q
    d.qvel[:] = v
    d.qacc[:] = 0.0
    mujoco.mj_forward(m, d)
    H = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, H)  # MuJoCo 4 order: (m, d, dst)
    return H, d.qfrc_bias.copy(), -d.qfrc_damper.copy()


def _compare_with_mujoco(robot, rng, n_states, q_scale, v_scale, label):
    m = robot.mj_model
    d = mujoco.MjData(m)
    dyn = InverseDynamics(robot)
    n = robot.n
    worst = {"H": 0.0, "bias": 0.0, "friction": 0.0, "tau": 0.0, "rne": 0.0}
    for _ in range(n_states):
        q = rng.uniform(-q_scale, q_scale, n)
        v = rng.uniform(-v_scale, v_scale, n)
        a = rng.uniform(-5.0, 5.0, n)
        H, bias, fric = _mujoco_terms(m, d, q, v)
        worst["H"] = max(worst["H"], np.abs(H - dyn.mass_matrix(q)).max())
        worst["bias"] = max(worst["bias"], np.abs(bias - dyn.bias(q, v)).max())
        worst["friction"] = max(worst["friction"], np.abs(fric - robot.friction * v).max())
        tau = dyn.tau(q, v, a)
        worst["tau"] = max(worst["tau"], np.abs(tau - (H @ a + bias + fric)).max())
        # the same through MuJoCo's own RNEA with the acceleration a
        d.qacc[:] = a
        res = np.zeros(n)
        mujoco.mj_rne(m, d, 1, res)
        worst["rne"] = max(worst["rne"], np.abs(tau - (res + fric)).max())
        # H a through inertia_times (b1 of eq. 10)
        worst["H"] = max(worst["H"], np.abs(dyn.inertia_times(q, a) - H @ a).max())
    print(f"\n[{label}] largest MuJoCo-vs-Pinocchio differences over {n_states} states: "
          + ", ".join(f"{k} {v:.3e}" for k, v in worst.items()))
    for k, v in worst.items():
        assert v <= TOL, (label, k, v)
    return worst


def test_paper_robot_matches_mujoco_at_random_states(robot):
    rng = np.random.default_rng(20090101)
    _compare_with_mujoco(robot, rng, 50, q_scale=1.0, v_scale=0.65, label="cartesian_planar")


def test_paper_robot_masses_and_friction(robot):
    dyn = InverseDynamics(robot)
    rng = np.random.default_rng(1)
    for q in rng.uniform(-1, 1, (10, 2)):
        np.testing.assert_allclose(dyn.mass_matrix(q), np.diag([M1 + M2, M2]), rtol=0, atol=1e-12)
        # no bias forces at all in the horizontal plane
        np.testing.assert_allclose(dyn.bias(q, rng.uniform(-1, 1, 2)), 0.0, atol=1e-12)
    np.testing.assert_allclose(robot.friction, FRICTION, rtol=0, atol=0)
    np.testing.assert_allclose(robot.mj_model.dof_damping, FRICTION, rtol=0, atol=0)
    # tau = H a + F v exactly
    q, v, a = np.array([0.3, -0.2]), np.array([0.5, -0.6]), np.array([1.5, -2.0])
    np.testing.assert_allclose(dyn.tau(q, v, a), np.diag([M1 + M2, M2]) @ a + FRICTION * v,
                               rtol=1e-14, atol=1e-14)


def test_paper_robot_metadata(robot):
    assert robot.joint_names == ("q1", "q2")
    assert robot.n == 2
    m = robot.mj_model
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, CLOCK_SENSOR)
    assert sid >= 0 and m.sensor_type[sid] == mujoco.mjtSensor.mjSENS_CLOCK
    assert robot.clock_adr == m.sensor_adr[sid]
    d = mujoco.MjData(m)
    d.time = 1.25
    mujoco.mj_forward(m, d)
    assert d.sensordata[robot.clock_adr] == 1.25
    assert m.opt.timestep == 1e-4
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_gravity_variant_matches_mujoco(tmp_path):
    # gravity with components along both slide joints: g(q) != 0, checks the gravity hand-over
    p = _variant(tmp_path, "tilted.xml", 'integrator="RK4"', 'integrator="RK4" gravity="-3.0 1.5 -9.81"')
    robot = load_robot(p)
    dyn = InverseDynamics(robot)
    np.testing.assert_allclose(dyn.bias(np.zeros(2), np.zeros(2)), [3.0 * (M1 + M2), -1.5 * M2], rtol=1e-12)
    _compare_with_mujoco(robot, np.random.default_rng(7), 50, q_scale=1.0, v_scale=1.0, label="tilted gravity")


def test_hinge_arm_matches_mujoco(tmp_path):
    # configuration-dependent H(q), Coriolis/centrifugal terms and gravity
    p = tmp_path / "arm.xml"
    p.write_text(ARM_XML)
    robot = load_robot(p)
    np.testing.assert_allclose(robot.friction, [0.05, 0.02])
    worst = _compare_with_mujoco(robot, np.random.default_rng(3), 50, q_scale=np.pi, v_scale=3.0,
                                 label="hinge arm")
    assert robot.limits.tau_max.tolist() == [40.0, 20.0]
    assert robot.limits.qdot_max.tolist() == [2.0, 3.0]
    assert worst["H"] <= TOL


def test_forward_dynamics_inverts_inverse_dynamics(robot):
    """ctrl = tau(q, v, a) makes MuJoCo's qacc equal a (damping sign and friction included)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    dyn = InverseDynamics(robot)
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(50):
        q = rng.uniform(-1, 1, 2)
        v = rng.uniform(-0.65, 0.65, 2)
        a = rng.uniform(-0.5, 0.5, 2)  # |tau| < 15 for these accelerations
        tau = dyn.tau(q, v, a)
        assert np.all(np.abs(tau) < 15.0)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, v, tau
        mujoco.mj_forward(m, d)
        worst = max(worst, np.abs(d.qacc - a).max())
    print(f"\nforward(inverse(a)) - a: {worst:.3e}")
    assert worst <= 1e-12


def test_limits_read_from_model(robot):
    lim = robot.limits
    np.testing.assert_array_equal(lim.tau_max, [15.0, 15.0])
    np.testing.assert_array_equal(lim.tau_min, [-15.0, -15.0])
    np.testing.assert_array_equal(lim.qdot_max, [0.65, 0.65])
    np.testing.assert_array_equal(lim.qdot_min, [-0.65, -0.65])
    assert lim.problems() == []


def test_limits_overridden_by_arguments():
    r = load_robot(MODEL, tau_max=[10.0, 12.0])
    np.testing.assert_array_equal(r.limits.tau_max, [10.0, 12.0])
    np.testing.assert_array_equal(r.limits.tau_min, [-10.0, -12.0])  # mirrored
    np.testing.assert_array_equal(r.limits.qdot_max, [0.65, 0.65])  # untouched
    r = load_robot(MODEL, tau_max=[10.0, 12.0], tau_min=[-3.0, -4.0], qdot_max=[1.0, 2.0])
    np.testing.assert_array_equal(r.limits.tau_min, [-3.0, -4.0])
    np.testing.assert_array_equal(r.limits.qdot_max, [1.0, 2.0])
    np.testing.assert_array_equal(r.limits.qdot_min, [-1.0, -2.0])
    r = load_robot(MODEL, qdot_min=[-0.1, -0.2])
    np.testing.assert_array_equal(r.limits.qdot_min, [-0.1, -0.2])
    np.testing.assert_array_equal(r.limits.qdot_max, [0.65, 0.65])
    np.testing.assert_array_equal(r.limits.tau_max, [15.0, 15.0])
    r = load_robot(MODEL, tau_min=[-5.0, -6.0])  # only the lower torque bound given
    np.testing.assert_array_equal(r.limits.tau_min, [-5.0, -6.0])
    np.testing.assert_array_equal(r.limits.tau_max, [15.0, 15.0])
    # the motors take the bounds the limits now say (the plant applies what the controller commands)
    assert r.mj_model.actuator_forcerange[0].tolist() == [-5.0, 15.0]
    assert load_robot(MODEL).mj_model.actuator_forcerange[0].tolist() == [-15.0, 15.0]


def test_timestep_and_integrator_arguments():
    r = load_robot(MODEL, timestep=5e-5, integrator="euler")
    assert r.mj_model.opt.timestep == 5e-5
    assert r.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    r = load_robot(MODEL, integrator="IMPLICITFAST")
    assert r.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert r.mj_model.opt.timestep == 1e-4


def test_limits_problems_reported():
    r = load_robot(MODEL, tau_max=[10.0, 12.0], tau_min=[1.0, -1.0], qdot_max=[0.5, -0.5])
    probs = r.limits.problems()
    assert any("tau_min" in p for p in probs)
    assert any("qdot_max" in p for p in probs)


def _applied_torque_at_saturation(robot):
    """Torque MuJoCo actually applies to each joint for a huge command (ctrl = +-1e6)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    out = []
    for sign in (1.0, -1.0):
        d.ctrl[:] = sign * 1e6
        mujoco.mj_forward(m, d)
        out.append(d.qfrc_actuator.copy())
    return out[0], out[1]


def test_model_limits_equal_what_mujoco_applies_paper_model(robot):
    hi, lo = _applied_torque_at_saturation(robot)
    np.testing.assert_array_equal(robot.limits.tau_max, hi)
    np.testing.assert_array_equal(robot.limits.tau_min, lo)


def test_model_limits_with_gear(tmp_path):
    """With gear 2 and forcerange +-15 the joint torque reaches +-30 (forcerange is in actuator space)."""
    p = _variant(tmp_path, "gear.xml", 'forcerange="-15 15"/>', 'forcerange="-15 15" gear="2"/>')
    robot = load_robot(p)
    hi, lo = _applied_torque_at_saturation(robot)
    np.testing.assert_array_equal(hi, [30.0, 30.0])  # MuJoCo's own answer
    np.testing.assert_array_equal(robot.limits.tau_max, hi)
    np.testing.assert_array_equal(robot.limits.tau_min, lo)


def test_model_limits_with_narrower_ctrlrange(tmp_path):
    """ctrlrange +-10 inside forcerange +-15: MuJoCo never applies more than 10."""
    text = MODEL.read_text().replace('ctrlrange="-15 15" forcerange="-15 15"',
                                     'ctrlrange="-10 10" forcerange="-15 15"')
    p = tmp_path / "narrow.xml"
    p.write_text(text)
    robot = load_robot(p)
    hi, lo = _applied_torque_at_saturation(robot)
    np.testing.assert_array_equal(hi, [10.0, 10.0])
    np.testing.assert_array_equal(robot.limits.tau_max, hi)
    np.testing.assert_array_equal(robot.limits.tau_min, lo)


def test_config_torque_bounds_become_the_motor_ranges():
    """A torque bound above the model's motor range would be clipped silently by MuJoCo:
    the overridden bounds are the motors' ranges too."""
    import mujoco

    from atls.sim.robots import load_robot

    r = load_robot(REPO / "models" / "planar_2r.xml", tau_max=[100.0, 30.0])
    np.testing.assert_array_equal(r.mj_model.actuator_ctrlrange, [[-100, 100], [-30, 30]])
    np.testing.assert_array_equal(r.mj_model.actuator_forcerange, [[-100, 100], [-30, 30]])
    d = mujoco.MjData(r.mj_model)
    d.ctrl[:] = [95.0, 29.0]
    mujoco.mj_forward(r.mj_model, d)
    np.testing.assert_allclose(d.qfrc_actuator, [95.0, 29.0])


def test_every_model_is_checked_at_load(robot, tmp_path):
    """The motors and the two libraries' agreement are checked for MJCF models too."""
    from atls.sim.model_checks import ActuatorError
    from atls.sim.robots import LimitsError

    assert robot.consistency.rel == 0.0 and robot.consistency.states >= 3  # no bias forces, exact masses
    assert robot.urdf is None and robot.notes == ()
    servo = _variant(tmp_path, "servo.xml", '<motor name="tau2" joint="q2"', '<position name="tau2" joint="q2" kp="50"')
    with pytest.raises(ActuatorError, match="'tau2': position servo"):
        load_robot(servo)
    with pytest.raises(LimitsError) as info:
        load_robot(MODEL, fixed_joints=["q2"])
    assert info.value.key == "fixed_joints" and "URDF models only" in info.value.message
