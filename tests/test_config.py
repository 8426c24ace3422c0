"""Config validation: every bad input stops with one message naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import re
import subprocess
import sys
import tomllib

import pytest

from atls.cli import main
from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment
from atls.experiment.prepare import prepare

REPO_ROOT = Path(__file__).resolve().parents[1]

PAPER = REPO_ROOT / "experiments" / "paper_cartesian.toml"
TEXT = PAPER.read_text()


def write(tmp_path, text: str, name: str = "bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_paper_config_loads():
    e = load_experiment(PAPER)
    assert e.name == "paper_cartesian"
    assert [r.name for r in e.runs] == ["no_filter", "filter", "filter_noise", "no_filter_noise"]
    assert e.kp == (200.0, 200.0) and e.kv == (60.0, 60.0)
    assert e.limits["tau_max"] == (15.0, 15.0)
    assert e.run("filter_noise").noise.q_pp == 0.02


CASES = [
    # (description, transform of the text, key expected in the message)
    ("unknown key", lambda t: t.replace("duration = 14.0", "duration = 14.0\ndurashun = 3"), "experiment.durashun"),
    ("unknown section", lambda t: t + "\n[controler]\nkp = [1]\n", "controler"),
    ("wrong type", lambda t: t.replace("duration = 14.0", 'duration = "long"'), "experiment.duration"),
    ("missing value", lambda t: t.replace("kv = [60.0, 60.0]", ""), "controller.kv"),
    ("negative torque bound", lambda t: t.replace("tau_max = [15.0, 15.0]", "tau_max = [15.0, -1.0]"), "robot.tau_max"),
    ("zero velocity bound", lambda t: t.replace("qdot_max = [0.65, 0.65]", "qdot_max = [0.0, 0.65]"), "robot.qdot_max"),
    ("wrong length", lambda t: t.replace("kp = [200.0, 200.0]", "kp = [200.0]"), "controller.kp"),
    ("nan in path", lambda t: t.replace("cos = [-0.4, 0.0]", "cos = [nan, 0.0]"), "path.cos"),
    ("inf path end", lambda t: t.replace("x_end = 6.283185307179586", "x_end = inf"), "path.x_end"),
    ("nan time scale", lambda t: t.replace("scale = 3.141592653589793", "scale = nan"), "timelaw.scale"),
    ("string for a number", lambda t: t.replace("x_start = 0.0", 'x_start = "zero"'), "path.x_start"),
    ("time-law going back", lambda t: t.replace("[0.3333333333333333, 0.3333333333333333]", "[0.3333333333333333, -0.3333333333333333]"), "timelaw"),
    ("far too long", lambda t: t.replace("duration = 14.0", "duration = 1e12"), "experiment.duration"),
    ("model missing", lambda t: t.replace('"cartesian_planar"', '"nowhere.xml"'), "robot.model"),
    ("unknown scaler", lambda t: t.replace('scaler = "atls"', 'scaler = "magic"', 1), "run[1].scaler"),
    ("unknown scaler option", lambda t: t.replace('scaler = "atls"\n', 'scaler = "atls"\noptions = { speed = 2.0 }\n', 1), "run[1].options.speed"),
    ("bad noise kind", lambda t: t.replace('kind = "uniform", q_pp', 'kind = "pink", q_pp', 1), "run[2].noise.kind"),
    ("negative noise", lambda t: t.replace("q_pp = 2e-2", "q_pp = -2e-2", 1), "run[2].noise.q_pp"),
    ("path end before start", lambda t: t.replace("x_end = 6.283185307179586", "x_end = -1.0"), "path"),
    ("unknown path kind", lambda t: t.replace('kind = "ellipse"', 'kind = "spiral"'), "path.kind"),
    ("timelaw not matching path", lambda t: t.replace("scale = 3.141592653589793", "scale = 3.0"), "timelaw"),
    ("timestep not dividing", lambda t: t.replace("timestep = 1e-4", "timestep = 3e-4"), "plant.timestep"),
    ("unknown integrator", lambda t: t.replace('integrator = "RK4"', 'integrator = "RK45"'), "plant.integrator"),
    ("duplicate run", lambda t: t.replace('name = "filter_noise"', 'name = "filter"'), "run[2].name"),
    ("no runs", lambda t: t.split("[[run]]")[0], "run"),
    ("not toml", lambda t: t + "\n[[[", ""),
    ("limit list too short", lambda t: t.replace("tau_max = [15.0, 15.0]", "tau_max = [15.0]"), "robot.tau_max"),
    ("velocity list too long", lambda t: t.replace("qdot_max = [0.65, 0.65]", "qdot_max = [0.65, 0.65, 1.0]"),
     "robot.qdot_max"),
    ("name with NUL", lambda t: t.replace('name = "paper_cartesian"', 'name = "paper\\u0000x"'), "experiment.name"),
    ("name of dots", lambda t: t.replace('name = "paper_cartesian"', 'name = "..."'), "experiment.name"),
    ("name tilde", lambda t: t.replace('name = "paper_cartesian"', 'name = "~"'), "experiment.name"),
    ("name trailing space", lambda t: t.replace('name = "paper_cartesian"', 'name = ".. "'), "experiment.name"),
    ("name with a slash look-alike", lambda t: t.replace('name = "paper_cartesian"', 'name = "a\u2215b"'),
     "experiment.name"),
    ("run name with a slash", lambda t: t.replace('name = "filter_noise"', 'name = "filter/noise"'), "run[2].name"),
    ("option out of range", lambda t: t.replace('scaler = "atls"\n', 'scaler = "atls"\noptions = { torque_margin = 1.5 }\n', 1),
     "run[1].options.torque_margin"),
]


@pytest.mark.parametrize("desc,transform,key", CASES, ids=[c[0] for c in CASES])
def test_invalid_config_names_file_and_key(tmp_path, capsys, desc, transform, key):
    p = write(tmp_path, transform(TEXT))
    with pytest.raises(ConfigError) as info:
        prepare(load_experiment(p))  # the text's checks, then those that need the model
    assert info.value.file == str(p)
    assert info.value.key == key, str(info.value)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(p) in err and key in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing ran, nothing written


def test_folder_or_empty_file_as_config(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    assert main(["run", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "empty.toml: experiment: missing section" in err and len(err.strip().splitlines()) == 1


def test_missing_config_file(tmp_path, capsys):
    rc = main(["run", str(tmp_path / "absent.toml")])
    assert rc == 2
    assert "absent.toml" in capsys.readouterr().err


def test_cli_exit_status_and_no_traceback_in_a_real_process(tmp_path):
    p = write(tmp_path, TEXT.replace("duration = 14.0", "duration = -1.0"))
    proc = subprocess.run([sys.executable, "-m", "atls.cli", "run", str(p)], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 2
    assert re.search(r"bad\.toml: experiment\.duration: must be > 0", proc.stderr), proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_bad_config_among_several_stops_before_any_run(tmp_path, capsys):
    good = PAPER
    bad = write(tmp_path, TEXT.replace("kp = [200.0, 200.0]", "kp = [200.0, true]"))
    rc = main(["run", str(good), str(bad), "--out", str(tmp_path / "out")])
    assert rc == 2
    assert not (tmp_path / "out").exists()


def test_examples_in_experiments_folder_all_load():
    from atls.bench.suite import is_suite_file, load_suite

    found = sorted((REPO_ROOT / "experiments").glob("*.toml"))
    assert len(found) >= 6
    suites = [p for p in found if is_suite_file(p)]
    assert {p.stem for p in suites} >= {"standard", "quick"}
    for p in found:  # `atls run experiments/*.toml` works (the suites are `atls bench`'s)
        if p in suites:
            load_suite(p)
        else:
            load_experiment(p)
    tomllib.loads((REPO_ROOT / "tests" / "expected.toml").read_text())


LIGHT_WRIST = """
<mujoco model="wrist3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-4" integrator="RK4" gravity="0 0 0"><flag contact="disable"/></option>
  <custom><numeric name="atls_velocity_limit" data="2.0 2.0 3.0"/></custom>
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <inertial pos="0.2 0 0" mass="3.0" diaginertia="0.05 0.05 0.05"/>
      <body name="l2" pos="0.4 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <inertial pos="0.15 0 0" mass="1.5" diaginertia="0.02 0.02 0.02"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" type="hinge" axis="0 0 1"/>
          <inertial pos="0 0 0" mass="0.01" diaginertia="0.0135 0.0135 0.0135"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" ctrlrange="-50 50"/><motor joint="j2" ctrlrange="-30 30"/><motor joint="j3" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
