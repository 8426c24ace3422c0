"""Configs and models that used to run into nonsense or hide the cause (issue 19, defects 8 and 9).

Each case is reproduced with real files: small MJCF and URDF models written here, the
installed example-robot-data URDFs, the real MuJoCo and Pinocchio; through ``atls run``
(:func:`atls.cli.main`: the exit status and the one line it prints) or the Python function
that decides, where that is cheaper.  Nothing here simulates more than a fraction of a second.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from atls.sim import robot_data, urdf
from atls.bench.suite import parse_suite
from atls.cli import main
from atls.experiment.config import load_experiment, parse_experiment, read_toml
from atls.experiment.spec import ConfigWarning
from atls.core.errors import ConfigError, GainWarning, ModelError
from atls.sim.gains import advise, check_gains
from atls.core.paths import KINDS as PATH_KINDS
from atls.experiment.prepare import build_kind, load_experiment_robot, prepare
from atls.sim.robots import InverseDynamics, load_robot
from atls.core.timelaws import KINDS as TIMELAW_KINDS

REPO = Path(__file__).resolve().parents[1]
SPLINE = REPO / "experiments" / "planar_2r_spline.toml"


def _run(tmp_path: Path, cfg: Path, capsys) -> tuple[int, str]:
    """``atls run cfg`` in this process: its exit status and what it printed on stderr."""
    rc = main(["run", str(cfg), "--out", str(tmp_path / "out"), "--no-figures", "--no-recording"])
    return rc, capsys.readouterr().err


def _spline(tmp_path: Path, change) -> Path:
    """The 2R arm's spline experiment with ``change`` applied to its text."""
    p = tmp_path / "spline.toml"
    p.write_text(change(SPLINE.read_text()))
    return p


def _error(cfg: Path, *, at_prepare: bool = True) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        e = load_experiment(cfg)
        if at_prepare:
            prepare(e, build_scalers=False)
    return info.value


# --- defect 8: silent nonsense ---------------------------------------------------------


def test_a_duration_of_fewer_than_ten_samples_is_refused(tmp_path, capsys):
    cfg = _spline(tmp_path, lambda t: t.replace("duration = 3.0", "duration = 1e-6"))
    rc, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and "Traceback" not in err
    assert "spline.toml: experiment.duration: 1e-06 s is less than 10 samples" in err
    assert load_experiment(_spline(tmp_path, lambda t: t.replace("duration = 3.0", "duration = 0.01"))).n_samples == 11


def test_a_duration_that_ends_before_the_time_law_is_warned_of(tmp_path):
    short = _spline(tmp_path, lambda t: t.replace("duration = 3.0", "duration = 0.3"))
    with pytest.warns(ConfigWarning, match=r"experiment\.duration: 0\.3 s ends before the time-law does \(0\.7 s\)"):
        p = prepare(load_experiment(short), build_scalers=False)
    assert any("ends before the time-law" in w for w in p.warnings)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConfigWarning)  # 3 s covers the 0.7 s time-law: nothing to say
        prepare(load_experiment(SPLINE), build_scalers=False)


ONE_HINGE = """
<mujoco model="hinge1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="RK4" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <custom><numeric name="atls_velocity_limit" data="3.0"/></custom>
  <worldbody>
    <body name="link">
      <joint name="j" type="hinge" axis="0 0 1" range="-2 2"/>
      <inertial pos="0.1 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
  <actuator><motor joint="j" ctrlrange="-20 20"/></actuator>
</mujoco>
"""
"""One hinge about the vertical: no gravity torque, H = 0.01 + 1.0 * 0.1^2 = 0.02 kg m^2 everywhere."""

H_HINGE = 0.02


def _hinge_config(tmp_path: Path, kp: float, kv: float, *, timestep: float = 1e-4, duration: float = 0.5,
                  run: str = "") -> Path:
    (tmp_path / "hinge1.xml").write_text(ONE_HINGE.format(timestep=timestep))
    p = tmp_path / "hinge.toml"
    p.write_text(f"""
[experiment]
name = "hinge"
duration = {duration}
[robot]
model = "hinge1.xml"
[controller]
kp = [{kp}]
kv = [{kv}]
[path]
kind = "joint_spline"
waypoints = [[0.0], [0.5]]
[timelaw]
kind = "trapezoidal"
end = 1.0
velocity = 4.0
accel = 40.0
[[run]]
name = "plain"
scaler = "none"
{run}
""")
    return p


