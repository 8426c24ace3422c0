"""`atls compare`: the peers side by side on the paper's experiment and on the 'too fast' ones.

Each experiment is compared once (module-scoped fixture, the full command with
recording and figure); the tests read the produced summary.json.  The 'too
fast' experiments are every ``experiments/*too_fast*.toml`` present.
"""

from __future__ import annotations

from pathlib import Path

import contextlib
import dataclasses
import io
import json
import math

import pytest
from rerun.chunk import RrdReader

from atls.cli import main
from atls.experiment.compare import DEFAULT_SCALERS, compare
from atls.experiment.config import load_experiment
from atls.experiment.spec import KindSpec
from atls.experiment.prepare import prepare

REPO_ROOT = Path(__file__).resolve().parents[1]

EXPERIMENTS = REPO_ROOT / "experiments"
TOO_FAST = sorted(p.stem for p in EXPERIMENTS.glob("*too_fast*.toml"))
BOUNDED = [n for n in DEFAULT_SCALERS if n != "none"]  # the scalers that respect the limits
RUN_FIELDS = ("name", "scaler", "options", "noise", "e_max", "e_max_measured", "t_complete", "delay",
              "torque_saturation_s", "velocity_saturation_s", "torque_excess", "velocity_ref_excess",
              "wall_s", "realtime_factor", "samples", "finite")
PEER_FIELDS = ("compute_us_median", "compute_us_p99", "precompute_s", "t_complete_over_toppra",
               "velocity_bound_left_s", "velocity_bound_left_first_t", "velocity_bound_left_first_x",
               "velocity_bound_left_worst_excess", "velocity_bound_left_worst_rel", "velocity_bound_left_worst_t",
               "velocity_bound_left_worst_x", "x_overshoot", "lag_max", "lag_at_r_end", "beyond_symmetric_bound_s")


def test_too_fast_configs_exist():
    assert "cartesian_too_fast" in TOO_FAST


@pytest.fixture(scope="module", params=["paper_cartesian", *TOO_FAST])
def compared(request, tmp_path_factory):
    name = request.param
    out = tmp_path_factory.mktemp(f"compare_{name}")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["compare", str(EXPERIMENTS / f"{name}.toml"), "--out", str(out)])
    folder = out / name / "compare"
    summary = json.loads((folder / "summary.json").read_text())
    return name, rc, buf.getvalue(), folder, summary


def _runs(summary) -> dict:
    return {r["name"]: r for r in summary["runs"]}


@pytest.mark.slow
def test_every_scaler_runs_to_the_end(compared):
    name, rc, text, folder, summary = compared
    assert rc == 0
    e = load_experiment(EXPERIMENTS / f"{name}.toml")
    n_samples = int(round(e.duration / e.sample_time)) + 1
    assert summary["experiment"] == name and summary["kind"] == "compare"
    assert [r["name"] for r in summary["runs"]] == list(DEFAULT_SCALERS)
    for r in summary["runs"]:
        assert "error" not in r, r.get("error")
        for key in RUN_FIELDS + PEER_FIELDS:
            assert key in r, (r["name"], key)
        assert r["scaler"] == r["name"] and r["noise"] is None
        assert r["samples"] == n_samples and r["finite"] is True
        assert r["t_complete"] is not None and r["e_max"] >= 0
        assert r["compute_us_median"] > 0 and r["compute_us_p99"] >= r["compute_us_median"]
        assert r["t_complete_over_toppra"] == pytest.approx(r["t_complete"] / _runs(summary)["toppra"]["t_complete"])
        assert (r["precompute_s"] is not None) == (r["scaler"] in ("toppra", "atls_lookahead"))
    assert _runs(summary)["toppra"]["precompute_s"] > 0


@pytest.mark.slow
def test_toppra_is_the_lower_bound_on_completion(compared):
    _, _, _, _, summary = compared
    runs = _runs(summary)
    best = runs["toppra"]
    assert best["t_complete_over_toppra"] == 1.0
    assert best["toppra_torque_excess_rel"] <= 1e-6  # the optimum keeps (6), friction included
    for n in BOUNDED:
        assert runs[n]["t_complete"] >= best["t_complete"] - 2e-3, n


