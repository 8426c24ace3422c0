"""Serial arms (planar 2R with gravity, UR5, Panda): `atls run` on each arm experiment,
checked against tests/expected.toml; what real arms bring (infinite velocity
bound, infeasible acceleration range, an arm that cannot hold itself)."""

from __future__ import annotations

from pathlib import Path

import json
import tomllib

import pytest

from atls.cli import main
from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment
from atls.experiment.prepare import prepare
from rerun.chunk import RrdReader

REPO_ROOT = Path(__file__).resolve().parents[1]

EXPECTED = tomllib.loads((REPO_ROOT / "tests" / "expected.toml").read_text())
TOL = EXPECTED["tolerances"]
ARMS = ["planar_2r_spline", "ur5_ellipse", "panda_spline"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def arm_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("arms")
    cfgs = [str(REPO_ROOT / "experiments" / f"{a}.toml") for a in ARMS]
    assert main(["run", *cfgs, "--out", str(out), "--no-figures"]) == 0
    return out, {a: {r["name"]: r for r in json.loads((out / a / "summary.json").read_text())["runs"]}
                 for a in ARMS}


@pytest.mark.parametrize("arm", ARMS)
def test_filter_beats_baseline_tenfold_and_holds_torque_bounds(arm_runs, arm):
    _, runs = arm_runs
    none, filt, noisy = runs[arm]["no_filter"], runs[arm]["filter"], runs[arm]["filter_noise"]
    print(f"{arm}: e_max without filter {none['e_max']:.4g}, with {filt['e_max']:.4g}, "
          f"with noise {noisy['e_max']:.4g} (measured {noisy['e_max_measured']:.4g})")
    assert filt["e_max"] * 10 <= none["e_max"]
    assert none["torque_excess"] > 0 or none["velocity_saturation_s"] > 0  # the time-law is too demanding
    for r in (filt, noisy):
        assert r["torque_excess"] <= EXPECTED[arm][r["name"]]["torque_excess_max"]
        assert r["torque_saturation_s"] == 0.0
        assert r["accel_bound_violation"] <= 1e-12
        assert r["infeasible_s"] == 0.0
        assert r["finite"]


@pytest.mark.parametrize("arm", ARMS)
@pytest.mark.parametrize("run", ["no_filter", "filter", "filter_noise"])
def test_figures_match_expected(arm_runs, arm, run):
    _, runs = arm_runs
    got, exp = runs[arm][run], EXPECTED[arm][run]
    assert got["e_max"] == pytest.approx(exp["e_max"], rel=TOL["e_max_rtol"])
    if "e_max_measured" in exp:
        assert got["e_max_measured"] == pytest.approx(exp["e_max_measured"], rel=TOL["e_max_rtol"])
    assert got["t_complete"] == pytest.approx(exp["t_complete"], abs=TOL["t_complete_atol"])
    assert got["torque_saturation_s"] == pytest.approx(exp["torque_saturation_s"], abs=TOL["saturation_atol"])
    if "velocity_saturation_s" in exp:
        assert got["velocity_saturation_s"] == pytest.approx(exp["velocity_saturation_s"], abs=TOL["saturation_atol"])


def test_clamped_spline_reports_infinite_velocity_bound(arm_runs):
    """Where every Gamma'_i = 0 (the clamped ends of a spline) xdot_max = inf: the filter
    runs with no velocity bound there, and summary.json says for how long."""
    _, runs = arm_runs
    r = runs["planar_2r_spline"]["filter"]
    assert r["velocity_bound_inf_s"] > 0
    assert r["finite"] and r["t_complete"] is not None


def test_recording_draws_the_arm_and_the_tool_paths(arm_runs):
    out, _ = arm_runs
    entities = {str(e) for e in RrdReader(out / "ur5_ellipse" / "ur5_ellipse.rrd").store().schema().entity_paths()}
    assert "/runs/filter/robot/ee_reference" in entities
    assert "/runs/filter/robot/ee_actual" in entities
    meshes = set()
    for chunk in RrdReader(out / "ur5_ellipse" / "ur5_ellipse.rrd").stream():
        if str(chunk.entity_path).startswith("/runs/filter/robot/") and any(
                "vertex_positions" in name for name in chunk.to_record_batch().schema.names):
            meshes.add(str(chunk.entity_path))
    assert len(meshes) >= 6, f"the UR5's meshes are drawn: {sorted(meshes)}"


def test_infeasible_acceleration_range_is_reported(tmp_path):
    """The too-fast arm case meets U_max < U_min: when, for how long, which fallback."""
    cfg = REPO_ROOT / "experiments" / "planar_2r_too_fast.toml"
    assert main(["run", str(cfg), "--out", str(tmp_path), "--no-figures", "--no-recording"]) == 0
    runs = {r["name"]: r for r in json.loads((tmp_path / "planar_2r_too_fast" / "summary.json").read_text())["runs"]}
    a = runs["atls"]
    assert a["infeasible_s"] > 0
    assert a["first_infeasible_t"] is not None and a["longest_infeasible_s"] > 0
    assert a["infeasible_fallback"] == "midpoint"
    assert a["finite"]


def test_arm_that_cannot_hold_itself_is_a_config_error(tmp_path):
    text = (REPO_ROOT / "experiments" / "planar_2r_spline.toml").read_text()
    text = text.replace('model = "planar_2r"', 'model = "planar_2r"\ntau_max = [30.0, 25.0]')
    p = tmp_path / "weak.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        prepare(load_experiment(p))
    assert info.value.key == "robot.tau_max"
    assert "cannot hold itself" in info.value.message and "q1" in info.value.message


def test_model_without_limits_needs_them_in_the_config(tmp_path):
    xml = (REPO_ROOT / "models" / "planar_2r.xml").read_text()
    xml = xml.replace('<numeric name="atls_velocity_limit" data="2.0 2.5"/>', "")
    import re
    xml = re.sub(r'ctrlrange="[^"]*"', "", xml)
    xml = re.sub(r'forcerange="[^"]*"', "", xml)
    (tmp_path / "nolimits.xml").write_text(xml)
    text = (REPO_ROOT / "experiments" / "planar_2r_spline.toml").read_text()
    text = text.replace('model = "planar_2r"', 'model = "nolimits.xml"')
    p = tmp_path / "nolimits.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        prepare(load_experiment(p))
    assert info.value.key in ("robot.tau_max", "robot.qdot_max")
    assert "set them in [robot]" in info.value.message
    p.write_text(text.replace('model = "nolimits.xml"',
                              'model = "nolimits.xml"\ntau_max = [80.0, 25.0]\nqdot_max = [2.0, 2.5]'))
    assert prepare(load_experiment(p)).robot.limits.tau_max.tolist() == [80.0, 25.0]