def test_a_timestep_that_makes_more_than_1e8_physics_steps_is_refused(tmp_path, capsys):
    plant = "sample_time = 1e-3\n[plant]\ntimestep = 1e-9\n"
    cfg = _spline(tmp_path, lambda t: t.replace("sample_time = 1e-3\n", plant))
    rc, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and "spline.toml: plant.timestep: 1e-09 s per physics step makes 3e+09 steps" in err
    assert "more than 1e+08 per run" in err
    # the model's own timestep is checked once the model is loaded
    err = _error(_hinge_config(tmp_path, 400.0, 20.0, timestep=1e-9, duration=0.2))
    assert err.key == "plant.timestep" and "2e+08 steps" in err.message


@pytest.mark.parametrize("noise, key", [
    ('{ q_pp = 1e6, qdot_pp = 0.01, seed = 1 }', "run[1].noise.q_pp"),  # 1e300: the magnitude cap, below
    ('{ q_pp = 0.001, qdot_pp = 1e6, seed = 1 }', "run[1].noise.qdot_pp"),
    ('{ q_pp = 4.5 }', "run[1].noise.q_pp"),  # more than the hinge's whole range of 4 rad
])
def test_noise_larger_than_the_robot_can_move_is_refused(tmp_path, noise, key):
    run = f'[[run]]\nname = "noisy"\nscaler = "none"\nnoise = {noise}\n'
    err = _error(_hinge_config(tmp_path, 400.0, 20.0, run=run))
    assert err.key == key and "peak to peak is more than the robot's whole joint" in err.message, str(err)


def test_noise_that_drops_most_samples_is_warned_of(tmp_path):
    run = '[[run]]\nname = "noisy"\nscaler = "none"\nnoise = { q_pp = 0.01, nan_rate = 0.9, seed = 1 }\n'
    with pytest.warns(ConfigWarning, match=r"run\[1\]\.noise\.nan_rate: 0\.9 of the samples are dropouts"):
        prepare(load_experiment(_hinge_config(tmp_path, 400.0, 20.0, run=run)), build_scalers=False)
    run = run.replace("0.9", "0.1")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConfigWarning)
        prepare(load_experiment(_hinge_config(tmp_path, 400.0, 20.0, run=run)), build_scalers=False)


@pytest.mark.parametrize("text, key", [
    ("mass_scale = 1e6", "run[1].mass_scale"),
    ("mass_scale = 1e-4", "run[1].mass_scale"),
    ("friction_scale = 1e6", "run[1].friction_scale"),
])
def test_model_mismatch_beyond_a_thousandfold_is_refused(tmp_path, capsys, text, key):
    cfg = _hinge_config(tmp_path, 400.0, 20.0, run=f'[[run]]\nname = "off"\nscaler = "none"\n{text}\n')
    rc, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and f"hinge.toml: {key}: must be in [" in err, err


def _advice(tmp_path: Path, kp: float, kv: float):
    """The gain check of the hinge, its advice and the warning prepare gives."""
    e = load_experiment(_hinge_config(tmp_path, kp, kv))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = prepare(e, build_scalers=False)
    gain = [str(w.message) for w in caught if issubclass(w.category, GainWarning)]
    dyn = InverseDynamics(p.robot)
    loop = check_gains(dyn, p.path, e.kp, e.kv, e.sample_time)
    return loop, (advise(dyn, p.path, e.kp, e.kv, e.sample_time, loop) if gain else []), gain, (dyn, p.path, e)


def _worse(a, b) -> bool:
    """Whether loop check ``a`` is worse than ``b`` (unstable beats badly damped)."""
    return (a.unstable, a.radius if a.unstable else -a.damping) > (b.unstable, b.radius if b.unstable else -b.damping)


