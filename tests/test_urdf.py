"""URDF robots (atls.sim.urdf, atls.sim.urdf_robot, atls.sim.robot_data) and the model checks (atls.sim.model_checks).

Every example-robot-data alias loads from its URDF, MuJoCo and Pinocchio agree
on it, and a short joint-spline experiment runs with and without the filter;
a URDF of one's own with a welded joint, a tool frame and a missing effort
limit; published-style position servos refused; bad references and keys give
one-line errors naming the ``[robot]`` key.
"""

from __future__ import annotations

import copy
import pickle
import tomllib
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from atls.sim import robot_data, urdf
from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment, parse_experiment
from atls.core.errors import ModelError
from atls.sim.model_checks import (
    ActuatorError,
    ModelMismatchError,
    check_consistency,
    check_torque_motors,
)
from atls.experiment.prepare import model_path, prepare
from atls.experiment.provenance import config_hash
from atls.outputs.robot_view import body_entities, log_robot_geometry, visual_model
from atls.sim.robots import load_robot
from atls.experiment.run import run

DATA = Path(__file__).parent / "data"
ALIASES = sorted(robot_data.ALIASES)
SHORT = 0.3
"""Seconds of each alias's experiment run here (the full length is in the file)."""

ARM3_URDF = """<?xml version="1.0"?>
<robot name="arm3">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0 0 0.15"/><mass value="2.0"/>
      <inertia ixx="0.02" iyy="0.02" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.15 0 0" rpy="0.1 0 0"/><mass value="1.5"/>
      <inertia ixx="0.002" iyy="0.012" izz="0.012" ixy="0.0005" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.12 0.01 0"/><mass value="1.0"/>
      <inertia ixx="0.001" iyy="0.006" izz="0.006" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="jaw">
    <inertial><origin xyz="0.02 0 0"/><mass value="0.2"/>
      <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder_yaw" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="40" velocity="2"/><dynamics damping="0.1"/>
  </joint>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="40" velocity="2"/><dynamics damping="0.05"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="0" velocity="2.5"/><dynamics damping="0.02"/>
  </joint>
  <joint name="jaw_joint" type="prismatic">
    <parent link="link3"/><child link="jaw"/><origin xyz="0.25 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="0.1"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/><child link="tip"/><origin xyz="0.3 0 0" rpy="0 1.5708 0"/>
  </joint>
</robot>
"""


def _arm3_doc(**robot) -> dict:
    """A short joint-spline experiment on the 3-link arm (``robot`` replaces ``[robot]`` keys)."""
    return {
        "experiment": {"name": "arm3", "duration": SHORT},
        "robot": {"model": "arm3.urdf", "fixed_joints": ["jaw_joint"], "tool_frame": "tip",
                  "effort": {"elbow": 15.0}, **robot},
        "controller": {"kp": [80.0, 120.0, 25.0], "kv": [8.0, 12.0, 2.5]},
        "path": {"kind": "joint_spline", "waypoints": [[0.0, 0.3, 0.5], [0.8, 0.6, 1.0], [1.4, 0.2, 0.4]],
                 "x_end": 1.0, "bc": "clamped"},
        "timelaw": {"kind": "trapezoidal", "end": 1.0, "velocity": 3.0, "accel": 18.0},
        "run": [{"name": "no_filter", "scaler": "none"}, {"name": "filter", "scaler": "atls"}],
    }


@pytest.fixture
def arm3(tmp_path) -> Path:
    p = tmp_path / "arm3.urdf"
    p.write_text(ARM3_URDF)
    return p


def _config_error(tmp_path: Path, doc: dict, *, at_prepare: bool = False) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        e = parse_experiment(tmp_path / "cfg.toml", doc)
        assert at_prepare, "the config was accepted"
        prepare(e)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(tmp_path / "cfg.toml")), msg
    return info.value


def _short(alias: str):
    e = load_experiment(DATA / "urdf" / f"urdf_{alias}_spline.toml")
    return e.replace(duration=SHORT)


# ------------------------------------------------------------------ the aliases


