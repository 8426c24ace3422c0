"""A real arm's interface limits: read from the config, declared by the Panda (model and alias), loaded,
measured in every run (torque rate, reference jerk and acceleration against them), and a tier of the
bench's ranking; the tool frame of an MJCF model named by a body or a site."""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from atls import api
from atls.bench import rules
from atls.bench.leaderboard import ExperimentInfo, build_leaderboard
from atls.bench.plan import plan
from atls.bench.report import render_report
from atls.bench.runner import format_ranking
from atls.bench.suite import parse_suite
from atls.core.dynamics import Limits
from atls.core.errors import ConfigError
from atls.experiment.compare import format_compare_table
from atls.experiment.config import parse_experiment
from atls.experiment.metrics import INTERFACE_TOL, compute_metrics
from atls.experiment.prepare import prepare
from atls.experiment.summary import robot_fields, summary_row
from atls.sim import robot_data
from atls.sim.arms import arm_model_path, load_arm
from atls.sim.log import Log
from atls.sim.robots import TOOL_FRAME_SITE, LimitsError, load_robot

REPO = Path(__file__).resolve().parents[1]
PANDA_DOC = tomllib.loads((REPO / "experiments" / "panda_spline.toml").read_text())
FRANKA_QDDOT = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
FRANKA_QDDDOT = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
FRANKA_TAU_RATE = [1000.0] * 7


def _doc(**robot) -> dict:
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in PANDA_DOC.items()}
    doc["robot"] = {**doc["robot"], **robot}
    return doc


# ------------------------------------------------------------------ the config keys


def test_interface_keys_are_read_a_number_for_every_joint_or_one_per_joint():
    e = parse_experiment(Path("p.toml"), _doc(qddot_max=5.0, qdddot_max=[100.0] * 7, tau_rate_max=800,
                                              tool_speed_max=0.25, tool_frame="panda_link7"))
    assert e.interface == {"qddot_max": 5.0, "qdddot_max": (100.0,) * 7, "tau_rate_max": 800.0,
                           "tool_speed_max": 0.25}
    assert e.urdf.tool_frame == "panda_link7"  # an MJCF model's tool frame is accepted now
    assert parse_experiment(Path("p.toml"), _doc()).interface == {}


@pytest.mark.parametrize("key, value, words", [
    ("qddot_max", -1.0, "must be > 0"),
    ("qddot_max", 0, "must be > 0"),
    ("qdddot_max", [100.0, math.nan], "non-empty list of finite numbers"),
    ("qdddot_max", [100.0, -2.0], "every entry must be > 0"),
    ("tau_rate_max", "fast", "a number (every joint) or a list of one per joint"),
    ("tau_rate_max", True, "a number (every joint) or a list of one per joint"),
    ("tau_rate_max", math.inf, "must be a finite number"),
    ("tau_rate_max", 1e300, "at most 1e+12"),
    ("tool_speed_max", [1.0], "must be a number [m/s]"),
    ("tool_speed_max", 0.0, "must be > 0"),
    ("tool_frame", "", "non-empty string"),
])
def test_bad_interface_values_name_the_key(key, value, words):
    with pytest.raises(ConfigError) as info:
        parse_experiment(Path("p.toml"), _doc(**{key: value}))
    assert info.value.key == f"robot.{key}" and words in info.value.message, str(info.value)


# ------------------------------------------------------------------ the Panda declares Franka's


def test_panda_model_carries_frankas_limits_and_their_source():
    limits = load_arm("panda").limits
    assert limits.qddot_max.tolist() == FRANKA_QDDOT
    assert limits.qdddot_max.tolist() == FRANKA_QDDDOT
    assert limits.tau_rate_max.tolist() == FRANKA_TAU_RATE
    assert limits.tool_speed_max is None
    assert limits.interface_source == robot_data.FRANKA_SOURCE == "libfranka include/franka/rate_limiting.h"
    assert "atls_torque_rate_limit" in arm_model_path("panda").read_text()