@pytest.mark.parametrize("kp, kv, gain, way, words", [
    (400.0, 0.05, "kv", "raise", "kv is too low"),       # kv < kp T / 2 = 0.2: a growing slow oscillation
    (400.0, 0.3, "kv", "raise", "kv is too low"),        # stable, damping ratio about 0.05
    (400.0, 60.0, "kv", "lower", "inertia is too small"),  # kv > 2 H / T = 40: a pole beyond -1
    (1.2e5, 20.0, "kp", "lower", "kp is too high"),      # kp > 4 H / T^2 = 8e4: no kv is stable
])
def test_the_gain_advice_is_what_moves_the_sampled_loops_poles_inwards(tmp_path, kp, kv, gain, way, words):
    """For one hinge the sampled loop (8) is stable exactly for kp T / 2 < kv < 2 H / T (and
    kp < 4 H / T^2); the advice must name the change that helps, checked on the eigenvalues."""
    loop, advice, warned, (dyn, path, e) = _advice(tmp_path, kp, kv)
    assert loop.unstable or loop.badly_damped
    assert len(warned) == 1 and words in warned[0] and f"{way} its controller.{gain}" in warned[0], warned
    assert advice[0].joint == 0 and getattr(advice[0], gain) == way and getattr(advice[0], f"{gain}_fixes")
    gains = {"kp": kp, "kv": kv}
    for w, f in (("raise", 2.0), ("lower", 0.5)):
        changed = dict(gains, **{gain: gains[gain] * f})
        after = check_gains(dyn, path, [changed["kp"]], [changed["kv"]], e.sample_time)
        assert _worse(loop, after) == (w == way), (w, loop, after)  # the advised way helps, the other does not
    # and far enough that way the loop is good (the scalar bounds say so too)
    good = {"kv": {"raise": 5.0, "lower": 20.0}, "kp": {"lower": 400.0}}[gain][way]
    fixed = dict(gains, **{gain: good})
    after = check_gains(dyn, path, [fixed["kp"]], [fixed["kv"]], e.sample_time)
    assert not (after.unstable or after.badly_damped)
    assert fixed["kp"] * e.sample_time / 2 < fixed["kv"] < 2 * H_HINGE / e.sample_time


def test_a_low_kp_is_slow_but_never_unstable(tmp_path):
    loop, advice, warned, _ = _advice(tmp_path, 1e-6, 10.0)
    assert not (loop.unstable or loop.badly_damped) and warned == [] and advice == []


def test_kv_of_1e_12_on_the_2r_arm_is_told_to_raise_kv(tmp_path):
    cfg = _spline(tmp_path, lambda t: t.replace("kv = [80.0, 20.0]", "kv = [1e-12, 1e-12]"))
    with pytest.warns(GainWarning) as caught:
        prepare(load_experiment(cfg), build_scalers=False)
    text = " ".join(str(w.message) for w in caught if issubclass(w.category, GainWarning))
    assert "raising its controller.kv" in text or "raise its controller.kv" in text
    assert "lower its controller.kv" not in text and "lowering its controller.kv" not in text


def test_a_suite_whose_seeds_nothing_uses_is_warned_of():
    doc = {"suite": {"name": "quiet", "experiments": ["planar_2r_too_fast"], "scalers": ["none"], "seeds": 5}}
    with pytest.warns(ConfigWarning, match=r"suite\.seeds: no experiment of suite 'quiet' has a noisy run"):
        parse_suite(Path("quiet.toml"), doc)
    doc["suite"]["experiments"] = ["planar_2r_spline"]  # its filter_noise run uses the seeds
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConfigWarning)
        assert parse_suite(Path("noisy.toml"), doc).seeds == (1, 2, 3, 4, 5)


# --- defect 9: error messages that hide the cause ------------------------------------------

ZERO_MASS_URDF = """<robot name="zero">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0 0"/><mass value="0"/>
    <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
</robot>
"""


@pytest.mark.parametrize("kind", ["urdf", "mjcf"])
def test_a_zero_mass_model_names_mujocos_reason_and_the_body(tmp_path, capsys, kind):
    if kind == "urdf":
        (tmp_path / "zero.urdf").write_text(ZERO_MASS_URDF)
    else:
        text = ONE_HINGE.format(timestep=1e-4).replace('name="link"', 'name="l1"')
        (tmp_path / "zero.xml").write_text(text.replace('mass="1.0" diaginertia="0.01 0.01 0.01"',
                                                        'mass="0" diaginertia="0 0 0"'))
    cfg = _hinge_config(tmp_path, 400.0, 20.0)
    cfg.write_text(cfg.read_text().replace("hinge1.xml", f"zero.{'urdf' if kind == 'urdf' else 'xml'}"))
    rc, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and "robot.model: cannot load" in err, err
    assert "mass and inertia of moving bodies must be larger than mjMINVAL (body 'l1'" in err
    assert "static bodies" not in err and "needs a mass and an inertia > 0" in err
    assert len(err.strip().splitlines()) == 1


