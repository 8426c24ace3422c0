"""`atls bench`: suites, the grid, the leaderboard and its ranking rule, the report, resume, failures.

The end-to-end bench (one module-scoped run through the command) uses a tiny suite: the
2R arm's spline (a noisy run, 2 seeds) and the URDF arm of ``examples/my_arm``, with a
built-in scaler, TOPP-RA, a plugin scaler given as ``module:attribute`` and one that
raises, at 2 s of simulated time.  The ranking rule is checked on a hand-made table.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest
from conftest import plugin_module

from atls.bench import rules
from atls.bench.leaderboard import ExperimentInfo, build_leaderboard
from atls.bench.plan import plan
from atls.bench.suite import load_suite, parse_suite
from atls.cli import main
from atls.core.errors import ConfigError
from atls.sweep.table import read_table, write_table

REPO_ROOT = Path(__file__).resolve().parents[1]
MY_ARM = REPO_ROOT / "examples" / "my_arm" / "my_arm.toml"

PLUGIN = '''
"""Scalers of one's own for the bench tests."""
from atls.scalers import PathSample


class Slowdown:
    """x(t) = r(c t): the nominal time-law played slower."""

    name = "slowdown"

    def __init__(self, context, options):
        self.timelaw, self.c = context.timelaw, float(options.get("factor", 0.7))

    def reset(self):
        pass

    def sample(self, k, t, q, qdot):
        c = self.c
        x, xdot, xddot = self.timelaw.evaluate(c * t)
        r, rdot, _ = self.timelaw.evaluate(t)
        return PathSample(x, c * xdot, c * c * xddot, r, rdot)


class Exploding(Slowdown):
    """Raises in the middle of the run: a failed run, recorded as a row."""

    def sample(self, k, t, q, qdot):
        if k == 50:
            raise RuntimeError("exploded on purpose")
        return super().sample(k, t, q, qdot)
