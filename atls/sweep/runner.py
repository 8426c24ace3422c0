"""Running a sweep: the missing points on a backend, the table as runs finish, then statistics.

Every finished run goes into ``DIR/<experiment>/runs.parquet``, rewritten
atomically as runs finish, so an interrupted sweep keeps what it did and
``resume`` runs only what is missing (the new points of a grid that grew: more
seeds, more values); a resume into a table whose rows were run with other settings
(options, base noise, template run: each row's ``settings``) or written by an older
atls (``table_format`` in its metadata) is refused, so that a table never mixes two.
A killed sweep (SIGKILL) keeps every run that finished more than a second or two
before (:data:`WRITE_CAP_S`).  A run that raises, whose figures hold
NaN, or whose variant the config check refuses, is recorded (``status =
"failed"``, ``error``) and the sweep goes on.  Python warnings of a run go into
its ``warnings`` column, not onto the terminal.  At the end the statistics per
scaler and parameter values are written to ``stats.json`` (and printed), and
the plots to PNG files.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from atls.core.errors import ConfigError, GainWarning, OutputExists, UsageError, WriteError
from atls.experiment import interrupts
from atls.experiment.prepare import prepare
from atls.experiment.provenance import provenance
from atls.experiment.summary import json_safe
from atls.experiment.units import units_of
from atls.outputs.atomic import claimed, write_json
from atls.sim.gains import MIN_DAMPING, check_gains
from atls.sim.robots import InverseDynamics
from atls.sweep.backend import Backend, make_backend
from atls.sweep.grid import Sweep
from atls.sweep.plots import plot_files_in, sweep_plots
from atls.sweep.stats import compute_stats, format_stats
from atls.sweep.table import TABLE_FORMAT, TABLE_NAME, read_metadata, read_table, write_table
from atls.sweep.worker import JOB_KEY, SETTINGS_KEYS, Job, Jobs, as_jobs, job_of, settings

__all__ = ["SweepResult", "Progress", "run_sweep", "run_points", "output_dir", "spread", "progress_bar",
           "check_args", "check_resumable", "WRITE_CAP_S"]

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
        import pandas as pd  # deferred: pandas is heavy to import and only some calls need it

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
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(out_dir, exc.strerror or str(exc)) from None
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
    from tqdm.auto import tqdm  # deferred: tqdm is heavy to import and only some calls need it

    return tqdm(total=total, disable=not enabled or total == 0, file=err, unit="run", dynamic_ncols=True,
                mininterval=0.5 if getattr(err, "isatty", lambda: False)() else 30.0, desc=desc)


@dataclass
class Progress:
    """What :func:`run_points` did: runs finished now, of them failed, wall time, interrupted."""

    new: int
    failed: int
    wall_s: float
    interrupted: bool


WRITE_CAP_S = 1.0
"""The longest a finished run waits to be written to the table (beyond the write itself): a
sweep killed (SIGKILL, a crash) keeps every run that finished more than a second or two before."""


class _TableWriter:
    """Rewrites the table in a thread of its own, soon after runs finish: at most
    :data:`WRITE_CAP_S` after one finished, and not more often than the rewrite's cost allows (50
    times its last cost, so that rewriting takes at most 2 % of the time; the first write, which
    pays pyarrow's import, is not counted) nor than ``every_s``.  ``lock`` guards the rows."""

    def __init__(self, table: Path, rows, origin: dict, every_s: float) -> None:
        self.table, self._rows, self._origin, self._every_s = table, rows, origin, every_s
        self.lock = threading.Condition()
        self._dirty = self._stop = False
        self._last, self._interval = time.perf_counter(), 0.0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="atls-table-writer", daemon=True)
        self._thread.start()

    def changed(self) -> None:
        """Rows changed (call with :attr:`lock` held): write them soon."""
        self._dirty = True
        self.lock.notify()

    def _loop(self) -> None:
        first = True
        while True:
            with self.lock:
                self.lock.wait_for(lambda: self._dirty or self._stop)
                delay = self._last + self._interval - time.perf_counter()
                if delay > 0 and not self._stop:
                    self.lock.wait_for(lambda: self._stop, timeout=delay)
                if self._stop:
                    return
                rows, self._dirty = self._rows(), False
            t = time.perf_counter()
            try:
                write_table(self.table, rows, self._origin)
            except BaseException as exc:  # a full disk, say: the caller raises it
                self.error = exc
                return
            self._last = time.perf_counter()
            cost = 0.0 if first else self._last - t
            self._interval, first = max(self._every_s, min(WRITE_CAP_S, 50 * cost)), False

    def close(self) -> bool:
        """Stop writing (a write under way is finished first); whether rows are left unwritten (or the
        last write failed)."""
        with self.lock:
            self._stop = True
            self.lock.notify()
        self._thread.join()
        return self._dirty or self.error is not None


