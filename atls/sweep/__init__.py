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

from atls.sweep.grid import KEYS, Sweep, load_sweep, parse_sweep, run_id
from atls.sweep.parameters import GRID_ORDER, PARAMETERS, Parameter
from atls.sweep.runner import SweepResult, run_sweep
from atls.sweep.stats import compute_stats, format_stats
from atls.sweep.table import TIMING_COLUMNS, read_table, write_table
from atls.sweep.worker import Job, execute

__all__ = ["KEYS", "Sweep", "load_sweep", "parse_sweep", "run_id", "GRID_ORDER", "PARAMETERS", "Parameter",
           "SweepResult", "run_sweep", "compute_stats", "format_stats", "TIMING_COLUMNS", "read_table",
           "write_table", "Job", "execute"]