@pytest.mark.slow
def test_table_and_outputs(compared):
    name, _, text, folder, summary = compared
    assert f"== {name}: compare ==" in text
    for col in ("e_max", "t_complete", "delay", "t/t_toppra", "tau sat [s]", "qdot sat [s]", "tau excess",
                "qdot_d excess", "xdot>xdot+ (rel)", "us/cycle"):
        assert col in text
    for n in DEFAULT_SCALERS:
        assert f"\n{n} " in text
    assert "toppra: precomputed in" in text
    png = (folder / "compare_overlay.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    rrd = folder / f"{name}_compare.rrd"
    paths = set(RrdReader(rrd).store().schema().entity_paths())
    for n in DEFAULT_SCALERS:
        assert f"/runs/{n}/timelaw/x" in paths and f"/runs/{n}/timelaw/xdot" in paths


@pytest.mark.slow
def test_paper_experiment_claims(compared):
    """On the paper's experiment the filter completes sooner than path-velocity scaling and tracks
    the path no worse than the symmetric filter or Ruckig."""
    name, _, _, _, summary = compared
    if name != "paper_cartesian":
        pytest.skip("paper experiment only")
    runs = _runs(summary)
    atls, dn = runs["atls"], runs["dahl_nielsen"]
    assert atls["t_complete"] < dn["t_complete"]
    assert dn["lag_at_r_end"] > atls["lag_at_r_end"]
    # e_max: the symmetric filter reaches its maximum at the same sample in the same state
    # (t = 4.13 s, riding xdot^+ at x = pi, where both filters act alike); equal to rounding
    assert atls["e_max"] <= runs["symmetric"]["e_max"] * (1 + 1e-9)
    assert atls["e_max"] <= runs["ruckig"]["e_max"]
    for n in ("atls", "symmetric", "dahl_nielsen", "ruckig"):
        assert runs[n]["torque_excess"] <= 1e-9 * 15 and runs[n]["velocity_bound_left_s"] == 0.0
    assert runs["none"]["e_max"] > 0.1


@pytest.mark.slow
def test_too_fast_figures(compared):
    """Where and by how much each scaler left the velocity bound, and its completion over TOPP-RA's."""
    name, _, _, _, summary = compared
    if name == "paper_cartesian":
        pytest.skip("too-fast experiments only")
    runs = _runs(summary)
    r_end = summary["reference"]["t_end"]
    for n in BOUNDED:
        r = runs[n]
        assert r["t_complete"] > r_end  # the limits, not r, set the completion time
        assert r["t_complete_over_toppra"] >= 1.0 - 1e-3
        assert math.isfinite(r["velocity_bound_left_worst_rel"]) and r["velocity_bound_left_worst_rel"] >= 0
        if r["velocity_bound_left_s"] > 0:
            assert r["velocity_bound_left_first_t"] is not None and r["velocity_bound_left_first_x"] is not None
    assert runs["toppra"]["velocity_bound_left_s"] == 0.0


@pytest.mark.slow
def test_delay_of_path_velocity_scaling_is_never_recovered(tmp_path):
    """A smooth time-law (trapezoid, cruise 1 rad/s > xdot^+ = 0.8125 at x = pi) on the paper's robot:
    both lose the same time at x = pi; the filter makes it up, path-velocity scaling keeps it all."""
    e = load_experiment(EXPERIMENTS / "paper_cartesian.toml")
    e = dataclasses.replace(e, name="smooth", duration=9.0,
                            timelaw=KindSpec("trapezoidal", {"end": 2 * math.pi, "velocity": 1.0, "accel": 0.5}))
    runs = _runs({"runs": compare(prepare(e), ["atls", "dahl_nielsen"]).rows()})
    atls, dn = runs["atls"], runs["dahl_nielsen"]
    assert dn["lag_max"] > 0.15 and atls["lag_max"] == pytest.approx(dn["lag_max"], rel=0.05)
    assert dn["lag_at_r_end"] >= 0.99 * dn["lag_max"] and dn["delay"] >= 0.95 * dn["lag_max"]
    assert abs(atls["lag_at_r_end"]) < 0.01 and abs(atls["delay"]) < 0.01
    assert atls["t_complete"] < dn["t_complete"] - 0.15
    assert max(atls["e_max"], dn["e_max"]) < 1e-3


# --- the command's arguments and outputs -------------------------------------------------------


def _short_config(tmp_path):
    text = (EXPERIMENTS / "paper_cartesian.toml").read_text()
    text = text.replace("duration = 14.0", "duration = 0.05").replace('name = "paper_cartesian"', 'name = "short"')
    p = tmp_path / "short.toml"
    p.write_text(text)
    return p


def test_bad_arguments_exit_2(tmp_path, capsys):
    cfg = _short_config(tmp_path)
    out = str(tmp_path / "runs")
    assert main(["compare", str(cfg), "--scalers", "atls,nope", "--out", out]) == 2
    assert "unknown scaler 'nope'" in capsys.readouterr().err
    assert main(["compare", str(cfg), "--scalers", "atls,atls", "--out", out]) == 2
    assert "more than once" in capsys.readouterr().err
    assert main(["compare", str(cfg), "--scalers", ",", "--out", out]) == 2
    assert main(["compare", str(tmp_path / "missing.toml"), "--out", out]) == 2
    assert "no such config file" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_refuses_to_overwrite_unless_forced(tmp_path, capsys):
    cfg = _short_config(tmp_path)
    args = ["compare", str(cfg), "--scalers", "none,atls", "--out", str(tmp_path / "runs"), "--no-recording"]
    assert main(args) == 0
    summary = tmp_path / "runs" / "short" / "compare" / "summary.json"
    assert [r["name"] for r in json.loads(summary.read_text())["runs"]] == ["none", "atls"]
    assert (summary.parent / "compare_overlay.png").exists()
    summary.write_text("marked")
    assert main(args) == 1
    assert "--force" in capsys.readouterr().err
    assert summary.read_text() == "marked"
    assert main([*args, "--force"]) == 0
    assert json.loads(summary.read_text())["experiment"] == "short"


def test_a_failing_scaler_is_reported_and_exits_3(tmp_path, capsys):
    from atls import scalers

    class Boom(RuntimeError):
        pass

    def factory(context, options):
        raise Boom("cannot build")

    scalers.register("test_boom")(factory)
    cfg = _short_config(tmp_path)
    try:
        rc = main(["compare", str(cfg), "--scalers", "atls,test_boom", "--out", str(tmp_path / "runs"),
                   "--no-recording", "--no-figures"])
    finally:
        scalers.REGISTRY.discard("test_boom")
    assert rc == 3  # some runs failed; the others' outputs are written
    summary = json.loads((tmp_path / "runs" / "short" / "compare" / "summary.json").read_text())
    runs = _runs(summary)
    assert "error" not in runs["atls"] and "Boom: cannot build" in runs["test_boom"]["error"]
    assert "failed" in capsys.readouterr().out
