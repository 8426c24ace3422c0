"""``atls bench``: the whole benchmark in one command, one report a reader opens in a browser.

* :mod:`atls.bench.suite` the ``[suite]`` file (experiments, scalers, seeds);
* :mod:`atls.bench.plan` the suite as sweep grids, one per experiment, one list of points;
* :mod:`atls.bench.runfigures` what a noise-free run's row carries beyond its metrics;
* :mod:`atls.bench.rules` interface limits and bounds crossed, the path lost, the ranking;
* :mod:`atls.bench.failures` a scaler's failures in words;
* :mod:`atls.bench.leaderboard` the leaderboard from the table;
* :mod:`atls.bench.replay` the noise-free runs again, for the figures, checked against the table;
* :mod:`atls.bench.figures` and :mod:`atls.bench.report` the report's figures and page;
* :mod:`atls.bench.outputs` the folder: the resumable table, the report published at once;
* :mod:`atls.bench.runner` the bench itself; :mod:`atls.bench.command` ``atls bench``.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "COLUMNS": "leaderboard", "ExperimentInfo": "leaderboard", "Leaderboard": "leaderboard",
    "build_leaderboard": "leaderboard", "Plan": "plan", "plan": "plan", "PATH_LOST_FRACTION": "rules",
    "RULE": "rules", "TIERS": "rules", "TORQUE_CROSS_TOL": "rules", "BenchResult": "runner",
    "BenchInterrupted": "runner", "format_ranking": "runner", "run_bench": "runner", "DEFAULT_SUITE": "suite", "Suite": "suite",
    "is_suite_file": "suite", "load_suite": "suite", "parse_suite": "suite",
}
"""Where each public name lives (imported on first use: ``atls --help`` stays light)."""

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'atls.bench' has no attribute {name!r}")
    return getattr(importlib.import_module(f"atls.bench.{_WHERE[name]}"), name)