def test_panda_alias_carries_frankas_limits_and_their_source():
    alias = robot_data.ALIASES["panda"]
    assert alias.interface is robot_data.FRANKA_PANDA and alias.interface.source == robot_data.FRANKA_SOURCE
    doc = tomllib.loads((REPO / "tests" / "data" / "urdf" / "urdf_panda_spline.toml").read_text())
    robot = prepare(parse_experiment(Path("p.toml"), doc), build_scalers=False).robot
    assert robot.limits.qddot_max.tolist() == FRANKA_QDDOT and robot.limits.qdddot_max.tolist() == FRANKA_QDDDOT
    assert robot.limits.tau_rate_max.tolist() == FRANKA_TAU_RATE
    assert robot.limits.interface_source == robot_data.FRANKA_SOURCE
    assert robot.tool.name == alias.tool_frame and robot.tool.kind == "link"
    assert robot_fields(robot)["interface_limits"]["source"] == robot_data.FRANKA_SOURCE


def test_other_robots_declare_none():
    for path in (arm_model_path("ur5"), arm_model_path("planar_2r"), REPO / "models" / "cartesian_planar.xml"):
        limits = load_robot(path).limits
        assert limits.interface() == {} and limits.interface_source is None, path.name
    assert robot_data.ALIASES["ur5"].interface is None


def test_given_limits_override_the_models_and_are_checked():
    limits = load_arm("panda", qddot_max=5.0, tau_rate_max=[500.0] * 7).limits
    assert limits.qddot_max.tolist() == [5.0] * 7 and limits.tau_rate_max.tolist() == [500.0] * 7
    assert limits.qdddot_max.tolist() == FRANKA_QDDDOT  # not given: the model's
    assert limits.interface_source == f"{robot_data.FRANKA_SOURCE}; given: qddot_max, tau_rate_max"
    assert load_arm("ur5", qdddot_max=50.0).limits.interface_source == "given: qdddot_max"
    with pytest.raises(LimitsError) as info:
        load_arm("panda", qdddot_max=[1.0, 2.0])
    assert info.value.key == "qdddot_max" and "has 2 entries, the model has 7 joints" in info.value.message
    with pytest.raises(LimitsError) as info:
        load_arm("panda", tau_rate_max=-1.0)
    assert info.value.key == "tau_rate_max" and "> 0 for every joint" in info.value.message


# ------------------------------------------------------------------ the tool frame of an MJCF model


def test_mjcf_tool_frame_by_body_or_site():
    default = load_arm("panda").tool
    assert (default.name, default.kind) == ("tool", "site")
    by_site = load_arm("panda", tool_frame="tool").tool
    assert by_site == default
    robot = load_arm("panda", tool_frame="panda_link7")
    tool = robot.tool
    assert (tool.name, tool.kind) == ("panda_link7", "body")
    m = robot.mj_model
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, tool.mj_site_id) == TOOL_FRAME_SITE
    assert robot.pin_model.frames[tool.pin_frame_id].name == "panda_link7"
    # both libraries give the frame the same linear velocity Jacobian
    q = np.array([0.3, -0.5, 0.2, -1.8, 0.4, 1.6, 0.7])
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    for t in (tool, default):
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, None, t.mj_site_id)
        np.testing.assert_allclose(t.linear_jacobian(robot.pin_model, robot.pin_model.createData(), q), jacp,
                                   atol=1e-12)


def test_unknown_tool_frame_is_refused_naming_it(tmp_path):
    with pytest.raises(LimitsError) as info:
        load_arm("panda", tool_frame="hand")
    assert info.value.key == "tool_frame" and "no moving body or site 'hand'" in info.value.message
    assert "panda_link7" in info.value.message and "tool" in info.value.message
    # an unknown link of a URDF, through the config: robot.tool_frame
    doc = tomllib.loads((REPO / "tests" / "data" / "urdf" / "urdf_panda_spline.toml").read_text())
    doc["robot"]["tool_frame"] = "hand"
    with pytest.raises(ConfigError) as err:
        prepare(parse_experiment(tmp_path / "p.toml", doc), build_scalers=False)
    assert err.value.key == "robot.tool_frame"


