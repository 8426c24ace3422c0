"""The noise-free runs again, in this process, for the report's figures and recordings.

The table holds figures, not logs; the small multiples and the ``.rrd`` need the
logs.  :func:`replay_experiment` runs each noise-free point of an experiment again
with the very code the workers ran (:func:`atls.sweep.worker.execute_with_result`,
the same variant, spec and options; not the runs the table holds as failed) and checks that every figure of the new row
equals the table's (runs are deterministic: a run depends only on its experiment,
template and point); the columns that measure the machine (wall time, real-time
factor, compute time per cycle, precompute time) are left out of the check.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from atls.experiment.compare import run_name
from atls.sweep.table import TIMING_COLUMNS
from atls.sweep.worker import execute_with_result

__all__ = ["Replay", "replay_experiment", "MACHINE_COLUMNS", "row_mismatches"]

MACHINE_COLUMNS = frozenset({*TIMING_COLUMNS, "compute_us_median", "compute_us_p99", "precompute_s", "warnings"})
"""Columns that depend on the machine and its load, not on the run: not compared."""


@dataclass
class Replay:
    """One experiment's noise-free runs again: the results (run names made the scalers'), their
    scalers, and what differed from the table."""

    results: list = field(default_factory=list)
    scalers: list[str] = field(default_factory=list)
    mismatches: list[str] = field(default_factory=list)

    @property
    def reproduced(self) -> bool:
        return not self.mismatches


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def row_mismatches(new: dict[str, Any], old: dict[str, Any]) -> list[str]:
    """The columns (but :data:`MACHINE_COLUMNS`) whose values differ between two rows of one run."""
    keys = (set(new) | set(old)) - MACHINE_COLUMNS
    return sorted(k for k in keys if not _same(new.get(k), old.get(k)))


def replay_experiment(plan, name: str, table_rows: dict[str, dict]) -> Replay:
    """Run the noise-free points of experiment ``name`` again (see the module text)."""
    job = plan.jobs[name]
    out = Replay()
    for p in plan.nominal(name):
        old = table_rows.get(p["run_id"])
        if old is not None and old.get("status") != "ok":
            continue  # a failed run has no log to show, and one that killed its worker would kill this process
        row, result = execute_with_result(job, p)
        if old is not None:
            diff = row_mismatches(row, old)
            if diff:
                shown = ", ".join(f"{k} {old.get(k)!r} -> {row.get(k)!r}" for k in diff[:4])
                out.mismatches.append(f"{p['scaler']}: {shown}" + (" ..." if len(diff) > 4 else ""))
        if result is not None:
            spec = dataclasses.replace(result.spec, name=run_name(p["scaler"]))
            out.results.append(dataclasses.replace(result, spec=spec))
            out.scalers.append(p["scaler"])
    return out