"""


def _wrist_config(tmp_path, kp: list[float], kv: list[float]) -> Path:
    (tmp_path / "wrist3.xml").write_text(LIGHT_WRIST)
    text = f"""
[experiment]
name = "wrist"
duration = 0.2
[robot]
model = "wrist3.xml"
[controller]
kp = {kp}
kv = {kv}
[path]
kind = "joint_spline"
waypoints = [[0.0, 0.0, 0.0], [0.5, -0.5, 1.0]]
[timelaw]
kind = "trapezoidal"
end = 1.0
velocity = 1.0
accel = 5.0
[[run]]
name = "filter"
scaler = "atls"
"""
    p = tmp_path / "wrist.toml"
    p.write_text(text)
    return p


def test_gains_that_make_the_sampled_loop_unstable_are_warned_about(tmp_path, capsys):
    """A light last link with kv = 20: H^-1 Kv T is large and the 1 kHz loop of (8) is unstable."""
    from atls.core.errors import GainWarning

    with pytest.warns(GainWarning, match=r"controller\.kp/controller\.kv: .* unstable .* joint j3"):
        p = prepare(load_experiment(_wrist_config(tmp_path, [400.0, 400.0, 400.0], [40.0, 40.0, 20.0])))
    assert p.warnings and "j3" in p.warnings[0]
    rc = main(["run", str(tmp_path / "wrist.toml"), "--out", str(tmp_path / "out"), "--no-figures", "--no-recording"])
    assert rc == 0  # a warning, not an error
    err = capsys.readouterr().err
    assert err.count("controller.kp/controller.kv") == 1 and "joint j3" in err and "Traceback" not in err
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", GainWarning)  # well-chosen gains: no gain warning at all
        good = prepare(load_experiment(_wrist_config(tmp_path, [400.0, 100.0, 20.0], [20.0, 5.0, 1.0])))
        assert [w for w in good.warnings if "controller.kp/controller.kv" in w] == []