MIMIC_URDF = """<robot name="hand">
  <link name="base"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  {links}
  <joint name="palm" type="revolute"><parent link="base"/><child link="l0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <joint name="f1" type="revolute"><parent link="l0"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/><mimic joint="palm"/></joint>
  <joint name="f2" type="prismatic"><parent link="l0"/><child link="l2"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="10" velocity="2"/><mimic joint="palm" multiplier="-1"/></joint>
  <joint name="f3" type="revolute"><parent link="l0"/><child link="l3"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="2"/><mimic joint="f1"/></joint>
  <joint name="pad" type="fixed"><parent link="l0"/><child link="l4"/><mimic joint="palm"/></joint>
</robot>
"""


def _mimic_urdf(tmp_path: Path) -> Path:
    link = '<link name="l{i}"><inertial><mass value="0.1"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ' \
           'ixz="0" iyz="0"/></inertial></link>'
    p = tmp_path / "hand.urdf"
    p.write_text(MIMIC_URDF.format(links="\n  ".join(link.format(i=i) for i in range(5))))
    return p


def test_every_mimic_joint_comes_in_one_message_and_fixed_ones_are_not_listed(tmp_path):
    path = _mimic_urdf(tmp_path)
    with pytest.raises(urdf.UrdfError) as info:
        urdf.weld(path)
    msg = info.value.message
    assert info.value.key == "fixed_joints"
    assert "'f1' mimics 'palm'; 'f2' mimics 'palm'; 'f3' mimics 'f1'" in msg
    assert "fixed_joints = ['f1', 'f2', 'f3']" in msg and "'pad'" not in msg
    assert urdf.read_joints(urdf.weld(path, ["f1", "f2", "f3"])).names == ("palm",)  # one more try suffices
    with pytest.raises(urdf.UrdfError) as info:  # welding part of them: the rest, and the whole list to give
        urdf.weld(path, ["f1"])
    assert "'f2' mimics 'palm'; 'f3' mimics 'f1'" in info.value.message
    assert "fixed_joints = ['f1', 'f2', 'f3']" in info.value.message


def test_the_talos_arms_fixed_gripper_joints_that_mimic_are_no_error():
    """example-robot-data's Talos arm: six gripper joints are ``fixed`` and carry a <mimic>."""
    path = robot_data.resolve("example-robot-data:talos_data/robots/talos_left_arm.urdf")[0]
    root = urdf.parse(path)
    fixed_mimics = [j.get("name") for j in root.findall("joint") if j.find("mimic") is not None]
    assert len(fixed_mimics) == 6 and all(j.get("type") == "fixed" for j in root.findall("joint")
                                          if j.get("name") in fixed_mimics)
    joints = urdf.read_joints(urdf.weld(path))
    assert joints.names[-1] == "gripper_left_joint" and not set(fixed_mimics) & set(joints.names)
    with pytest.raises(urdf.UrdfError) as info:  # Panda's moving finger mimic is still refused, in one go
        urdf.weld(robot_data.resolve("example-robot-data:panda")[0], ["panda_finger_joint1"])
    assert "'panda_finger_joint2' mimics 'panda_finger_joint1'" in info.value.message


ARM_URDF = """<robot name="arm1">
  <link name="base"/>
  <link name="upper"><inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="{effort}" velocity="2"/></joint>
</robot>
"""
"""One link held against gravity (axis y, centre of mass 0.2 m out): 3.92 N m at the horizontal."""


def _arm_doc(tmp_path: Path, urdf_effort: float, **robot) -> dict:
    (tmp_path / "arm1.urdf").write_text(ARM_URDF.format(effort=urdf_effort))
    return {"experiment": {"name": "arm", "duration": 2.0},
            "robot": {"model": "arm1.urdf", **robot},
            "controller": {"kp": [400.0], "kv": [40.0]},
            "path": {"kind": "joint_spline", "waypoints": [[0.0], [0.3]]},
            "timelaw": {"kind": "trapezoidal", "end": 1.0, "velocity": 1.0, "accel": 5.0},
            "run": [{"name": "plain", "scaler": "none"}]}


def test_an_effort_list_is_told_what_a_table_looks_like(tmp_path):
    with pytest.raises(ConfigError) as info:
        parse_experiment(tmp_path / "arm.toml", _arm_doc(tmp_path, 10.0, effort=[10.0]))
    assert info.value.key == "robot.effort"
    hint = "like effort = { joint1 = 10.0, joint2 = 5.0 } (by joint name, not a list in joint order)"
    assert hint in info.value.message


