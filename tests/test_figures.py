"""The paper's Figs. 5-9 as PNG files: written when their runs are there, skipped when not."""

from __future__ import annotations

from pathlib import Path

import dataclasses
import os

import numpy as np
import pytest
from matplotlib.image import imread

from atls.experiment.config import load_experiment
from atls.outputs.figures import FIGURE_FILES, paper_figures, select_runs
from atls.experiment.prepare import prepare
from atls.experiment.run import run

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def experiment():
    e = dataclasses.replace(load_experiment("paper_cartesian"), duration=1.0)
    s = prepare(e)
    return e, s, {spec.name: run(s, spec) for spec in e.runs}


def _check_png(path):
    assert path.is_file() and path.stat().st_size > 20_000
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 600
    assert float(np.std(img[..., :3])) > 0.02  # not a blank page


def test_all_figures_with_all_runs(experiment, tmp_path):
    _, s, runs = experiment
    written = paper_figures(tmp_path, list(runs.values()), s)
    assert [p.name for p in written] == list(FIGURE_FILES.values())
    for p in written:
        _check_png(p)
    assert sorted(os.listdir(tmp_path)) == sorted(FIGURE_FILES.values())  # no temporary files left


def test_figures_without_noise_runs(experiment, tmp_path):
    _, s, runs = experiment
    written = paper_figures(tmp_path, [runs["no_filter"], runs["filter"]], s)
    assert {p.name for p in written} == {FIGURE_FILES[k] for k in ("fig5", "fig6", "fig7")}
    assert not (tmp_path / FIGURE_FILES["fig8"]).exists()
    assert not (tmp_path / FIGURE_FILES["fig9"]).exists()


def test_figures_need_their_runs(experiment, tmp_path):
    _, s, runs = experiment
    assert paper_figures(tmp_path / "none", [], s) == []
    only_filter = paper_figures(tmp_path / "f", [runs["filter"]], s)
    assert {p.name for p in only_filter} == {FIGURE_FILES["fig6"], FIGURE_FILES["fig7"]}
    # Fig. 8 needs both noisy runs; Fig. 9 the noisy filter run alone
    one_noisy = paper_figures(tmp_path / "n", [runs["filter_noise"]], s)
    assert {p.name for p in one_noisy} == {FIGURE_FILES["fig9"]}
    both = paper_figures(tmp_path / "nn", [runs["no_filter_noise"], runs["filter_noise"]], s)
    assert {p.name for p in both} == {FIGURE_FILES["fig8"], FIGURE_FILES["fig9"]}
    _check_png(tmp_path / "nn" / FIGURE_FILES["fig8"])


def test_select_runs_by_scaler_and_noise(experiment):
    _, _, runs = experiment
    picked = select_runs(list(runs.values())[::-1])
    assert {k: v.spec.name for k, v in picked.items()} == {
        "no_filter": "no_filter", "filter": "filter",
        "no_filter_noise": "no_filter_noise", "filter_noise": "filter_noise",
    }


def test_infinite_bounds_are_drawn(experiment, tmp_path):
    """U bounds of +-inf (Gamma' = 0) and NaN samples do not break the figure."""
    _, s, runs = experiment
    f = runs["filter"]
    log = f.log
    saved = log.table.copy()
    try:
        log.table[100:200, log.column("u_max")] = np.inf
        log.table[100:200, log.column("u_min")] = -np.inf
        log.table[300:310, log.column("v_max")] = np.inf
        written = paper_figures(tmp_path, [f], s)
    finally:
        log.table[:] = saved
    assert len(written) == 2
    for p in written:
        _check_png(p)


def test_labels_say_what_is_drawn(experiment):
    """Fig. 6(c) and Fig. 8 name the torque they show (the command (8), before saturation)."""
    from atls.outputs.figures import make_paper_figures

    _, s, runs = experiment
    figs = make_paper_figures(list(runs.values()), s)
    torque_axes = figs["fig6"].axes[2]
    assert torque_axes.get_ylabel().startswith("commanded torque (8) [N]")
    assert "before saturation" in torque_axes.get_ylabel()
    assert "command (8)" in figs["fig8"].get_suptitle()
    assert figs["fig6"].axes[0].get_ylabel() == "ẋ [rad/s]"  # the path's unit, not "path units"


def test_overlay_axes_in_units_and_r_above_the_runs(experiment):
    from atls.outputs.overlay import make_overlay_figure

    _, s, runs = experiment
    results = [runs["no_filter"], runs["filter"]]
    fig = make_overlay_figure(results, s)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "x, r [rad]"
    assert fig.axes[1].get_ylabel() == "ẋ [rad/s]" and fig.axes[2].get_ylabel() == "‖q_d − q‖ [m]"
    assert not any("path units" in a.get_ylabel() for a in fig.axes)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    r = lines["r(t) (nominal)"]
    assert all(r.get_zorder() > lines[res.spec.name].get_zorder() for res in results)
