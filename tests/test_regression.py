"""CI regression on the paper's Sec. IV figures: runs `atls run` on the paper's
experiment and checks summary.json against tests/expected.toml."""

from __future__ import annotations

from pathlib import Path

import json
import tomllib

import numpy as np
import pytest

from atls.cli import main

REPO_ROOT = Path(__file__).resolve().parents[1]


EXPECTED = tomllib.loads((REPO_ROOT / "tests" / "expected.toml").read_text())["paper_cartesian"]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    rc = main(["run", str(REPO_ROOT / "experiments" / "paper_cartesian.toml"), "--out", str(out)])
    assert rc == 0
    folder = out / "paper_cartesian"
    summary = json.loads((folder / "summary.json").read_text())
    return folder, {r["name"]: r for r in summary["runs"]}


pytestmark = pytest.mark.slow


def test_outputs_written(paper_run):
    folder, runs = paper_run
    assert set(runs) == {"no_filter", "filter", "filter_noise", "no_filter_noise"}
    assert (folder / "paper_cartesian.rrd").stat().st_size > 10_000
    for fig in ("fig5_no_filter.png", "fig6_filter.png", "fig7_x_vs_r.png"):
        assert (folder / fig).stat().st_size > 10_000, fig


def test_no_filter_e_max(paper_run):
    _, runs = paper_run
    exp = EXPECTED["no_filter"]
    e = runs["no_filter"]["e_max"]
    print(f"no filter: e_max = {e:.5g} m (paper {exp['e_max_published']})")
    assert e == pytest.approx(exp["e_max_published"], rel=exp["e_max_rtol"])
    assert runs["no_filter"]["torque_saturation_s"] > 0.5
    assert runs["no_filter"]["velocity_saturation_s"] > 0.5


def test_filter_e_max_and_bounds(paper_run):
    _, runs = paper_run
    exp = EXPECTED["filter"]
    r = runs["filter"]
    print(f"filter: e_max = {r['e_max']:.5g} m (paper {exp['e_max_published']})")
    assert r["e_max"] == pytest.approx(exp["e_max_published"], rel=exp["e_max_rtol"])
    assert r["torque_excess"] <= exp["torque_excess_max"] + exp["torque_tol"] * 15.0
    assert r["torque_saturation_s"] == 0.0
    assert r["accel_bound_violation"] <= exp["accel_bound_violation_max"]
    assert r["velocity_bound_excess_rel"] <= exp["velocity_bound_excess_rel_max"]
    assert r["infeasible_s"] == 0.0
    assert r["t_complete"] <= exp["t_complete_max"]
    assert r["finite"]


def test_filter_noise(paper_run):
    _, runs = paper_run
    exp = EXPECTED["filter_noise"]
    r = runs["filter_noise"]
    e = r["e_max_measured"]
    print(f"filter + noise: e_max against measured q = {e:.5g} m, against true q = {r['e_max']:.5g} m "
          f"(paper {exp['e_max_measured_published']})")
    f = exp["e_max_measured_factor"]
    assert exp["e_max_measured_published"] / f <= e <= exp["e_max_measured_published"] * f
    assert r["torque_excess"] <= exp["torque_excess_max"] + exp["torque_tol"] * 15.0
    assert r["accel_bound_violation"] <= exp["accel_bound_violation_max"]
    assert r["noise"] == {"q_pp": 0.02, "qdot_pp": 0.08, "kind": "uniform", "seed": 1, "nan_rate": 0.0}


def test_no_filter_noise_loses_the_path(paper_run):
    _, runs = paper_run
    assert runs["no_filter_noise"]["e_max"] >= EXPECTED["no_filter_noise"]["e_max_min"]


def test_filter_improves_on_baseline(paper_run):
    _, runs = paper_run
    assert runs["filter"]["e_max"] * 100 < runs["no_filter"]["e_max"]
    assert np.isfinite(runs["filter"]["realtime_factor"])