'''

SUITE = """
[suite]
name = "tinybench"
description = "a tiny suite for the tests"
experiments = ["planar_2r_spline", "{my_arm}"]
scalers = ["none", "atls", "toppra", "bench_plugin:Slowdown", "bench_plugin:Exploding"]
seeds = 2
overrides = {{ "experiment.duration" = 2.0 }}
"""


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory):
    """The plugin module on sys.path and PYTHONPATH (the spawned workers import it too)."""
    with plugin_module(tmp_path_factory.mktemp("plugin"), "bench_plugin", PLUGIN) as root:
        yield root


@pytest.fixture(scope="module")
def bench(plugin_path, tmp_path_factory):
    """The tiny suite run through ``atls bench``: its exit status, folder and documents."""
    tmp = tmp_path_factory.mktemp("bench")
    suite_file = tmp / "tiny.toml"
    suite_file.write_text(SUITE.format(my_arm=MY_ARM))
    out = tmp / "out"
    rc = main(["bench", str(suite_file), "--out", str(out), "--workers", "2", "--no-progress"])
    folder = out / "tinybench"
    doc = json.loads((folder / "leaderboard.json").read_text())
    return {"rc": rc, "suite": suite_file, "out": out, "folder": folder, "doc": doc,
            "rows": {r["run_id"]: r for r in read_table(folder / "runs.parquet")}}


# --- suites ------------------------------------------------------------------------------


def test_builtin_suites_load():
    std = load_suite("standard")
    assert [e.name for e in std.experiments] == ["paper_cartesian", "cartesian_too_fast", "planar_2r_spline",
                                                  "planar_2r_too_fast", "ur5_ellipse", "panda_spline",
                                                  "panda_franka", "panda_jerk", "planar_2r_jerk"]
    assert std.scalers == ("none", "atls", "atls_lookahead", "symmetric", "dahl_nielsen", "ruckig", "toppra",
                           "atls3", "atls3_lookahead", "ruckig_jerk", "topp3")
    assert std.seeds == tuple(range(1, 31))
    quick = load_suite(REPO_ROOT / "experiments" / "quick.toml")
    assert quick.name == "quick" and len(quick.experiments) == 3
    p = plan(quick)
    assert len(p.points) == 7 + 7 + 7 * (1 + 3)


BAD_SUITES = [
    ({"suite": {"name": "x", "experiments": ["paper_cartesian"], "scalers": ["atls"]}}, "suite.seeds"),
    ({"suite": {"name": "x", "experiments": [], "scalers": ["atls"], "seeds": 1}}, "suite.experiments"),
    ({"suite": {"name": "x", "experiments": ["nope"], "scalers": ["atls"], "seeds": 1}}, "suite.experiments[0]"),
    ({"suite": {"name": "x", "experiments": ["standard"], "scalers": ["atls"], "seeds": 1}}, "suite.experiments[0]"),
    ({"suite": {"name": "x", "experiments": ["paper_cartesian", "paper_cartesian"], "scalers": ["atls"],
                "seeds": 1}}, "suite.experiments[1]"),
    ({"suite": {"name": "x", "experiments": ["paper_cartesian"], "scalers": ["atls", "magic"], "seeds": 1}},
     "suite.scalers[1]"),
    ({"suite": {"name": "x", "experiments": ["paper_cartesian"], "scalers": ["atls", "atls"], "seeds": 1}},
     "suite.scalers[1]"),
    ({"suite": {"name": "x", "experiments": ["paper_cartesian"], "scalers": ["atls"], "seeds": 0}}, "suite.seeds"),
    ({"suite": {"name": "x y", "experiments": ["paper_cartesian"], "scalers": ["atls"], "seeds": 1}}, "suite.name"),
    ({"suite": {"name": "x", "experiments": ["paper_cartesian"], "scalers": ["atls"], "seeds": 1, "speed": 2}},
     "suite.speed"),
    ({"suite": {"name": "x"}, "run": {}}, "run"),
]


@pytest.mark.parametrize("doc,key", BAD_SUITES, ids=[k for _, k in BAD_SUITES])
def test_invalid_suite_is_a_config_error_naming_the_key(doc, key):
    with pytest.raises(ConfigError) as ei:
        parse_suite(Path("s.toml"), doc)
    assert ei.value.key == key


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["bench", "no_such_suite", "--out", str(tmp_path)]) == 2
    assert "built-in: " in capsys.readouterr().err
    assert main(["bench", "quick", "--scalers", "atls,magic", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "atls bench: --scalers" in err and err.count("\n") == 1
    assert main(["bench", "quick", "--backend", "local", "--address", "h:1", "--out", str(tmp_path)]) == 2


# --- the grid ----------------------------------------------------------------------------------


def test_plan_one_grid_per_experiment():
    s = parse_suite(Path("s.toml"), {"suite": {"name": "p", "experiments": ["paper_cartesian", "cartesian_too_fast"],
                                               "scalers": ["none", "atls", "atls_lookahead"], "seeds": [3, 4]}})
    p = plan(s)
    assert len(p.points) == 3 * (1 + 2) + 3
    nominal = [q for q in p.points if q["seed"] is None]
    assert all(q["_figures"] for q in nominal) and not any(q["_figures"] for q in p.points if q["seed"] is not None)
    assert {q["seed"] for q in p.points} == {None, 3, 4}
    # the noise-free runs of every experiment come first (seed rank 0), then the other seeds
    assert [q["_seed_rank"] for q in p.points] == sorted(q["_seed_rank"] for q in p.points)
    # a point's run id is its sweep's, prefixed with its experiment: plain sweeps keep theirs
    sweep = p.sweeps["paper_cartesian"]
    assert {q["run_id"] for q in p.points if q["experiment"] == "paper_cartesian"} == {
        f"experiment=paper_cartesian|{q['run_id']}" for q in sweep.points}
    assert [q["scaler"] for q in p.nominal("cartesian_too_fast")] == ["none", "atls", "atls_lookahead"]
    assert p.noisy("paper_cartesian") and not p.noisy("cartesian_too_fast")
    # the noisy template is the experiment's noisy run; options come from its own noise-free runs
    assert sweep.base.name == "filter_noise" and sweep.base_noise.q_pp == 0.02
    assert set(sweep.options) == {"none", "atls"}
    assert p.sweeps["cartesian_too_fast"].base.name == "no_filter"
    assert set(p.jobs) == {"paper_cartesian", "cartesian_too_fast"}


# --- the rule, on a hand-made table ------------------------------------------------------------


def _hand_made():
    s = parse_suite(Path("s.toml"), {"suite": {"name": "h", "experiments": ["planar_2r_too_fast", "planar_2r_spline"],
                                               "scalers": ["none", "atls", "atls_lookahead", "toppra"], "seeds": 2}})
    p = plan(s)
    figures = {  # experiment A: no noise; B: noisy
        ("planar_2r_too_fast", "none"): dict(t_complete=0.5, e_max=0.5),
        ("planar_2r_too_fast", "atls"): dict(t_complete=2.0, e_max=0.001, velocity_bound_left_s=0.1,
                                             velocity_bound_left_first_t=0.3, velocity_bound_left_first_x=0.4,
                                             velocity_bound_left_worst_rel=0.2, velocity_bound_left_worst_excess=1.5,
                                             velocity_bound_left_worst_t=0.35, velocity_bound_left_worst_x=0.42),
        ("planar_2r_too_fast", "atls_lookahead"): dict(t_complete=1.9, e_max=0.002),
        ("planar_2r_too_fast", "toppra"): dict(t_complete=1.8, e_max=0.003),
        ("planar_2r_spline", "atls"): dict(t_complete=1.5, e_max=0.001),
        ("planar_2r_spline", "atls_lookahead"): dict(t_complete=1.5, e_max=0.001),
        ("planar_2r_spline", "toppra"): dict(t_complete=None, e_max=0.0001),
    }
    rows = {}
    for q in p.points:
        key = (q["experiment"], q["scaler"])
        row = {"run_id": q["run_id"], "experiment": q["experiment"], "scaler": q["scaler"], "seed": q["seed"],
               "status": "ok", "error": None, "e_max_measured": 0.01, "torque_cross_s": 0.0,
               "velocity_bound_left_s": 0.0}
        if key == ("planar_2r_spline", "none") and q["seed"] is None:
            row.update(status="failed", error="RuntimeError: boom")
        elif q["seed"] is None:
            row.update(figures[key])
        else:  # noisy: e_max 0.002 and 0.004 (seed 1, 2) for every scaler
            row.update(e_max=0.002 * q["seed"], t_complete=1.5)
        rows[q["run_id"]] = row
    infos = {x.name: ExperimentInfo(x.name, "", "", "h", {"q": "rad", "qdot": "rad/s", "tau": "N m", "x": "1"},
                                    1.0, "noise" if p.noisy(x.name) else None, 2.0, 1.0) for x in s.experiments}
    return build_leaderboard(p, rows, infos)


def test_ranking_rule_on_a_hand_made_table():
    lb = _hand_made()
    a = {e["scaler"]: e for e in lb.experiment("planar_2r_too_fast")}
    b = {e["scaler"]: e for e in lb.experiment("planar_2r_spline")}
    assert {s: e["rank"] for s, e in a.items()} == {"toppra": 1, "atls_lookahead": 2, "atls": 3, "none": 4}
    assert [a[s]["verdict"] for s in ("toppra", "atls_lookahead", "atls", "none")] == [
        "clean", "clean", "bound crossed", "path lost"]
    assert a["atls_lookahead"]["t_over_toppra"] == pytest.approx(1.9 / 1.8)
    assert a["atls"]["e_max_median"] is None  # no noise in this experiment: no figures over seeds
    # equal keys share a rank; a failed run is last; a path not completed is lost
    assert {s: e["rank"] for s, e in b.items()} == {"atls": 1, "atls_lookahead": 1, "toppra": 3, "none": 4}
    assert b["none"]["verdict"] == "failed" and b["toppra"]["verdict"] == "path lost"
    assert b["atls"]["t_over_toppra"] is None  # TOPP-RA did not complete: no reference
    assert b["atls"]["e_max_median"] == pytest.approx(0.003) and b["atls"]["e_max_worst"] == 0.004
    assert b["none"]["failed_runs"] == 1 and b["none"]["runs"] == 3
    # the suite: mean rank, then the experiments where clean
    ranking = {r["scaler"]: (r["rank"], r["mean_rank"], r["clean"]) for r in lb.ranking}
    assert ranking == {"atls_lookahead": (1, 1.5, 2), "atls": (2, 2.0, 1), "toppra": (2, 2.0, 1), "none": (4, 4.0, 0)}
    # the failures in words
    assert "left the velocity bound xdot+(x) for 0.1 s, first at t = 0.300 s (x = 0.4)" in a["atls"]["failures"][0]
    assert "worst by 20 %" in a["atls"]["failures"][0]
    assert a["none"]["failures"][0].startswith("lost the path: e_max 0.5 rad, above the threshold 0.01 rad")
    assert b["none"]["failures"] == ["the noise-free run failed: RuntimeError: boom"]
    assert b["toppra"]["failures"] == ["did not reach the end of the path within the experiment's 2 s"]
    assert a["toppra"]["failures"] == []
    frame = lb.frame()
    assert list(frame["scaler"][:4]) == ["toppra", "atls_lookahead", "atls", "none"]
    assert lb.ranking_frame()["scaler"].tolist()[0] == "atls_lookahead"


def test_lost_paths_rank_by_e_max_and_best_values_skip_them():
    from atls.bench.leaderboard import best_values

    lost_fast = {"tier": rules.LOST, "t_complete": 1.0, "e_max": 0.5, "scaler": "a"}
    lost_slow = {"tier": rules.LOST, "t_complete": 3.0, "e_max": 0.1, "scaler": "b"}
    clean = {"tier": rules.CLEAN, "t_complete": 2.0, "e_max": 0.001, "scaler": "c", "t_over_toppra": 1.1}
    keys = [rules.rank_key(e) for e in (lost_fast, lost_slow, clean)]
    assert rules.competition_ranks(keys) == [3, 2, 1]
    assert best_values([lost_fast, lost_slow, clean])["t_complete"] == 2.0  # among those that held the path
    assert rules.competition_ranks([(0, 1.0), (0, 1.0), (0, 0.5)]) == [2, 2, 1]


def test_judge_tolerances():
    ok = {"status": "ok", "t_complete": 1.0, "e_max": 0.001, "torque_cross_s": 0.0, "velocity_bound_left_s": 0.0}
    assert rules.judge(ok, 0.01)["verdict"] == "clean"
    assert rules.judge({**ok, "torque_cross_s": 0.002}, 0.01)["verdict"] == "bound crossed"
    assert rules.judge({**ok, "e_max": 0.02}, 0.01)["verdict"] == "path lost"
    assert rules.judge({**ok, "t_complete": None}, 0.01)["verdict"] == "path lost"
    assert rules.judge({**ok, "status": "failed"}, 0.01)["verdict"] == "failed"
    assert rules.judge(None, 0.01)["tier"] == rules.FAILED


def test_torque_crossing_is_relative_to_each_bound():
    import numpy as np

    from atls.bench.runfigures import torque_crossing

    class Log:
        T = 1e-3
        t = np.arange(4) * 1e-3
        x = np.linspace(0.0, 0.3, 4)
        tau_cmd = np.array([[0.0, 0.0], [10.05, 0.0], [0.0, -5.2], [0.0, 0.0]])

    class Limits:
        tau_max = np.array([10.0, 5.0])
        tau_min = np.array([-10.0, -5.0])

    f = torque_crossing(Log, Limits, ["j1", "j2"])
    # j1 0.5 % over (within the tolerance), j2 4 % over: one sample crossed
    assert f["torque_cross_s"] == pytest.approx(1e-3) and f["torque_cross_first_t"] == pytest.approx(2e-3)
    assert f["torque_excess_rel"] == pytest.approx(0.04) and f["torque_excess_rel_joint"] == "j2"


# --- the bench end to end --------------------------------------------------------------------------


def test_bench_runs_and_reports_a_failed_run(bench):
    assert bench["rc"] == 3  # the exploding scaler's runs failed; the outputs are still written
    folder = bench["folder"]
    for name in ("runs.parquet", "summary.json", "leaderboard.json", "leaderboard.parquet", "report.html",
                 "planar_2r_spline.rrd", "my_arm.rrd"):
        assert (folder / name).stat().st_size > 0, name
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]  # no staging or temporary left
    rows = bench["rows"]
    assert len(rows) == 5 * (1 + 2) + 5
    failed = [r for r in rows.values() if r["status"] != "ok"]
    assert {r["scaler"] for r in failed} == {"bench_plugin:Exploding"} and len(failed) == 4
    assert all("exploded on purpose" in r["error"] for r in failed)
    entries = {(x["name"], e["scaler"]): e for x in bench["doc"]["experiments"] for e in x["entries"]}
    boom = entries[("my_arm", "bench_plugin:Exploding")]
    assert boom["verdict"] == "failed" and "exploded on purpose" in boom["failures"][0]
    assert f"{len(rows)} runs (4 failed;" in (folder / "report.html").read_text()  # the page's header counts them


def test_leaderboard_numbers_are_the_tables(bench):
    rows = list(bench["rows"].values())
    doc = bench["doc"]
    assert doc["rule"] == rules.RULE and doc["tolerances"]["path_lost_fraction"] == 0.01
    for x in doc["experiments"]:
        assert x["reproduced"] is True, x["mismatches"]  # the figures' re-runs gave the table's figures
        mine = [r for r in rows if r["experiment"] == x["name"]]
        toppra = next(r for r in mine if r["scaler"] == "toppra" and r["seed"] is None)
        for e in x["entries"]:
            nominal = next(r for r in mine if r["scaler"] == e["scaler"] and r["seed"] is None)
            noisy = [r for r in mine if r["scaler"] == e["scaler"] and r["seed"] is not None and r["status"] == "ok"]
            if nominal["status"] != "ok":
                continue
            for k in ("e_max", "t_complete", "torque_saturation_s", "velocity_saturation_s", "torque_excess",
                      "velocity_ref_excess", "compute_us_median", "delay"):
                assert e[k] == nominal[k], (x["name"], e["scaler"], k)
            if nominal["t_complete"] is not None:
                assert e["t_over_toppra"] == pytest.approx(nominal["t_complete"] / toppra["t_complete"])
            if noisy:
                assert e["e_max_median"] == pytest.approx(statistics.median(r["e_max"] for r in noisy))
                assert e["e_max_measured_worst"] == max(r["e_max_measured"] for r in noisy)
            assert e["path_lost_threshold"] == pytest.approx(0.01 * x["path_size"])
            assert e["q_unit"] == "rad"
        # the velocity bound and the compute time come from the noise-free runs' rows
        assert all(r["compute_us_median"] > 0 for r in mine if r["seed"] is None and r["status"] == "ok")
    # the plugin scaler ran on the URDF arm like a built-in
    slow = next(e for x in doc["experiments"] if x["name"] == "my_arm" for e in x["entries"]
                if e["scaler"] == "bench_plugin:Slowdown")
    assert slow["verdict"] in rules.TIERS[:rules.FAILED] and slow["e_max"] > 0
    import pandas as pd

    frame = pd.read_parquet(bench["folder"] / "leaderboard.parquet")
    assert len(frame) == 2 * 5 and {"experiment", "scaler", "rank", "verdict", "failures"} <= set(frame.columns)


def test_report_is_self_contained(bench):
    text = (bench["folder"] / "report.html").read_text()
    assert '<table id="leaderboard">' in text and "<script" not in text
    assert "http://" not in text and "https://" not in text
    assert text.count("data:image/png;base64,") == 2 * 2  # small multiples and scatter per experiment
    assert 'href="my_arm.rrd"' in text and 'href="planar_2r_spline.rrd"' in text
    assert rules.RULE.split(":")[0] in text and "bench_plugin:Slowdown" in text


def test_rerun_refused_then_resumed(bench):
    from atls import api

    suite, out = str(bench["suite"]), bench["out"]
    assert main(["bench", suite, "--out", str(out), "--no-progress"]) == 1  # neither --resume nor --force
    table = bench["folder"] / "runs.parquet"
    kept = [r for r in read_table(table) if not (r["seed"] == 2 and r["experiment"] == "planar_2r_spline")]
    write_table(table, kept)  # as if the bench had been interrupted before these runs
    lb = api.bench(suite, out=out, resume=True, recording=False, workers=2)
    assert lb.header["new_runs"] == 5 and lb.header["runs"] == 20
    after = {r["run_id"]: r for r in read_table(table)}
    for r in kept:  # kept as they were, timings included
        assert after[r["run_id"]] == r
    frame = lb.frame()
    assert len(frame) == 10 and frame["e_max"].notna().sum() >= 8
    assert not (bench["folder"] / "my_arm.rrd").exists()  # this report has no recordings


def test_interrupted_bench_leaves_no_report(tmp_path, monkeypatch):
    import atls.bench.runner as runner

    suite = {"suite": {"name": "cut", "experiments": ["planar_2r_too_fast"], "scalers": ["none", "atls"],
                       "seeds": 1, "overrides": {"experiment.duration": 0.3}}}
    from atls import api

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "render_report", stop)
    with pytest.raises(runner.BenchInterrupted):
        api.bench(suite, out=tmp_path, workers=1, recording=False)
    folder = tmp_path / "cut"
    assert sorted(p.name for p in folder.iterdir()) == ["runs.parquet"]  # the table, no report, no staging
    assert len(read_table(folder / "runs.parquet")) == 2
    monkeypatch.undo()
    lb = api.bench(suite, out=tmp_path, resume=True, recording=False)
    assert lb.header["new_runs"] == 0 and (folder / "summary.json").exists()


def test_same_table_on_ray(tmp_path):
    """Points of two experiments, one mapping of jobs, on a local Ray instance: the local pool's rows."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    from atls import api
    from atls.sweep.table import TIMING_COLUMNS

    suite = {"suite": {"name": "ray2", "experiments": ["planar_2r_too_fast", "planar_2r_spline"],
                       "scalers": ["none", "atls"], "seeds": 1, "overrides": {"experiment.duration": 0.3}}}
    machine = {*TIMING_COLUMNS, "compute_us_median", "compute_us_p99", "precompute_s", "warnings"}

    def table(out):
        return sorted(({k: v for k, v in r.items() if k not in machine} for r in read_table(out / "ray2" / "runs.parquet")),
                      key=lambda r: r["run_id"])

    api.bench(suite, out=tmp_path / "local", workers=2, recording=False)
    api.bench(suite, out=tmp_path / "ray", workers=2, backend="ray", recording=False)
    assert table(tmp_path / "local") == table(tmp_path / "ray")
    assert {r["experiment"] for r in table(tmp_path / "ray")} == {"planar_2r_too_fast", "planar_2r_spline"}


# --- the report in a browser -------------------------------------------------------------------------


def test_report_renders_in_headless_chromium(bench, page, page_watch):
    """The report in the system Chromium (pytest-playwright, tests/conftest.py): no errors, nothing
    fetched from outside, every image loaded, the leaderboard drawn without scrolling."""
    import io

    from PIL import Image

    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto((bench["folder"] / "report.html").resolve().as_uri())
    r = page.locator("#leaderboard").bounding_box()
    rows = page.locator("#leaderboard tr").count()
    images = page.evaluate("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
    with Image.open(io.BytesIO(page.screenshot())) as im:
        shot = im.convert("RGB")
    assert page_watch.errors == []
    assert page_watch.external_requests == []
    assert images and rows == 1 + 5  # a head and one row per scaler
    assert 0 <= r["y"] and r["y"] + r["height"] <= 900 and r["width"] > 200  # visible without scrolling
    assert shot.size == (1280, 900)
    inside = [shot.getpixel((x, y)) for y in range(int(r["y"]), int(r["y"] + r["height"]), 4)
              for x in range(int(r["x"]), int(r["x"] + r["width"]), 4)]
    assert sum(1 for p in inside if p != (255, 255, 255)) > 0.05 * len(inside)  # the table is drawn, not blank