def test_tool_speed_needs_a_tool_frame(tmp_path):
    text = (REPO / "models" / "planar_2r.xml").read_text()
    assert '<site name="tool"' in text
    bare = tmp_path / "bare.xml"
    bare.write_text("\n".join(line for line in text.splitlines() if '<site name="tool"' not in line))
    with pytest.raises(LimitsError) as info:
        load_robot(bare, tool_speed_max=0.5)
    assert info.value.key == "tool_frame" and "declares no tool frame" in info.value.message
    robot = load_robot(bare, tool_speed_max=0.5, tool_frame="link2")
    assert robot.limits.tool_speed_max == 0.5 and robot.tool.kind == "body"
    assert load_robot(bare).tool is None


# ------------------------------------------------------------------ the metrics on a hand-made log

T = 1e-3
LIMITS = Limits(tau_min=np.array([-100.0, -100.0]), tau_max=np.array([100.0, 100.0]),
                qdot_min=np.array([-1.0, -1.0]), qdot_max=np.array([1.0, 1.0]),
                qddot_max=np.array([10.0, 10.0]), qdddot_max=np.array([100.0, 200.0]),
                tau_rate_max=np.array([1000.0, 500.0]), interface_source="hand-made")


def _log(tau, qddot_d) -> Log:
    """A log of the rows given (zeros elsewhere) and one row left unwritten (NaN: ignored)."""
    tau, qddot_d = np.asarray(tau, float), np.asarray(qddot_d, float)
    k = len(tau)
    log = Log(k + 1, 2, T, T / 10)
    log.table[:k] = 0.0
    log.table[:k, log.column("t")] = np.arange(k) * T
    log.table[:k, log.column("tau")] = tau
    log.table[:k, log.column("qddot_d")] = qddot_d
    log.length = k
    return log


# the first sample's 50 N m would be a rate of 5e4 N m/s from rest: the first sample has no difference
TAU = [[50.0, 0.0], [50.0, 0.0], [51.005, 0.0], [51.005, -1.0], [51.005, -1.0]]
# rates:  k1 0, k2 1005 (0.5 % over joint 1's limit: within the tolerance), k3 -1000 on joint 2 (twice its 500)
QDDOT_D = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.0], [0.1, 0.25], [12.0, 0.25]]
# jerks: k1 100 (at joint 1's limit), k3 250 on joint 2 (1.25 times), k4 11900 on joint 1 (119 times);
# accelerations: k4 12 on joint 1 (1.2 times its 10)


def test_interface_figures_on_a_hand_made_log():
    m = compute_metrics(_log(TAU, QDDOT_D), LIMITS, x_end=1.0, r_t_end=0.0)
    assert m.tau_rate_peak == pytest.approx(1005.0) and m.jerk_peak == pytest.approx(11900.0)
    assert m.tau_rate_max_ratio == pytest.approx(2.0) and m.tau_rate_rejected == 1
    assert m.jerk_max_ratio == pytest.approx(119.0) and m.jerk_rejected == 2
    assert m.accel_max_ratio == pytest.approx(1.2) and m.accel_rejected == 1
    assert m.interface_rejected == 2  # k3 and k4, each once
    # beyond the tolerance, not the limit: 1.5 % over joint 1's torque-rate limit is rejected, 0.5 % is not
    assert INTERFACE_TOL == 0.01
    worse = [row[:] for row in TAU]
    worse[2][0] = 51.015
    for row in worse[3:]:
        row[0] = 51.015
    assert compute_metrics(_log(worse, QDDOT_D), LIMITS, x_end=1.0, r_t_end=0.0).tau_rate_rejected == 2


def test_interface_figures_without_limits_and_of_one_sample():
    bare = Limits(LIMITS.tau_min, LIMITS.tau_max, LIMITS.qdot_min, LIMITS.qdot_max)
    m = compute_metrics(_log(TAU, QDDOT_D), bare, x_end=1.0, r_t_end=0.0)
    assert (m.tau_rate_max_ratio, m.jerk_max_ratio, m.accel_max_ratio) == (None, None, None)
    assert m.tau_rate_peak == pytest.approx(1005.0) and m.jerk_peak == pytest.approx(11900.0)
    assert m.interface_rejected == m.tau_rate_rejected == m.jerk_rejected == m.accel_rejected == 0
    one = compute_metrics(_log(TAU[:1], [[12.0, 0.0]]), LIMITS, x_end=1.0, r_t_end=0.0)
    assert one.tau_rate_peak == 0.0 and one.jerk_peak == 0.0 and one.tau_rate_rejected == 0
    assert one.accel_rejected == 1 and one.interface_rejected == 1  # an acceleration needs no difference


