"""Running a sweep: the missing points on a backend, the table as runs finish, then statistics.

Every finished run goes into ``DIR/<experiment>/runs.parquet``, rewritten
atomically as runs finish, so an interrupted sweep keeps what it did and
``resume`` runs only what is missing.  A run that raises, whose figures hold
NaN, or whose variant the config check refuses, is recorded (``status =
"failed"``, ``error``) and the sweep goes on.  Python warnings of a run go into
its ``warnings`` column, not onto the terminal.  At the end the statistics per
scaler and parameter values are written to ``stats.json`` (and printed), and
the plots to PNG files.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from atls import interrupts
from atls.errors import ConfigError, OutputExists, UsageError
from atls.outputs import write_json
from atls.summary import json_safe
from atls.sweep.backend import Backend, make_backend
from atls.sweep.grid import Sweep
from atls.sweep.plots import plot_files_in, sweep_plots
from atls.sweep.stats import compute_stats, format_stats
from atls.sweep.table import TABLE_NAME, read_table, write_table
from atls.sweep.worker import Job, Jobs

__all__ = ["SweepResult", "Progress", "run_sweep", "run_points", "output_dir", "spread", "progress_bar",
           "check_args"]

_PHI = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass
class SweepResult:
    out_dir: Path
    table: Path
    rows: list[dict]          # this sweep's rows, in grid order
    new_runs: int
    wall_s: float
    stats: dict | None
    files: list[Path]
    interrupted: bool = False

    def frame(self):
        """This sweep's rows as a pandas DataFrame (the table's columns)."""
        import pandas as pd

        return pd.DataFrame(self.rows)

    @property
    def failed(self) -> int:
        """Runs of the sweep recorded as failed (this invocation's and earlier ones')."""
        return sum(1 for r in self.rows if r.get("status") != "ok")


def output_dir(sweep: Sweep, out_root: Path) -> Path:
    return Path(out_root) / sweep.experiment.name


def spread(points: list[dict], limit: int | None) -> list[dict]:
    """At most ``limit`` of ``points``, spread over the grid: the lowest seed ranks first, and within
    a rank the cells in a low-discrepancy order (so that every scaler and parameter value is reached
    long before the grid's own order would)."""
    if limit is None or limit >= len(points):
        return list(points)
    ranked: dict[int, list[dict]] = {}
    for p in points:
        ranked.setdefault(p.get("_seed_rank", 0), []).append(p)
    order = []
    for rank in sorted(ranked):
        cells = ranked[rank]
        order += [cells[i] for i in sorted(range(len(cells)), key=lambda i: ((i * _PHI) % 1.0, i))]
    return order[:limit]


def check_args(backend: str, address: str | None, workers: int | None, limit: int | None = None,
               command: str = "atls sweep") -> None:
    """The backend options of ``command``, checked (a usage error names the option)."""
    if backend not in ("local", "ray"):
        raise UsageError(command, "--backend", f"must be 'local' or 'ray', got {backend!r}")
    if address and backend != "ray":
        raise UsageError(command, "--address", "is for --backend ray")
    if workers is not None and workers < 1:
        raise UsageError(command, "--workers", f"must be >= 1, got {workers}")
    if limit is not None and limit < 0:
        raise UsageError(command, "--limit", f"must be >= 0, got {limit}")


def _open_table(sweep: Sweep, out_dir: Path, force: bool, resume: bool) -> tuple[Path, list[dict]]:
    """The table to write, and the rows an earlier sweep left in it (``resume``)."""
    existing = [n for n in (TABLE_NAME, "stats.json") if (out_dir / n).exists()]
    if existing and not (force or resume):
        raise OutputExists(f"{out_dir} already holds {', '.join(existing)} from an earlier sweep; pass --resume to "
                           "run only what is missing, --force to start over, or --out to write elsewhere")
    if force and not resume:
        for p in [out_dir / TABLE_NAME, out_dir / "stats.json", *plot_files_in(out_dir)]:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    out_dir.mkdir(parents=True, exist_ok=True)
    table = out_dir / TABLE_NAME
    kept = read_table(table) if resume and table.exists() else []
    other = sorted({r.get("config_hash") for r in kept} - {sweep.config_hash} - {None})
    if other:
        raise ConfigError(table, "", f"was written for a different experiment (config {other[0]}, now "
                          f"{sweep.config_hash}): the base config changed; pass --force to start over "
                          "(or --out to write elsewhere)")
    return table, kept


def progress_bar(total: int, enabled: bool, err, desc: str = "sweep"):
    """The tqdm bar of the runs of this invocation (done, failed, time left); it works in notebooks too."""
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not enabled or total == 0, file=err, unit="run", dynamic_ncols=True,
                mininterval=0.5 if getattr(err, "isatty", lambda: False)() else 30.0, desc=desc)


@dataclass
class Progress:
    """What :func:`run_points` did: runs finished now, of them failed, wall time, interrupted."""

    new: int
    failed: int
    wall_s: float
    interrupted: bool