def test_a_urdf_arm_that_cannot_hold_itself_names_effort(tmp_path):
    with pytest.raises(ConfigError) as info:
        prepare(parse_experiment(tmp_path / "arm.toml", _arm_doc(tmp_path, 1.0)), build_scalers=False)
    assert info.value.key == "robot.effort" and "cannot hold itself" in info.value.message
    assert "effort = { shoulder = " in info.value.message
    with pytest.raises(ConfigError) as info:  # where the config sets tau_max, that is the key
        prepare(parse_experiment(tmp_path / "arm.toml", _arm_doc(tmp_path, 10.0, tau_max=[1.0])),
                build_scalers=False)
    assert info.value.key == "robot.tau_max"
    prepare(parse_experiment(tmp_path / "arm.toml", _arm_doc(tmp_path, 10.0)), build_scalers=False)


def test_equal_position_bounds_load_without_mujocos_printed_warning(tmp_path, capfd, monkeypatch):
    """example-robot-data's double pendulum gives ``lower="0" upper="0"``: MuJoCo used to print
    ``WARNING: joint ... has equal lower and upper limits`` at every parse (three per run)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo also appends its warnings to ./MUJOCO_LOG.TXT
    path = robot_data.robots_dir() / "double_pendulum_description/urdf/double_pendulum.urdf"
    assert urdf.equal_limits(urdf.parse(path)) == ["joint1", "joint2"]
    robot = load_robot(path, effort=5.0, velocity=2.0)
    from atls.sim.urdf_robot import visual_model

    visual_model(path)  # the recording's model parses the URDF again
    out, err = capfd.readouterr()
    assert "equal lower and upper" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert any("joint1, joint2" in n for n in robot.notes)
    assert not robot.mj_model.jnt_limited.any()
    assert np.isinf(robot.pin_model.lowerPositionLimit).all() and np.isinf(robot.pin_model.upperPositionLimit).all()


def test_a_model_error_is_still_a_model_error(tmp_path):
    """The reason text changes, not the kind of error: a zero-mass model is a ModelError on robot.model."""
    (tmp_path / "zero.urdf").write_text(ZERO_MASS_URDF)
    doc = read_toml(_hinge_config(tmp_path, 400.0, 20.0))
    doc["robot"]["model"] = "zero.urdf"
    with pytest.raises(ModelError) as info:
        prepare(parse_experiment(tmp_path / "hinge.toml", doc), build_scalers=False)
    assert info.value.key == "robot.model"


# --- bad values of every config key (the adversarial harness, benchmarks/adversary.py) ----------


def _changed(name: str, steps: tuple, value) -> dict:
    """The TOML document of the built-in experiment ``name`` with the value at ``steps`` (keys and
    list indices: ``("run", 2, "noise", "q_pp")``) replaced by ``value``."""
    doc = read_toml(REPO / "experiments" / f"{name}.toml")
    node = doc
    for step in steps[:-1]:
        node = node[step]
    node[steps[-1]] = value
    return doc


def _parse_error(name: str, steps: tuple, value) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_experiment(REPO / "experiments" / f"{name}.toml", _changed(name, steps, value))
    return info.value


@pytest.mark.parametrize("name, steps, value, key", [
    ("planar_2r_spline", ("robot", "tau_max"), [1e300, 1e300], "robot.tau_max"),
    ("planar_2r_spline", ("robot", "qdot_max"), [2.0, 1e300], "robot.qdot_max"),
    ("planar_2r_spline", ("controller", "kp"), [1e300, 100.0], "controller.kp"),
    ("planar_2r_spline", ("controller", "kv"), [80.0, 1e300], "controller.kv"),
    ("planar_2r_spline", ("path", "waypoints"), [[1e300, 0.0], [0.0, 1.0]], "path.waypoints"),
    ("planar_2r_spline", ("timelaw", "velocity"), 1e300, "timelaw.velocity"),
    ("planar_2r_spline", ("timelaw", "accel"), -1e300, "timelaw.accel"),
    ("planar_2r_spline", ("run", 2, "noise", "q_pp"), 1e300, "run[2].noise.q_pp"),
    ("planar_2r_spline", ("run", 2, "noise", "qdot_pp"), 1e300, "run[2].noise.qdot_pp"),
    ("cartesian_too_fast", ("path", "center"), [1e300, 0.0], "path.center"),
    ("cartesian_too_fast", ("timelaw", "time_scale"), 1e300, "timelaw.time_scale"),
    ("cartesian_too_fast", ("timelaw", "coefficients"), [[1e300], [0.0], [0.0]], "timelaw.coefficients"),
    ("ur5_ellipse", ("path", "a"), [1e13, 0.0, 0.0], "path.a"),
])
def test_a_number_beyond_the_magnitude_cap_is_refused_naming_the_key(name, steps, value, key):
    err = _parse_error(name, steps, value)
    assert err.key == key and "at most 1e+12 in magnitude" in err.message, str(err)


def test_the_magnitude_cap_itself_is_accepted_and_huge_gains_are_an_unstable_loop():
    """1e12 is allowed (the rule is a cap, not a range); gains that large run into the gain check,
    which reports the loop unstable (a GainWarning), not a numpy error."""
    doc = _changed("planar_2r_spline", ("controller", "kp"), [1e12, 1e12])
    doc["robot"]["tau_max"] = [1e12, 1e12]
    e = parse_experiment(SPLINE, doc)
    assert e.kp == (1e12, 1e12) and e.limits["tau_max"] == (1e12, 1e12)
    with pytest.warns(GainWarning, match=r"controller\.kp/controller\.kv: .* is unstable"):
        prepare(e, build_scalers=False)


def test_gains_that_overflow_the_sampled_loop_make_an_infinite_mode(tmp_path):
    """kp = 1e308 at T = 10 s overflows the loop's matrix: one mode of infinite radius on the joint
    that overflows, and advice computed without an error (this was numpy's LinAlgError)."""
    e = load_experiment(SPLINE)
    robot = load_experiment_robot(e)
    from atls.core.paths import JointSpline

    path = JointSpline(e.path.params["waypoints"])
    dynamics = InverseDynamics(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow RuntimeWarning either
        loop = check_gains(dynamics, path, [400.0, 1e308], [80.0, 20.0], 10.0)
        assert loop.unstable and loop.radius == float("inf") and loop.joint == 1
        assert advise(dynamics, path, [400.0, 1e308], [80.0, 20.0], 10.0, loop)[0].joint == 1
        finite = check_gains(dynamics, path, [1e300, 1e300], [1e300, 1e300], 1e-3)  # huge, finite
        assert finite.unstable and advise(dynamics, path, [1e300] * 2, [1e300] * 2, 1e-3, finite)


@pytest.mark.parametrize("name, steps, value, key, words", [
    ("cartesian_too_fast", ("path", "center"), "x", "path.center", "must be a non-empty list of finite numbers"),
    ("cartesian_too_fast", ("path", "cos"), [[0.1], [0.2]], "path.cos", "must be a non-empty list of finite numbers"),
    ("cartesian_too_fast", ("timelaw", "breaks"), [0.0, "2"], "timelaw.breaks", "list of finite numbers"),
    ("planar_2r_spline", ("timelaw", "accel"), "10", "timelaw.accel", "must be a finite number, got '10'"),
    ("planar_2r_spline", ("timelaw", "end"), [1.0], "timelaw.end", "must be a finite number, got [1.0]"),
    ("planar_2r_spline", ("path", "waypoints"), "x", "path.waypoints", "non-empty lists of finite numbers"),
    ("planar_2r_spline", ("path", "bc"), 5, "path.bc", "must be a string"),
    ("ur5_ellipse", ("path", "q_start"), "x", "path.q_start", "must be a non-empty list of finite numbers"),
])
def test_a_path_or_time_law_parameter_of_the_wrong_type_names_its_key(name, steps, value, key, words):
    err = _parse_error(name, steps, value)
    assert err.key == key and words in err.message, str(err)


@pytest.mark.parametrize("name, steps, value, key, words", [
    ("planar_2r_spline", ("path", "waypoints"), [[0.0, 1.0], [0.0, 1.0, 2.0]], "path.waypoints",
     "waypoint 1 has 3 joints, waypoint 0 has 2"),
    ("planar_2r_spline", ("path", "bc"), "periodic", "path.bc", "must be 'clamped', 'natural' or 'not-a-knot'"),
    ("planar_2r_spline", ("path", "x_end"), -1.0, "path", "x_end (-1.0) must be greater than x_start (0.0)"),
    ("planar_2r_spline", ("timelaw", "end"), -1.0, "timelaw", "end (-1.0) must be greater than start (0.0)"),
    ("planar_2r_spline", ("timelaw", "accel"), 0.0, "timelaw.accel", "must be > 0"),
    ("cartesian_too_fast", ("path", "cos"), [0.1, 0.2, 0.3], "path.cos", "has 3 entries, center 2, sin 2"),
    ("cartesian_too_fast", ("timelaw", "breaks"), [0.0, 2.0, 6.0], "timelaw.breaks", "one entry more than"),
    ("cartesian_too_fast", ("timelaw", "breaks"), [0.0, 2.0, 2.0, 8.0], "timelaw.breaks", "strictly increasing"),
])
def test_a_constructors_complaint_about_one_parameter_names_its_key(name, steps, value, key, words):
    """What only the constructor can tell (the shape of waypoints, lengths that must agree) is a
    ConfigError on ``path.<param>`` / ``timelaw.<param>``, not on the section; a relation of two keys
    (``x_end > x_start``) is the section's, naming both."""
    e = parse_experiment(REPO / "experiments" / f"{name}.toml", _changed(name, steps, value))
    section = steps[0]
    registry = PATH_KINDS if section == "path" else TIMELAW_KINDS
    with pytest.raises(ConfigError) as info:
        build_kind(e.source, section, registry, getattr(e, section))
    assert info.value.key == key and words in info.value.message, str(info.value)


def test_a_time_law_that_goes_back_names_the_parameters_that_set_r():
    """Ragged coefficients that make r jump down at a break: the error names timelaw.coefficients."""
    doc = _changed("cartesian_too_fast", ("timelaw", "coefficients"), [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0],
                                                                         [5 / 3, 1 / 6]])
    with pytest.raises(ConfigError) as info:
        prepare(parse_experiment(REPO / "experiments" / "cartesian_too_fast.toml", doc), build_scalers=False)
    assert info.value.key == "timelaw" and "r goes back" in info.value.message
    assert "(r is set by timelaw.coefficients and timelaw.scale)" in info.value.message


def test_a_task_path_out_of_the_arms_reach_names_its_offsets():
    """ur5's ellipse 5 m wide: the inverse kinematics fails, and the error says where and which keys."""
    doc = _changed("ur5_ellipse", ("path", "a"), [5.0, 0.0, 0.0])
    with pytest.raises(ConfigError) as info:
        prepare(parse_experiment(REPO / "experiments" / "ur5_ellipse.toml", doc), build_scalers=False)
    msg = info.value.message
    assert info.value.key == "path" and "inverse kinematics did not converge" in msg
    assert "m from the start pose: a, b or q_start may put the target out of the arm's reach (or move it too far " \
           "between two samples)" in msg, msg


def test_a_huge_time_law_value_through_the_cli_is_exit_2_naming_the_key(tmp_path, capsys):
    cfg = _spline(tmp_path, lambda t: t.replace("velocity = 2.0", "velocity = 1e300"))
    rc, err = _run(tmp_path, cfg, capsys)
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "spline.toml: timelaw.velocity: must be at most 1e+12 in magnitude" in err


@pytest.mark.parametrize("overrides, key, words", [
    ('{ "experiment.duration" = -1.0 }', "suite.overrides.experiment.duration", "must be > 0, got -1.0"),
    ('{ "experiment.nosuch" = 1 }', "suite.overrides.experiment.nosuch", "unknown key"),
    ('{ "run[2].noise" = { q_pp = "x" } }', "suite.overrides.run[2].noise", "run[2].noise.q_pp: must be a finite"),
    ('{ "experiment.duration" = 2.0, "robot.tau_max" = [1e300, 1.0] }', "suite.overrides.robot.tau_max",
     "at most 1e+12 in magnitude"),
])
def test_a_bad_suite_override_names_the_suite_file_and_the_override(tmp_path, overrides, key, words):
    suite = tmp_path / "mysuite.toml"
    suite.write_text(f'[suite]\nname = "mine"\nexperiments = ["planar_2r_spline"]\nscalers = ["none"]\nseeds = 1\n'
                     f"overrides = {overrides}\n")
    with pytest.raises(ConfigError) as info:
        parse_suite(suite, read_toml(suite))
    err = info.value
    assert err.file == str(suite) and err.key == key, str(err)
    assert "applied to suite.experiments[0] (planar_2r_spline, " in err.message and words in err.message, str(err)