# ------------------------------------------------------------------ real runs


def _short(name: str, duration: float):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a duration shorter than the time-law: fine here
        return api.prepare(api.load(name, {"experiment.duration": duration}))


def test_panda_spline_sends_what_a_real_panda_rejects():
    prepared = _short("panda_spline", 0.8)
    result = api.run(prepared, "filter")  # the atls scaler
    m = result.metrics
    assert m.tau_rate_rejected > 0 and m.interface_rejected >= m.tau_rate_rejected
    assert m.tau_rate_peak > 1000.0 and m.tau_rate_max_ratio == pytest.approx(m.tau_rate_peak / 1000.0)
    assert m.jerk_max_ratio is not None and m.accel_max_ratio is not None
    row = summary_row(result)
    assert row["interface_rejected"] == m.interface_rejected and row["tau_rate_peak"] == m.tau_rate_peak
    table = format_compare_table("panda_spline", [row])
    assert "tau rate/lim" in table and "jerk/lim" in table and "rejected" in table
    assert f"{m.tau_rate_max_ratio:.3g}" in table and f" {m.interface_rejected} " in table


def test_a_robot_without_limits_reports_peaks_only():
    result = api.run(_short("planar_2r_spline", 0.3), "filter")
    m = result.metrics
    assert (m.tau_rate_max_ratio, m.jerk_max_ratio, m.accel_max_ratio) == (None, None, None)
    assert m.interface_rejected == 0 and m.tau_rate_peak > 0.0 and m.jerk_peak > 0.0
    line = next(ln for ln in format_compare_table("p", [summary_row(result)]).splitlines() if ln.startswith("filter"))
    assert line.split()[-4:-1] == ["-", "-", "-"]  # no ratio, no rejected count: no limit declared


# ------------------------------------------------------------------ the bench's tier


def _board():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the suite's seeds are not used: no noisy run
        s = parse_suite(Path("s.toml"), {"suite": {"name": "i", "experiments": ["planar_2r_too_fast"],
                                                   "scalers": ["none", "atls", "atls_lookahead", "symmetric",
                                                               "toppra"], "seeds": 1}})
    p = plan(s)
    figures = {
        "toppra": dict(t_complete=1.8, e_max=0.003),  # clean, the slowest that held the path
        "atls_lookahead": dict(t_complete=1.7, e_max=0.002, interface_rejected=5, tau_rate_rejected=5,
                               tau_rate_max_ratio=3.5, jerk_max_ratio=0.5, accel_max_ratio=0.2),
        "atls": dict(t_complete=1.6, e_max=0.001, interface_rejected=9, torque_cross_s=0.01),
        "none": dict(t_complete=0.5, e_max=0.5),
        "symmetric": dict(status="failed", error="RuntimeError: boom"),
    }
    rows = {}
    for q in p.points:
        rows[q["run_id"]] = {"run_id": q["run_id"], "experiment": q["experiment"], "scaler": q["scaler"],
                             "seed": q["seed"], "status": "ok", "error": None, "e_max_measured": 0.01,
                             "torque_cross_s": 0.0, "velocity_bound_left_s": 0.0, **figures[q["scaler"]]}
    info = ExperimentInfo("planar_2r_too_fast", "", "", "h", {"q": "rad", "qdot": "rad/s", "tau": "N m", "x": "1"},
                          1.0, None, 2.0, 1.0, interface_source="hand-made limits")
    return build_leaderboard(p, rows, {info.name: info})