@pytest.mark.parametrize("alias", ALIASES)
def test_alias_loads_agrees_and_runs_with_and_without_the_filter(alias):
    e = _short(alias)
    assert e.model == f"example-robot-data:{alias}"
    p = prepare(e)
    robot, c = p.robot, p.robot.consistency
    print(f"\n{alias}: {robot.n} joints, MuJoCo vs Pinocchio largest relative difference {c.rel:.2e} "
          f"(mass {c.mass_rel:.1e}, bias {c.bias_rel:.1e}, tool {c.tool_abs:.1e} m)")
    assert c.rel < 1e-12 and c.tool_abs < 1e-12
    m = robot.mj_model
    assert m.nu == m.nv == m.nq == robot.pin_model.nv == robot.n
    assert robot.urdf.path == model_path(e.model) and robot.urdf.tool_frame == robot_data.ALIASES[alias].tool_frame
    assert robot.pin_model.existFrame("tool") and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool") >= 0
    assert m.ngeom == 0 and m.opt.timestep == 1e-4 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    none, filt = (run(p, spec).metrics for spec in e.runs)
    print(f"{alias}: e_max {none.e_max:.3g} without the filter, {filt.e_max:.3g} with it ({SHORT} s)")
    assert np.isfinite(none.e_max) and np.isfinite(filt.e_max)
    assert filt.e_max < none.e_max


