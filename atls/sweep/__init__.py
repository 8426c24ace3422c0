"""Sweeps: Monte-Carlo noise robustness and parameter grids, on all local cores or on a Ray cluster.

* :mod:`atls.sweep.parameters` the parameters a sweep can vary, each declared once;
* :mod:`atls.sweep.grid` the ``[sweep]`` section turned into grid points;
* :mod:`atls.sweep.worker` one point: its variant, its run, its table row;
* :mod:`atls.sweep.backend` the backend interface, with :mod:`~atls.sweep.local`
  (a process pool) and :mod:`~atls.sweep.raycluster` (Ray tasks) behind it;
* :mod:`atls.sweep.table` the Parquet table; :mod:`atls.sweep.stats` and
  :mod:`atls.sweep.plots` what is made of it;
* :mod:`atls.sweep.runner` the sweep itself; :mod:`atls.sweep.command` ``atls sweep``.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "KEYS": "grid", "Sweep": "grid", "load_sweep": "grid", "parse_sweep": "grid", "run_id": "grid",
    "GRID_ORDER": "parameters", "PARAMETERS": "parameters", "Parameter": "parameters",
    "SweepResult": "runner", "run_sweep": "runner", "compute_stats": "stats", "format_stats": "stats",
    "TIMING_COLUMNS": "table", "read_table": "table", "write_table": "table", "Job": "worker", "execute": "worker",
    "RAY_INSTALL": "raycluster",
}
"""Where each public name lives (imported on first use: the command line's parser, which reads
``atls.sweep.command``, does not load pyarrow and the backends)."""

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'atls.sweep' has no attribute {name!r}")
    return getattr(importlib.import_module(f"atls.sweep.{_WHERE[name]}"), name)