def test_interface_tier_ranks_between_clean_and_bound_crossed():
    assert rules.TIERS == ("clean", "interface limit crossed", "bound crossed", "path lost", "failed")
    assert rules.CLEAN < rules.INTERFACE < rules.CROSSED < rules.LOST < rules.FAILED
    lb = _board()
    board = {e["scaler"]: e for e in lb.experiment("planar_2r_too_fast")}
    assert {s: (e["rank"], e["verdict"]) for s, e in board.items()} == {
        "toppra": (1, "clean"), "atls_lookahead": (2, "interface limit crossed"), "atls": (3, "bound crossed"),
        "none": (4, "path lost"), "symmetric": (5, "failed")}
    assert board["atls_lookahead"]["failures"] == [
        "a real controller would reject 5 samples, beyond the robot's interface limits by more than 1%: "
        "the torque rate in 5 (up to 3.5 times its limit)"]
    assert board["toppra"]["failures"] == [] and lb.ranking[0]["scaler"] == "toppra"
    text = render_report(lb, {}, {})
    assert 'tr class="interface"' in text and '<span class="m1">◆</span>' in text
    assert "τ̇ /<br>limit" in text and "rejected<br>samples" in text
    assert "Interface limits</b> are declared in: planar_2r_too_fast (hand-made limits)" in text
    assert "re-ranks these experiments on purpose" in text and "Here atls_lookahead lands in it." in text
    ranking = format_ranking(lb)
    assert "~ an interface limit crossed" in ranking
    assert "interface limits are declared in planar_2r_too_fast" in ranking
    doc = lb.as_json()
    assert doc["tolerances"]["interface_rel"] == INTERFACE_TOL and doc["interface"] == rules.INTERFACE_RULE
    assert {c["name"] for c in doc["columns"]} >= {"tau_rate_max_ratio", "jerk_max_ratio", "interface_rejected"}


def test_a_table_of_before_the_check_is_judged_as_before():
    ok = {"status": "ok", "t_complete": 1.0, "e_max": 0.001, "torque_cross_s": 0.0, "velocity_bound_left_s": 0.0}
    assert rules.judge(ok, 0.01)["verdict"] == "clean"  # no interface_rejected column: nothing rejected
    assert rules.judge({**ok, "interface_rejected": 3}, 0.01)["verdict"] == "interface limit crossed"
    assert rules.judge({**ok, "interface_rejected": 3, "torque_cross_s": 0.002}, 0.01)["verdict"] == "bound crossed"
    assert rules.judge({**ok, "interface_rejected": 3, "e_max": 0.02}, 0.01)["verdict"] == "path lost"


# ------------------------------------------------------------------ the sweep's statistics


def _stats(rows: list[dict]) -> dict:
    from types import SimpleNamespace

    from atls.sweep.stats import compute_stats

    points = [{"scaler": r["scaler"], "seed": r["seed"]} for r in rows]
    sweep = SimpleNamespace(varied=["scaler"], points=points, experiment=SimpleNamespace(name="x", source="x.toml"),
                            config_hash="h", base=SimpleNamespace(name="filter"), base_noise=None)
    return compute_stats(sweep, rows, "rad")


def test_sweep_statistics_summarise_the_interface_check():
    from atls.sweep.stats import format_stats

    ok = {"scaler": "atls", "status": "ok", "e_max": 0.01, "e_max_measured": 0.01, "t_complete": 1.0,
          "torque_saturation_s": 0.0, "velocity_saturation_s": 0.0}
    rows = [dict(ok, seed=1, interface_rejected=10, tau_rate_max_ratio=2.0, jerk_max_ratio=0.5),
            dict(ok, seed=2, interface_rejected=30, tau_rate_max_ratio=4.0, jerk_max_ratio=1.5)]
    stats = _stats(rows)
    g = stats["groups"][0]
    assert g["interface_rejected"]["median"] == 20.0 and g["interface_rejected"]["worst"] == 30.0
    assert g["tau_rate_max_ratio"]["worst"] == 4.0 and g["jerk_max_ratio"]["median"] == 1.0
    text = format_stats(stats)
    assert "rejected samples" in text and "torque rate / limit" in text and "jerk / limit" in text
    # a robot without interface limits: no ratio, no third table
    bare = _stats([dict(ok, seed=1, interface_rejected=0, tau_rate_max_ratio=None, jerk_max_ratio=None)])
    assert bare["groups"][0]["tau_rate_max_ratio"]["n"] == 0 and "rejected samples" not in format_stats(bare)