def test_alias_limits_welds_and_damping_come_from_the_urdf():
    e = _short("panda")
    robot = prepare(e, build_scalers=False).robot
    assert robot.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert robot.mj_model.neq == 0  # the fingers' mimic went with the weld
    np.testing.assert_array_equal(robot.limits.tau_max, [87] * 4 + [12] * 3)
    np.testing.assert_array_equal(robot.limits.qdot_max, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(robot.friction, [0.003] * 7)
    np.testing.assert_array_equal(robot.mj_model.actuator_forcerange[0], [-87, 87])
    full = pin.buildModelFromUrdf(str(model_path(e.model)))
    assert pin.computeTotalMass(robot.pin_model) == pytest.approx(pin.computeTotalMass(full), rel=1e-14)


def test_coulomb_friction_dropped_with_a_note_continuous_joints_unbounded():
    z1 = prepare(_short("z1"), build_scalers=False).robot
    assert np.all(z1.mj_model.dof_frictionloss == 0)
    np.testing.assert_array_equal(z1.friction, [1, 2, 1, 1, 1, 1])
    assert any("Coulomb" in n for n in z1.notes)
    kinova = prepare(_short("kinova"), build_scalers=False).robot
    assert kinova.mj_model.jnt_limited.astype(bool).tolist() == [False, True, True, False, True, False]
    assert np.isinf(kinova.pin_model.upperPositionLimit[[0, 3, 5]]).all()


def test_path_form_of_a_reference_and_its_welds(tmp_path):
    doc = tomllib.loads((DATA / "urdf" / "urdf_panda_spline.toml").read_text())
    doc["experiment"]["duration"] = SHORT
    doc["robot"]["model"] = "example-robot-data:panda_description/urdf/panda.urdf"
    err = _config_error(tmp_path, doc, at_prepare=True)
    assert err.key == "robot.fixed_joints" and "panda_finger_joint2" in err.message and "mimics" in err.message
    doc["robot"]["fixed_joints"] = ["panda_finger_joint1", "panda_finger_joint2"]
    e = parse_experiment(tmp_path / "cfg.toml", doc)
    assert e.model == "example-robot-data:panda_description/urdf/panda.urdf"
    robot = prepare(e, build_scalers=False).robot
    assert robot.n == 7 and robot.urdf.tool_frame is None and not robot.pin_model.existFrame("tool")
    assert pickle.loads(pickle.dumps(e)) == e  # pure data: goes to a worker as it is


# ------------------------------------------------------------------ a URDF of one's own


def test_own_urdf_with_a_weld_a_tool_frame_and_an_effort_override(tmp_path, arm3):
    e = parse_experiment(tmp_path / "cfg.toml", _arm3_doc())
    assert e.model == str(arm3)
    p = prepare(e)
    robot = p.robot
    print(f"\narm3: MuJoCo vs Pinocchio largest relative difference {robot.consistency.rel:.2e}")
    assert robot.joint_names == ("shoulder_yaw", "shoulder_pitch", "elbow")
    assert robot.consistency.rel < 1e-12 and robot.consistency.tool_abs < 1e-12
    np.testing.assert_array_equal(robot.limits.tau_max, [40, 40, 15])
    np.testing.assert_array_equal(robot.limits.qdot_max, [2, 2, 2.5])
    np.testing.assert_array_equal(robot.friction, [0.1, 0.05, 0.02])
    assert robot.urdf.fixed_joints == ("jaw_joint",)
    assert pin.computeTotalMass(robot.pin_model) == pytest.approx(4.7)
    assert sum(robot.mj_model.body_mass) == pytest.approx(4.7)
    none, filt = (run(p, spec).metrics for spec in e.runs)
    print(f"arm3: e_max {none.e_max:.3g} without the filter, {filt.e_max:.3g} with it")
    assert filt.e_max < none.e_max and filt.torque_excess <= 1e-9


def test_own_urdf_tool_frame_serves_task_paths(tmp_path, arm3):
    doc = _arm3_doc()
    doc["path"] = {"kind": "task_line", "q_start": [0.2, 0.4, 0.8], "displacement": [0.0, 0.0, 0.08],
                   "orientation": "free"}
    p = prepare(parse_experiment(tmp_path / "cfg.toml", doc), build_scalers=False)
    assert p.path.frame == "tool" and p.path.max_task_error() < 1e-4


def test_own_urdf_overrides_and_velocity_table(tmp_path, arm3):
    doc = _arm3_doc(velocity={"elbow": 1.5}, tau_max=[30.0, 30.0, 10.0])
    robot = prepare(parse_experiment(tmp_path / "cfg.toml", doc), build_scalers=False).robot
    np.testing.assert_array_equal(robot.limits.qdot_max, [2, 2, 1.5])
    np.testing.assert_array_equal(robot.limits.tau_max, [30, 30, 10])
    np.testing.assert_array_equal(robot.mj_model.jnt_actfrcrange[:, 1], [30, 30, 10])


def test_config_hash_covers_the_urdf(tmp_path, arm3):
    e = parse_experiment(tmp_path / "cfg.toml", _arm3_doc())
    before = config_hash(e)
    arm3.write_text(ARM3_URDF.replace('<mass value="1.0"/>', '<mass value="1.1"/>'))
    assert config_hash(e) != before
    assert len(config_hash(_short("ur5"))) == 16


# ------------------------------------------------------------------ errors name the key


@pytest.mark.parametrize("robot, key, words", [
    ({"model": "example-robot-data:nope"}, "robot.model", "names neither an alias"),
    ({"model": "example-robot-data:../../etc/passwd.urdf"}, "robot.model", "relative to the package's robots/"),
    ({"model": "example-robot-data:"}, "robot.model", "after 'example-robot-data:' comes an alias"),
    ({"model": "z1"}, "robot.model", "example-robot-data's z1 is example-robot-data:z1"),
    ({"model": "missing.urdf"}, "robot.model", "not found"),
    ({"model": "cartesian_planar"}, "robot.fixed_joints", "applies to URDF models only"),
    ({"fixed_joints": "jaw_joint"}, "robot.fixed_joints", "list of distinct joint names"),
    ({"fixed_joints": ["jaw_joint", "jaw_joint"]}, "robot.fixed_joints", "list of distinct joint names"),
    ({"effort": {"elbow": -1.0}}, "robot.effort", "numbers in (0, 1e+12]"),
    ({"tool_frame": ""}, "robot.tool_frame", "non-empty string"),
])
def test_bad_robot_keys_are_config_errors(tmp_path, arm3, robot, key, words):
    err = _config_error(tmp_path, _arm3_doc(**robot))
    assert err.key == key and words in err.message, str(err)


@pytest.mark.parametrize("robot, error, key, words", [
    ({"model": "example-robot-data:ur_description/urdf/nope.urdf"}, ModelError, "robot.model", "no file"),
    ({"fixed_joints": ["wrist"]}, ConfigError, "robot.fixed_joints", "no joint 'wrist'"),
    ({"tool_frame": "hand"}, ConfigError, "robot.tool_frame", "no link 'hand'"),
    ({"effort": {"knee": 3.0}}, ConfigError, "robot.effort", "no moving joint 'knee'"),
    ({"effort": {"shoulder_yaw": 3.0}}, ConfigError, "robot.effort", "elbow (effort 0.0)"),
    ({"fixed_joints": []}, ConfigError, "robot.fixed_joints", "'jaw_joint' is 'floating'"),
])
def test_bad_references_and_urdf_keys_are_errors_at_prepare(tmp_path, arm3, robot, error, key, words):
    if robot.get("fixed_joints") == []:  # a joint type atls cannot have, not welded
        arm3.write_text(ARM3_URDF.replace('type="prismatic"', 'type="floating"'))
    err = _config_error(tmp_path, _arm3_doc(**robot), at_prepare=True)
    assert type(err) is error and err.key == key and words in err.message, str(err)


def test_unreadable_urdf_is_a_model_error(tmp_path, arm3):
    arm3.write_text("<robot name='x'><link name='a'></robot>")
    err = _config_error(tmp_path, _arm3_doc(), at_prepare=True)
    assert isinstance(err, ModelError) and err.key == "robot.model" and "not valid XML" in err.message


# ------------------------------------------------------------------ torque motors


def _motor_model(actuator: str, extra: str = "") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""
<mujoco>
  <worldbody>
    <body name="b"><joint name="j" axis="0 1 0"/><geom size=".1" mass="1"/><site name="s"/></body>
  </worldbody>
  {extra}
  <actuator>{actuator}</actuator>
</mujoco>""")


def test_plain_motors_pass():
    check_torque_motors(_motor_model('<motor joint="j" ctrlrange="-1 1"/>'))
    check_torque_motors(_motor_model('<motor joint="j" gear="2"/>'))  # the plant divides by the gear


@pytest.mark.parametrize("actuator, words", [
    ('<position name="p" joint="j" kp="100"/>', "'p': position servo (bias affine: kp 100)"),
    ('<velocity name="v" joint="j" kv="3"/>', "'v': velocity servo"),
    ('<intvelocity name="iv" joint="j" kp="10" actrange="-1 1"/>', "'iv': integrated-velocity servo"),
    ('<general name="g" joint="j" gainprm="2"/>', "'g': gain 2, not 1"),
    ('<general name="f" joint="j" dyntype="filter" dynprm="0.1"/>', "'f': activation dynamics filter"),
    ('<motor name="s" site="s" gear="0 0 0 0 1 0"/>', "'s': transmission site"),
    ('<motor name="d" joint="j" damping="1"/>', "'d': actuator damping"),
    ('<motor name="m" tendon="t"/>', "'m': transmission tendon"),
    ('<motor name="a" joint="j"/><motor name="b" joint="j"/>', "joint 'j' has 2 motors"),
])
def test_actuators_that_are_not_torque_motors_are_refused(actuator, words):
    tendon = '<tendon><fixed name="t"><joint joint="j" coef="1"/></fixed></tendon>' if "tendon" in actuator else ""
    with pytest.raises(ActuatorError) as info:
        check_torque_motors(_motor_model(actuator, tendon))
    assert words in str(info.value) and "\n" not in str(info.value)


def test_published_style_servo_model_is_refused_naming_the_actuator(tmp_path):
    doc = _arm3_doc(model=str(DATA / "servo_arm.xml"))
    for k in ("fixed_joints", "tool_frame", "effort"):
        del doc["robot"][k]
    doc["controller"] = {"kp": [100.0, 100.0], "kv": [10.0, 10.0]}
    doc["path"]["waypoints"] = [[0.0, 0.3], [0.5, 0.6]]
    err = _config_error(tmp_path, doc, at_prepare=True)
    assert isinstance(err, ModelError) and err.key == "robot.model"
    assert "'shoulder_servo': position servo (bias affine: kp 400, kv 20) (and 1 more)" in err.message
    assert "servo_arm.xml" in err.message


# ------------------------------------------------------------------ consistency


def test_a_wrong_inertia_or_a_missed_armature_is_a_mismatch():
    robot = prepare(_short("panda"), build_scalers=False).robot
    wrong = copy.deepcopy(robot.pin_model)
    i = wrong.inertias[4]
    wrong.inertias[4] = pin.Inertia(i.mass * (1 + 1e-6), i.lever, i.inertia)
    with pytest.raises(ModelMismatchError, match="disagree"):
        check_consistency(robot.mj_model, wrong)
    assert check_consistency(robot.mj_model, wrong, raise_error=False).rel > 1e-8
    armed = copy.deepcopy(robot.mj_model)
    armed.dof_armature[:] = 0.1
    with pytest.raises(ModelMismatchError, match="mass matrix"):
        check_consistency(armed, robot.pin_model)


def test_mjcf_that_pinocchio_reads_differently_is_a_model_error(tmp_path):
    """Pinocchio's MJCF reader ignores ``eulerseq``: the arm it builds is another one."""
    from conftest import ARM_XML

    assert load_robot(_write(tmp_path / "ok.xml", ARM_XML)).consistency.rel < 1e-12
    text = ARM_XML.replace('autolimits="true"/>', 'autolimits="true" eulerseq="XYZ"/>').replace(
        '<body name="l2" pos="0.4 0 0">', '<body name="l2" pos="0.4 0 0" euler="0.3 0.5 0.2">')
    doc = {"experiment": {"name": "x", "duration": 0.1},
           "robot": {"model": str(_write(tmp_path / "arm.xml", text))},
           "controller": {"kp": [100.0, 100.0], "kv": [10.0, 10.0]},
           "path": {"kind": "joint_spline", "waypoints": [[0.0, 0.3], [0.5, 0.6]]},
           "timelaw": {"kind": "trapezoidal", "end": 1.0, "velocity": 1.0, "accel": 5.0},
           "run": [{"name": "a", "scaler": "none"}]}
    err = _config_error(tmp_path, doc, at_prepare=True)
    assert isinstance(err, ModelError) and err.key == "robot.model" and "MuJoCo and Pinocchio disagree" in err.message


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_builtin_models_are_checked_too():
    for name in ("cartesian_planar", "planar_2r", "ur5", "panda"):
        c = load_robot(model_path(name)).consistency
        print(f"{name}: largest relative difference {c.rel:.2e}")
        assert c.rel < 1e-12


# ------------------------------------------------------------------ drawing


def test_visual_model_of_a_urdf_robot_has_its_meshes():
    robot = prepare(_short("ur5"), build_scalers=False).robot
    m = visual_model(SimpleNamespace(robot=robot))
    assert m.nmesh == 7 and m.nq == robot.mj_model.nq
    assert not np.any(m.geom_contype) and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool") >= 0
    d, dp = mujoco.MjData(m), mujoco.MjData(robot.mj_model)
    site = mujoco.mj_name2id(robot.mj_model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    for data, model in ((d, m), (dp, robot.mj_model)):
        data.qpos[:] = 0.4
        mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(d.site_xpos[site], dp.site_xpos[site], atol=1e-12)


def test_a_robot_without_decodable_meshes_is_drawn_as_links(tmp_path):
    robot = prepare(_short("kinova"), build_scalers=False).robot
    m = visual_model(SimpleNamespace(robot=robot))
    assert m.ngeom == 0  # Kinova's .dae meshes: MuJoCo has no decoder for them
    rec = rr.RecordingStream("atls-test-links", recording_id="links")
    rec.save(tmp_path / "links.rrd")
    log_robot_geometry(rec, "robot", m, body_entities(m))
    rec.flush()
    rec.disconnect()
    paths = {str(e) for e in RrdReader(tmp_path / "links.rrd").store().schema().entity_paths()}
    assert sum("link_to_" in p for p in paths) >= 5, sorted(paths)


def test_weld_and_joint_reading(arm3):
    text = urdf.weld(arm3, ["jaw_joint"])
    joints = urdf.read_joints(text)
    assert joints.names == ("shoulder_yaw", "shoulder_pitch", "elbow")
    np.testing.assert_array_equal(joints.effort, [40, 40, 0])
    np.testing.assert_array_equal(joints.damping, [0.1, 0.05, 0.02])
    assert "continuous" not in urdf.as_revolute(text)
    assert urdf.mesh_file("meshes/a.stl", arm3) == str(arm3.parent / "meshes" / "a.stl")
    assert urdf.mesh_file("package://example-robot-data/robots/x.stl", arm3) == str(
        robot_data.share_dir() / "example-robot-data" / "robots" / "x.stl")
