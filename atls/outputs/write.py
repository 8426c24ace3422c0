"""The files of ``atls run`` and ``atls compare``: their names, and writing them (the recording, the
figures, then ``summary.json``) into a folder that :func:`atls.outputs.atomic.staged` publishes."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from atls.experiment.summary import json_safe
from atls.outputs.atomic import write_json
from atls.outputs.figures import FIGURE_FILES, paper_figures
from atls.outputs.overlay import overlay_figure
from atls.outputs.recording import record_experiment

__all__ = ["run_output_names", "compare_output_names", "write_run_outputs", "write_compare_outputs"]


def run_output_names(experiment) -> list[str]:
    return ["summary.json", f"{experiment.name}.rrd", *FIGURE_FILES.values()]


def compare_output_names(experiment) -> list[str]:
    return ["summary.json", f"{experiment.name}_compare.rrd", "compare_overlay.png"]


def write_run_outputs(out_dir: Path, prepared, results: Sequence, summary: dict, *, figures: bool = True,
                      recording: bool = True) -> list[Path]:
    """``atls run``'s files: the recording, the paper figures, then summary.json (last: when it is
    there, the files beside it are this run's).  Returns the files written, summary first."""
    written: list[Path] = []
    if recording:
        rrd = Path(out_dir) / f"{prepared.experiment.name}.rrd"
        record_experiment(rrd, prepared.experiment.name, results, prepared)
        written.append(rrd)
    if figures:
        written += paper_figures(out_dir, results, prepared)
    write_json(Path(out_dir) / "summary.json", json_safe(summary))
    return [Path(out_dir) / "summary.json", *written]


def write_compare_outputs(out_dir: Path, comparison, summary: dict, *, figures: bool = True,
                          recording: bool = True) -> list[Path]:
    """``atls compare``'s files: summary.json, one recording of every scaler's run, the overlay."""
    prepared, results = comparison.prepared, comparison.results
    write_json(Path(out_dir) / "summary.json", json_safe(summary))
    written = [Path(out_dir) / "summary.json"]
    if recording and results:
        rrd = Path(out_dir) / f"{prepared.experiment.name}_compare.rrd"
        record_experiment(rrd, f"{prepared.experiment.name}_compare", results, prepared)
        written.append(rrd)
    if figures and results:
        written.append(overlay_figure(Path(out_dir) / "compare_overlay.png", results, prepared))
    return written
