"""The serial-arm models: MuJoCo (plant) and Pinocchio (KBE) see the same dynamics.

For UR5, Panda, the planar 2R arm and the paper's Cartesian robot, MuJoCo's
dense mass matrix and ``qfrc_bias`` (Coriolis, centrifugal, gravity) must equal
Pinocchio's ``crba`` and ``rnea(q, v, 0)`` at random states; for UR5 and Panda
both Pinocchio routes are checked (the generated MJCF, the source URDF).
The generated files must be reproducible and hold no path of this machine.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from atls.sim import urdf
from atls.sim.arms import (
    ARMS,
    TOOL_SITE,
    add_visual_meshes,
    arm_joints,
    load_arm,
    urdf_path,
)
from atls.sim.plant import Plant, actuator_map
from atls.sim.robot_data import share_dir
from atls.sim.robots import InverseDynamics, load_robot
from atls.sim.urdf import UrdfError
from atls.sim.urdf_robot import mesh_spec as urdf_mesh_spec
from atls.sim.urdf_robot import pinocchio_model

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
N_STATES = 50
TOL = 1e-8
GENERATED = ("ur5", "panda")
DOUBLE_PENDULUM = "example-robot-data/robots/double_pendulum_description/urdf/double_pendulum.urdf"


def pinocchio_from_urdf(name: str) -> pin.Model:
    """Pinocchio's model of a generated arm's URDF, its joints welded."""
    return pinocchio_model(urdf_path(name), ARMS[name].fixed_joints)


def mesh_spec(name: str) -> mujoco.MjSpec:
    """MuJoCo's spec of a generated arm's URDF with its meshes."""
    return urdf_mesh_spec(urdf_path(name), ARMS[name].fixed_joints)


def read_urdf_limits(source, **overrides):
    """The joints of a URDF (an arm name or a share-relative path) and their effort and velocity bounds."""
    path = urdf_path(source)
    joints = arm_joints(source) if source in ARMS else urdf.read_joints(urdf.weld(path))
    effort, velocity = urdf.joint_limits(path, joints, **overrides)
    return joints, effort, velocity


def _load(name: str, pinocchio: str = "mjcf"):
    if name == "cartesian_planar":
        return load_robot(MODELS / "cartesian_planar.xml")
    return load_arm(name, pinocchio=pinocchio)


def _random_states(robot, rng, n=N_STATES):
    m = robot.mj_model
    lo = np.where(m.jnt_limited, m.jnt_range[:, 0], -1.0)
    hi = np.where(m.jnt_limited, m.jnt_range[:, 1], 1.0)
    for _ in range(n):
        yield rng.uniform(lo, hi), rng.uniform(robot.limits.qdot_min, robot.limits.qdot_max)


def _mujoco_terms(m, d, q, v):
    d.qpos[:] = q
    d.qvel[:] = v
    mujoco.mj_forward(m, d)
    H = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, H)  # MuJoCo 4 order: (m, d, dst)
    return H, d.qfrc_bias.copy()


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    """Largest entry difference over the largest entry of the reference (0 when both are 0)."""
    diff = float(np.max(np.abs(a - ref)))
    scale = max(float(np.max(np.abs(ref))), float(np.max(np.abs(a))))
    return 0.0 if diff == 0.0 else diff / scale


@pytest.mark.parametrize(
    "name, pinocchio",
    [
        ("cartesian_planar", "mjcf"),
        ("planar_2r", "mjcf"),
        ("ur5", "mjcf"),
        ("ur5", "urdf"),
        ("panda", "mjcf"),
        ("panda", "urdf"),
    ],
)
def test_mass_matrix_and_bias_agree(name, pinocchio):
    robot = _load(name, pinocchio)
    m = robot.mj_model
    d = mujoco.MjData(m)
    pm = robot.pin_model
    pd = pm.createData()
    assert m.nq == m.nv == pm.nq == pm.nv == robot.n
    assert tuple(pm.names[1:]) == robot.joint_names
    np.testing.assert_array_equal(pm.gravity.linear, [0.0, 0.0, -9.81])
    zero = np.zeros(robot.n)
    worst_h = worst_b = 0.0
    for q, v in _random_states(robot, np.random.default_rng(20090101)):
        H, bias = _mujoco_terms(m, d, q, v)
        worst_h = max(worst_h, _rel(H, pin.crba(pm, pd, q)))
        worst_b = max(worst_b, _rel(bias, pin.rnea(pm, pd, q, v, zero)))
    print(f"\n{name} (Pinocchio from {pinocchio}): largest relative difference "
          f"H {worst_h:.2e}, c+g {worst_b:.2e} over {N_STATES} states")
    assert worst_h <= TOL
    assert worst_b <= TOL


def test_planar_2r_closed_form():
    """H and g of the 2R arm against the textbook formulas in the model's comment."""
    robot = load_arm("planar_2r")
    m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
    m1, m2, L1, lc1, lc2, g = 4.0, 2.5, 1.0, 0.5, 0.4, 9.81
    I1, I2 = 0.335833, 0.134333
    for q, _ in _random_states(robot, np.random.default_rng(7), 10):
        H, bias = _mujoco_terms(m, d, q, np.zeros(2))
        c2 = np.cos(q[1])
        h12 = I2 + m2 * (lc2**2 + L1 * lc2 * c2)
        Hc = np.array([[I1 + I2 + m1 * lc1**2 + m2 * (L1**2 + lc2**2 + 2 * L1 * lc2 * c2), h12],
                       [h12, I2 + m2 * lc2**2]])
        g12 = g * m2 * lc2 * np.cos(q[0] + q[1])
        gc = np.array([g * (m1 * lc1 + m2 * L1) * np.cos(q[0]) + g12, g12])
        np.testing.assert_allclose(H, Hc, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bias, gc, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", GENERATED)
def test_limits_and_friction_come_from_the_urdf(name):
    robot = load_arm(name)
    joints, effort, velocity = read_urdf_limits(name)
    assert joints.names == robot.joint_names
    assert robot.limits.problems() == []
    np.testing.assert_array_equal(robot.limits.tau_max, effort)
    np.testing.assert_array_equal(robot.limits.tau_min, -effort)
    np.testing.assert_array_equal(robot.limits.qdot_max, velocity)
    np.testing.assert_array_equal(robot.limits.qdot_min, -velocity)
    np.testing.assert_array_equal(robot.mj_model.jnt_range, np.c_[joints.lower, joints.upper])
    np.testing.assert_array_equal(robot.friction, pinocchio_from_urdf(name).damping)
    np.testing.assert_array_equal(robot.friction, joints.damping)
    assert robot.extras["urdf"] == urdf_path(name)
    np.testing.assert_array_equal(robot.extras["urdf_joints"].effort, effort)


def test_panda_has_its_seven_arm_joints_and_keeps_the_finger_mass():
    welded = pinocchio_from_urdf("panda")
    full = pin.buildModelFromUrdf(str(urdf_path("panda")))
    assert welded.nq == 7 and full.nq == 9
    assert pin.computeTotalMass(welded) == pytest.approx(pin.computeTotalMass(full), rel=1e-14)
    m = load_arm("panda").mj_model
    assert sum(m.body_mass) == pytest.approx(pin.computeTotalMass(full), rel=1e-14)


def test_urdf_limit_missing_or_zero_is_an_error_unless_overridden(tmp_path):
    with pytest.raises(UrdfError, match=r"joint1 \(effort 0.0\); joint2 \(effort 0.0\); joint1 \(velocity 0.0\)"):
        read_urdf_limits(DOUBLE_PENDULUM)
    with pytest.raises(UrdfError, match=r"joint1 \(effort 0.0\)") as info:
        read_urdf_limits(DOUBLE_PENDULUM, velocity=2.0, effort={"joint2": 3.0})
    assert info.value.key == "effort"
    _, effort, velocity = read_urdf_limits(DOUBLE_PENDULUM, effort={"joint1": 5.0, "joint2": 3.0}, velocity=[2.0, 4.0])
    np.testing.assert_array_equal(effort, [5.0, 3.0])
    np.testing.assert_array_equal(velocity, [2.0, 4.0])
    with pytest.raises(UrdfError, match="no moving joint 'elbow'"):
        read_urdf_limits(DOUBLE_PENDULUM, effort={"elbow": 1.0})
    p = tmp_path / "nolimit.urdf"
    p.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(UrdfError, match=r"j \(effort missing\); j \(velocity missing\)"):
        read_urdf_limits(str(p))


def _generator():
    spec = importlib.util.spec_from_file_location("generate_arm_models", REPO / "scripts" / "generate_arm_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_models_are_reproducible_and_machine_independent(tmp_path):
    gen = _generator()
    assert gen.main(["--out-dir", str(tmp_path / "a")]) == 0
    gen.generate(tmp_path / "b")
    share = str(share_dir())
    for name in GENERATED:
        first = (tmp_path / "a" / f"{name}.xml").read_text()
        assert first == (tmp_path / "b" / f"{name}.xml").read_text()
        assert first == (MODELS / f"{name}.xml").read_text(), (
            f"models/{name}.xml is out of date: run scripts/generate_arm_models.py"
        )
        for machine_path in (share, str(REPO), "package://", "file="):
            assert machine_path not in first


@pytest.mark.parametrize("name", GENERATED)
def test_generated_model_equals_mujoco_urdf_model(name):
    """The written file compiles to MuJoCo's own model of the URDF, number for number."""
    m = load_arm(name).mj_model
    src = mesh_spec(name).compile()
    assert m.nbody == src.nbody and m.njnt == src.njnt
    for field in ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia",
                  "jnt_axis", "jnt_range", "dof_damping"):
        np.testing.assert_allclose(getattr(m, field), getattr(src, field), rtol=0, atol=1e-15, err_msg=field)


@pytest.mark.parametrize("name", GENERATED)
def test_visual_meshes_from_the_installed_package(name):
    spec = mujoco.MjSpec.from_file(str(MODELS / f"{name}.xml"))
    plain = spec.compile()
    added = add_visual_meshes(spec)
    m = spec.compile()
    assert added > 0 and m.nmesh == added
    src = mesh_spec(name).compile()
    meshes = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    src_meshes = [g for g in range(src.ngeom) if src.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(meshes) == len(src_meshes) == added
    assert not np.any(m.geom_contype[meshes]) and not np.any(m.geom_conaffinity[meshes])
    d, ds, dp = mujoco.MjData(m), mujoco.MjData(src), mujoco.MjData(plain)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(*m.jnt_range.T)
        for model, data in ((m, d), (src, ds), (plain, dp)):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
        np.testing.assert_allclose(d.geom_xpos[meshes], ds.geom_xpos[src_meshes], atol=1e-12)
        np.testing.assert_allclose(d.geom_xmat[meshes], ds.geom_xmat[src_meshes], atol=1e-12)
        H, Hp = np.zeros((m.nv, m.nv)), np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, H)
        mujoco.mj_fullM(plain, dp, Hp)
        np.testing.assert_array_equal(H, Hp)  # the meshes carry no mass


@pytest.mark.parametrize("name, frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp")])
def test_tool_site_is_the_urdf_tool_frame(name, frame):
    robot = load_arm(name)
    m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
    model = pinocchio_from_urdf(name)
    data = model.createData()
    fid = model.getFrameId(frame)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, TOOL_SITE)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(*m.jnt_range.T)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(d.site_xpos[site], data.oMf[fid].translation, atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3), data.oMf[fid].rotation, atol=1e-12)


@pytest.mark.parametrize("name", ("planar_2r",) + GENERATED)
def test_plant_holds_the_arm_with_gravity_compensation(name):
    """The models go through the plant: a motor per joint, KBE torques hold the arm still."""
    robot = load_arm(name)
    joints, gears = actuator_map(robot.mj_model)
    np.testing.assert_array_equal(joints, np.arange(robot.n))
    np.testing.assert_array_equal(gears, 1.0)
    m = robot.mj_model
    q0 = np.where(m.jnt_limited, m.jnt_range.mean(axis=1), 0.3)
    plant = Plant(robot)
    plant.reset(q0)
    plant.data.ctrl[:] = InverseDynamics(robot).bias(q0, np.zeros(robot.n))
    mujoco.mj_step(m, plant.data, nstep=1000)  # 0.1 s
    assert np.max(np.abs(plant.data.qvel)) < 1e-9
    assert np.max(np.abs(plant.data.qpos - q0)) < 1e-9