def _settings_of(jobs: Jobs) -> Callable[[dict], str | None]:
    """The settings (:func:`atls.sweep.worker.settings`) this sweep would give a row's run, by its
    job, scaler and whether it is noisy (``None``: a row of a job that is not in the sweep)."""
    by_name = as_jobs(jobs)
    cache: dict[tuple, str | None] = {}

    def of(row: dict) -> str | None:
        key = (row.get(JOB_KEY), row.get("scaler"), row.get("seed") is None)
        if key not in cache:
            try:
                job = job_of(by_name, row)
            except KeyError:
                job = None
            cache[key] = None if job is None else settings(job, {"scaler": row.get("scaler"), "seed": row.get("seed")})
        return cache[key]

    return of


def _changes(kept: str, now: str, scaler: str) -> list[str]:
    """What differs between two settings, named by the config key that sets each part."""
    a, b = json.loads(kept), json.loads(now)
    return [f"{SETTINGS_KEYS.get(k, k).format(scaler=scaler)}: {json.dumps(a.get(k), sort_keys=True)} in the table, "
            f"{json.dumps(b.get(k), sort_keys=True)} now" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def check_resumable(table: Path, kept: Iterable[dict], jobs: Jobs) -> None:
    """Refuse (ConfigError naming ``table``) to resume into a table of an older format, or whose rows
    were run with other settings than this sweep's would be (the options, the base noise, the
    template run): a table must never hold the runs of two settings.  The config hash (the base
    experiment) is checked where the table is opened."""
    kept = list(kept)
    if not kept:
        return
    fmt = read_metadata(table).get("table_format") if table.exists() else None
    if (fmt is not None and fmt != TABLE_FORMAT) or any(not r.get("settings") for r in kept):
        raise ConfigError(table, "", f"was written by {'a newer' if (fmt or 0) > TABLE_FORMAT else 'an older'} "
                          f"version of atls (table format {fmt or 1}, this one writes {TABLE_FORMAT}): its rows do "
                          "not record what this version checks and ranks by (the settings they were run with, the "
                          "interface check's figures), so it cannot be resumed; pass --force to start over (or --out "
                          "to write elsewhere)")
    expected = _settings_of(jobs)
    other = [(r, now) for r in kept if (now := expected(r)) is not None and r["settings"] != now]
    if other:
        r, now = other[0]
        what = "; ".join(_changes(r["settings"], now, str(r.get("scaler"))))
        raise ConfigError(table, "", f"holds {len(other)} run(s) made with other settings than this sweep's ({what}, "
                          f"run {r['run_id']!r}): resuming would mix both in one table; restore the settings, or pass "
                          "--force to start over (or --out to write elsewhere)")


def _retried(by_id: dict[str, dict], points: list[dict], grid: list[dict]) -> list[dict]:
    """``points`` and the points of the kept rows that failed for a reason not their own (``retry``):
    those rows are dropped from ``by_id`` and run again."""
    again = {rid for rid, r in by_id.items() if r.get("retry") and r.get("status") != "ok"}
    if not again:
        return points
    for rid in again:
        del by_id[rid]
    have = {p["run_id"] for p in points}
    return points + [p for p in grid if p["run_id"] in again and p["run_id"] not in have]


def _warn_gains(jobs: Jobs, points: list[dict]) -> None:
    """One :class:`~atls.core.errors.GainWarning` per variant of scaled gains (``kp_scale``, ``kv_scale``)
    among ``points`` whose sampled loop (8) is unstable or badly damped, before any run (the base
    gains were checked, and warned of, when the experiment was prepared)."""

    by_name = as_jobs(jobs) if jobs is not None else {}
    for name, job in by_name.items():
        mine = points if len(by_name) == 1 else [p for p in points if p.get(JOB_KEY) == name]
        scales = sorted({(p.get("kp_scale", 1.0), p.get("kv_scale", 1.0)) for p in mine} - {(1.0, 1.0)})
        if job is None or not scales:
            continue
        e = job.experiment
        with warnings.catch_warnings():  # the base gains' warning was given when the sweep started
            warnings.simplefilter("ignore")
            base = prepare(e, build_scalers=False)
        dynamics = InverseDynamics(base.robot)
        for kps, kvs in scales:
            kp, kv = [k * kps for k in e.kp], [k * kvs for k in e.kv]
            if not all(math.isfinite(k) for k in kp + kv):
                what = "has gains that are not finite numbers"
            else:
                with np.errstate(all="ignore"):
                    loop = check_gains(dynamics, base.path, kp, kv, e.sample_time)
                if not (loop.unstable or loop.badly_damped):
                    continue
                what = (f"is unstable (pole of modulus {loop.radius:.3g})" if loop.unstable else
                        f"is badly damped (damping ratio {loop.damping:.2g} < {MIN_DAMPING})")
                what += f" at x = {loop.x:.4g} of the path, mostly in joint {base.robot.joint_names[loop.joint]}"
            warnings.warn(f"{e.source}: sweep.kp_scale = {kps:g}, sweep.kv_scale = {kvs:g}: the sampled "
                          f"computed-torque loop (8) at T = {e.sample_time:g} s {what}: the runs of this variant "
                          "do not measure the scaler", GainWarning, stacklevel=2)


def run_points(backend: Backend, jobs: Jobs, points: list[dict], table: Path, by_id: dict[str, dict],
               grid: list[dict], origin: dict, *, progress: bool = True, err=None,
               write_every_s: float = 0.0, desc: str = "sweep") -> Progress:
    """Run ``points`` on ``backend``; each finished row goes into ``by_id`` and the table ``table``
    (every row of ``by_id``, in the order of the points of ``grid``; ``origin`` is the table's
    metadata, with :data:`~atls.sweep.table.TABLE_FORMAT` added) as runs finish.

    Before any run, the rows ``by_id`` holds (a resumed sweep's) are checked against ``jobs``
    (:func:`check_resumable`), those that failed for a reason not their own are run again, and
    the scaled gains of ``points`` are checked (:func:`_warn_gains`).  The table is rewritten by
    :class:`_TableWriter` at most :data:`WRITE_CAP_S` after a run finished (and at most every
    ``write_every_s``); at the end and when interrupted (Ctrl-C, SIGTERM) it holds every row
    (what the writer had not written yet is written then), and an interrupt returns with
    ``interrupted`` set instead of raising (also where the command's handler recorded an interrupt whose exception Python swallowed, :mod:`atls.experiment.interrupts`: then the caller
    publishes no statistics or report either)."""
    err = err or sys.stderr
    check_resumable(table, by_id.values(), jobs)
    points = _retried(by_id, points, grid)
    _warn_gains(jobs, points)
    origin = {**origin, "table_format": TABLE_FORMAT}
    order = {p["run_id"]: i for i, p in enumerate(grid)}

    def ordered() -> list[dict]:
        return sorted(by_id.values(), key=lambda r: (order.get(r["run_id"], len(order)), r["run_id"]))

    t0 = time.perf_counter()
    interrupted, new, failed_now = False, 0, 0
    bar = progress_bar(len(points), progress, err, desc)
    writer = _TableWriter(table, ordered, origin, write_every_s)
    try:
        rows_iter: Iterable[dict] = backend.rows(jobs, points) if points else ()
        for row in rows_iter:
            with writer.lock:
                by_id[row["run_id"]] = row
                writer.changed()
            if writer.error is not None:
                raise writer.error
            new += 1
            failed_now += row["status"] != "ok"
            bar.update(1)
            bar.set_postfix(failed=failed_now, refresh=False)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        unwritten = writer.close()
        bar.close()
        if unwritten or not table.exists():
            write_table(table, ordered(), origin)
    interrupted = interrupted or interrupts.requested()  # also one whose KeyboardInterrupt Python swallowed
    return Progress(new, failed_now, time.perf_counter() - t0, interrupted)


def run_sweep(sweep: Sweep, out_root: Path | str = "runs", *, workers: int | None = None, backend: str = "local",
              address: str | None = None, force: bool = False, resume: bool = False, limit: int | None = None,
              progress: bool = True, stream=None, err=None, report: bool = True,
              write_every_s: float = 0.0) -> SweepResult:
    """Run the missing points of ``sweep``, write the table as runs finish (:func:`run_points`); then
    statistics and plots."""
    stream, err = stream or sys.stdout, err or sys.stderr
    check_args(backend, address, workers, limit)
    out_dir = output_dir(sweep, Path(out_root))
    with claimed(out_dir):  # another atls process writing there is refused before any work
        base = prepare(sweep.experiment, build_scalers=False)  # a bad base config stops here, before any run
        e_unit = units_of(base.robot, base.path).q
        chosen = make_backend(backend, workers, address)
        table, kept = _open_table(sweep, out_dir, force, resume)
        by_id = {r["run_id"]: r for r in kept}
        to_run = spread([p for p in sweep.points if p["run_id"] not in by_id], limit)
        if report:
            already = sum(1 for p in sweep.points if p["run_id"] in by_id)
            print(f"sweep {sweep.experiment.name}: {len(sweep.points)} runs ({already} done before, {len(to_run)} "
                  f"to run now) on {chosen.describe()}; table {table}", file=stream, flush=True)
        origin = {"experiment": sweep.experiment.name, "config": str(sweep.experiment.source),
                  **provenance(sweep.experiment)}
        done = run_points(chosen, Job.of(sweep), to_run, table, by_id, list(sweep.points), origin, progress=progress,
                          err=err, write_every_s=write_every_s)
        interrupted, new, wall = done.interrupted, done.new, done.wall_s
        rows = [by_id[p["run_id"]] for p in sweep.points if p["run_id"] in by_id]
        if interrupted:
            print(f"interrupted: {len(rows)} of {len(sweep.points)} runs are in {table}; `--resume` runs the rest",
                  file=err)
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