def run_points(backend: Backend, jobs: Jobs, points: list[dict], table: Path, by_id: dict[str, dict],
               grid: list[dict], origin: dict, *, progress: bool = True, err=None,
               write_every_s: float = 0.0, desc: str = "sweep") -> Progress:
    """Run ``points`` on ``backend``; each finished row goes into ``by_id`` and the table ``table``
    (every row of ``by_id``, in the order of the points of ``grid``; ``origin`` is the table's
    metadata) as runs finish.

    The table is rewritten after every finished run, except that rewriting takes at most 2 % of
    the time (a table of thousands of rows is rewritten every second or two) and at most every
    ``write_every_s``; it is always written at the end and when interrupted (Ctrl-C, SIGTERM),
    which returns with ``interrupted`` set instead of raising (also where the command's handler
    recorded an interrupt whose exception Python swallowed, :mod:`atls.interrupts`: then the caller
    publishes no statistics or report either)."""
    err = err or sys.stderr
    order = {p["run_id"]: i for i, p in enumerate(grid)}

    def ordered() -> list[dict]:
        return sorted(by_id.values(), key=lambda r: (order.get(r["run_id"], len(order)), r["run_id"]))

    t0 = time.perf_counter()
    interrupted, new, failed_now = False, 0, 0
    last_write = write_cost = 0.0
    bar = progress_bar(len(points), progress, err, desc)
    try:
        rows_iter: Iterable[dict] = backend.rows(jobs, points) if points else ()
        for row in rows_iter:
            by_id[row["run_id"]] = row
            new += 1
            failed_now += row["status"] != "ok"
            bar.update(1)
            bar.set_postfix(failed=failed_now, refresh=False)
            now = time.perf_counter()
            if now - last_write >= max(write_every_s, 50 * write_cost):
                write_table(table, ordered(), origin)
                last_write = time.perf_counter()
                write_cost = last_write - now
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if new or not table.exists():
            write_table(table, ordered(), origin)
    interrupted = interrupted or interrupts.requested()  # also one whose KeyboardInterrupt Python swallowed
    return Progress(new, failed_now, time.perf_counter() - t0, interrupted)


def run_sweep(sweep: Sweep, out_root: Path | str = "runs", *, workers: int | None = None, backend: str = "local",
              address: str | None = None, force: bool = False, resume: bool = False, limit: int | None = None,
              progress: bool = True, stream=None, err=None, report: bool = True,
              write_every_s: float = 0.0) -> SweepResult:
    """Run the missing points of ``sweep``, write the table as runs finish (:func:`run_points`); then
    statistics and plots."""
    from atls.prepare import prepare
    from atls.provenance import provenance
    from atls.units import units_of

    stream, err = stream or sys.stdout, err or sys.stderr
    check_args(backend, address, workers, limit)
    base = prepare(sweep.experiment, build_scalers=False)  # a bad base config stops here, before any run
    e_unit = units_of(base.robot, base.path).q
    chosen = make_backend(backend, workers, address)
    out_dir = output_dir(sweep, Path(out_root))
    table, kept = _open_table(sweep, out_dir, force, resume)
    by_id = {r["run_id"]: r for r in kept}
    to_run = spread([p for p in sweep.points if p["run_id"] not in by_id], limit)
    if report:
        already = sum(1 for p in sweep.points if p["run_id"] in by_id)
        print(f"sweep {sweep.experiment.name}: {len(sweep.points)} runs ({already} done before, {len(to_run)} to run "
              f"now) on {chosen.describe()}; table {table}", file=stream, flush=True)
    origin = {"experiment": sweep.experiment.name, "config": str(sweep.experiment.source), **provenance(sweep.experiment)}
    done = run_points(chosen, Job.of(sweep), to_run, table, by_id, list(sweep.points), origin, progress=progress,
                      err=err, write_every_s=write_every_s)
    interrupted, new, wall = done.interrupted, done.new, done.wall_s
    rows = [by_id[p["run_id"]] for p in sweep.points if p["run_id"] in by_id]
    if interrupted:
        print(f"interrupted: {len(rows)} of {len(sweep.points)} runs are in {table}; `--resume` runs the rest", file=err)
        return SweepResult(out_dir, table, rows, new, wall, None, [table], interrupted=True)
    stats = compute_stats(sweep, rows, e_unit)
    stats.update(origin, wall_s_this_session=wall)
    write_json(out_dir / "stats.json", json_safe(stats))
    files = ([table] if new else []) + [out_dir / "stats.json"] + sweep_plots(out_dir, sweep, rows, e_unit)
    if report:
        print(format_stats(stats), file=stream)
        rate = f" ({60 * new / wall:.1f} runs/min)" if new and wall > 0 else ""
        print(f"{new} runs in {wall:.1f} s{rate}; wrote " + ", ".join(str(p) for p in files), file=stream)
    return SweepResult(out_dir, table, rows, new, wall, stats, files)
