"""Sweeps: Monte-Carlo noise robustness and parameter grids, on all local cores or on a Ray cluster.

A ``[sweep]`` section of an experiment config names the ``[[run]]`` it varies
(``run``, default: the first run with noise, else the first run) and the values
of each parameter; the parameters combine as a grid::

    [sweep]
    run = "filter_noise"                   # the template run
    seeds = 100                            # noise seeds 1..100, or a list [1, 7, 9]
    noise_scale = [0.5, 1.0, 2.0, 4.0]     # x the template's q_pp and qdot_pp (0: no noise)
    scaler = ["none", "atls"]              # default: the template's scaler
    tau_scale = [1.0]                      # x the torque bounds (6) (and the motors' ranges)
    qdot_scale = [1.0]                     # x the joint-velocity bounds (7)
    kp_scale = [1.0]                       # x the controller's kp
    kv_scale = [1.0]                       # x the controller's kv
    mass_scale = [1.0]                     # model mismatch: x the KBE's and controller's masses
    friction_scale = [1.0]                 #   and friction; the plant keeps the true ones
    noise = { kind = "uniform", q_pp = 2e-2, qdot_pp = 8e-2 }   # optional: the base noise
    options.atls = { torque_margin = 0.0 } # optional: options per scaler

    [[sweep.also]]                         # more grids: the main one with these keys replaced
    noise_scale = [1.0]
    mass_scale = [0.8, 1.2]

A value may be one number (or name) or a non-empty list of distinct ones.  The
template run's options go to the runs of its own scaler; ``options.<scaler>``
adds to (or sets) the options of any scaler swept.  A run without noise (zero
amplitude) is the same for every seed, so it is run once, with seed ``None``.

``atls sweep CONFIG`` runs every grid point (seeds outermost, so a partial
sweep, ``--limit``, covers every cell with fewer seeds) in worker processes
(``--backend local``: a spawn-context process pool of ``--workers`` processes,
default all cores) or as Ray tasks (``--backend ray``, a local Ray instance or
the cluster at ``--address``).  A run's result depends only on its parameters
and seed: each worker builds the run from the experiment and the parameters
alone.  Every finished run goes into ``DIR/<experiment>/runs.parquet`` (CSV
where pyarrow is missing), rewritten atomically as runs finish, so an
interrupted sweep keeps what it did and ``--resume`` runs only what is missing.
A run that raises, or whose figures hold NaN, is recorded (``status`` =
``failed``, ``error``) and the sweep goes on; a worker process that dies is
replaced and its runs tried again.  Python warnings of a run go into its
``warnings`` column, not onto the terminal.  At the end the statistics per
scaler and parameter values are printed and written to ``stats.json``, and the
plots to PNG files (see :mod:`atls.sweep_stats`).

``--backend ray --address ADDR`` ships the project folder to the cluster as
Ray's working directory (without .git, virtual environments and outputs); the
nodes need the project's dependencies installed.  The motors' ctrlrange and
forcerange scale with ``tau_scale``, so the plant can apply what the scaled
bounds allow.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import os
import sys
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from atls.config import ConfigError, Experiment, RunSpec, _noise, check_scaler_options, load_experiment
from atls.noise import NoiseSpec
from atls.outputs import OutputExists, atomic_path, write_json

__all__ = ["Sweep", "SweepResult", "PARAMETERS", "parse_sweep", "load_sweep", "run_sweep",
           "read_table", "write_table", "configure_parser", "command", "TIMING_COLUMNS"]

# name -> (default, lower bound, whether the bound itself is allowed)
SCALE_PARAMETERS: dict[str, tuple[float, float, bool]] = {
    "noise_scale": (1.0, 0.0, True),
    "tau_scale": (1.0, 0.0, False),
    "qdot_scale": (1.0, 0.0, False),
    "kp_scale": (1.0, 0.0, False),
    "kv_scale": (1.0, 0.0, False),
    "mass_scale": (1.0, 0.0, False),
    "friction_scale": (1.0, 0.0, True),
}
PARAMETERS = ("seeds", "scaler", *SCALE_PARAMETERS)
"""The parameters a sweep may vary (``seeds`` gives the ``seed`` column)."""
GRID_ORDER = ("scaler", "noise_scale", "mass_scale", "friction_scale", "tau_scale", "qdot_scale",
              "kp_scale", "kv_scale")
"""The swept columns of a run, besides ``seed``, in the order of the grid (and of run ids)."""
TIMING_COLUMNS = ("wall_s", "realtime_factor")
"""Columns that depend on the machine, not on the run's parameters."""
TABLE_NAMES = ("runs.parquet", "runs.csv")


# --- the sweep section -----------------------------------------------------------


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the experiment, its template run, and the grid points in order."""

    experiment: Experiment
    base: RunSpec
    base_noise: NoiseSpec | None
    points: tuple[dict[str, Any], ...]
    options: dict[str, dict[str, Any]]
    config_hash: str

    @property
    def varied(self) -> tuple[str, ...]:
        """The swept columns (besides ``seed``) that take more than one value."""
        return tuple(k for k in GRID_ORDER if len({p[k] for p in self.points}) > 1)

    def limited(self, seeds: int | None) -> "Sweep":
        """The same sweep with only the first ``seeds`` seeds of every grid."""
        if seeds is None:
            return self
        return dataclasses.replace(self, points=tuple(p for p in self.points if p["_seed_rank"] < seeds))


def run_id(p: dict[str, Any]) -> str:
    return "|".join([f"seed={p['seed']}"] + [f"{k}={p[k]!r}" if k != "scaler" else f"scaler={p[k]}"
                                              for k in GRID_ORDER])


def _values(file: Path, key: str, v: Any, kind: str, lo: float = 0.0, lo_ok: bool = True) -> list:
    vals = v if isinstance(v, list) else [v]
    if not vals:
        raise ConfigError(file, key, "must not be an empty list")
    out = []
    for x in vals:
        if kind == "str":
            if not isinstance(x, str) or not x:
                raise ConfigError(file, key, f"must be a name or a list of names, got {x!r}")
        else:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ConfigError(file, key, f"must be a finite number or a list of them, got {x!r}")
            x = float(x)
            if x < lo or (x == lo and not lo_ok):
                raise ConfigError(file, key, f"every value must be {'>=' if lo_ok else '>'} {lo:g}, got {x:g}")
        if x in out:
            raise ConfigError(file, key, f"lists {x!r} twice")
        out.append(x)
    return out


def _seeds(file: Path, key: str, v: Any) -> list[int]:
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise ConfigError(file, key, f"a count of seeds must be >= 1, got {v}")
        return list(range(1, v + 1))
    if isinstance(v, list):
        if not v:
            raise ConfigError(file, key, "must not be an empty list")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
            raise ConfigError(file, key, f"must be a list of integers >= 0, got {v!r}")
        if len(set(v)) != len(v):
            raise ConfigError(file, key, f"lists a seed twice: {v!r}")
        return list(v)
    raise ConfigError(file, key, f"must be a count (seeds 1..N) or a list of seeds, got {v!r}")


def _grid(file: Path, table: dict, prefix: str, defaults: dict[str, list], known_scalers: list[str]) -> dict[str, list]:
    grid = {k: list(v) for k, v in defaults.items()}
    for k, v in table.items():
        key = f"{prefix}.{k}"
        if k == "seeds":
            grid["seeds"] = _seeds(file, key, v)
        elif k == "scaler":
            vals = _values(file, key, v, "str")
            for s in vals:
                if s not in known_scalers:
                    raise ConfigError(file, key, f"unknown scaler {s!r}; known: {', '.join(known_scalers)}")
            grid["scaler"] = vals
        elif k in SCALE_PARAMETERS:
            _, lo, lo_ok = SCALE_PARAMETERS[k]
            grid[k] = _values(file, key, v, "float", lo, lo_ok)
        else:
            raise ConfigError(file, key, f"unknown sweep parameter; known: {', '.join(PARAMETERS)}")
    return grid


def _options(file: Path, v: Any, known_scalers: list[str]) -> dict[str, dict[str, Any]]:

    if not isinstance(v, dict):
        raise ConfigError(file, "sweep.options", "must be a table of tables, like options.atls = { torque_margin = 0.1 }")
    out = {}
    for name, opts in v.items():
        key = f"sweep.options.{name}"
        if name not in known_scalers:
            raise ConfigError(file, key, f"unknown scaler {name!r}; known: {', '.join(known_scalers)}")
        if not isinstance(opts, dict):
            raise ConfigError(file, key, f"must be a table, got {opts!r}")
        out[name] = check_scaler_options(file, key, name, opts)
    return out


def config_hash(experiment: Experiment) -> str:
    """A fingerprint of everything but the ``[sweep]`` section (and the model file's bytes)."""
    doc = {k: v for k, v in experiment.raw.items() if k not in ("sweep", "expected")}
    h = hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode())
    with contextlib.suppress(OSError):
        h.update(Path(experiment.model).read_bytes())
    return h.hexdigest()[:16]


def parse_sweep(experiment: Experiment) -> Sweep:
    """Validate ``experiment.raw["sweep"]`` into the grid points; raise ConfigError when it is invalid."""
    from atls import scalers

    file = experiment.source
    table = experiment.raw.get("sweep")
    if table is None:
        raise ConfigError(file, "sweep", "missing section: `atls sweep` needs a [sweep] table")
    if not isinstance(table, dict):
        raise ConfigError(file, "sweep", "must be a table")
    table = dict(table)
    known = scalers.names()

    run_name = table.pop("run", None)
    if run_name is None:
        noisy = [r for r in experiment.runs if r.noise is not None]
        base = (noisy or list(experiment.runs))[0]
    else:
        if not isinstance(run_name, str):
            raise ConfigError(file, "sweep.run", f"must be the name of a [[run]], got {run_name!r}")
        try:
            base = experiment.run(run_name)
        except KeyError:
            raise ConfigError(file, "sweep.run", f"no [[run]] named {run_name!r}; runs: "
                              + ", ".join(r.name for r in experiment.runs)) from None
    base_noise = base.noise
    if "noise" in table:
        base_noise = _noise(file, table.pop("noise"), "sweep.noise")
    options = _options(file, table.pop("options"), known) if "options" in table else {}
    also = table.pop("also", [])
    if isinstance(also, dict):
        also = [also]
    if not isinstance(also, list) or not all(isinstance(a, dict) for a in also):
        raise ConfigError(file, "sweep.also", "must be tables: [[sweep.also]] with parameters to replace")

    defaults: dict[str, list] = {"seeds": [base_noise.seed] if base_noise is not None else [0],
                                 "scaler": [base.scaler]}
    defaults.update({k: [d] for k, (d, _, _) in SCALE_PARAMETERS.items()})
    main = _grid(file, table, "sweep", defaults, known)
    grids = [main] + [_grid(file, a, f"sweep.also[{i}]", main, known) for i, a in enumerate(also)]
    if base_noise is None or base_noise.q_pp == 0 and base_noise.qdot_pp == 0 and base_noise.nan_rate == 0:
        for i, t in enumerate([table, *also]):
            prefix = "sweep" if i == 0 else f"sweep.also[{i - 1}]"
            for k in ("seeds", "noise_scale"):
                if k in t:
                    raise ConfigError(file, f"{prefix}.{k}", f"run {base.name!r} has no noise to vary; "
                                      "give the sweep a base noise, sweep.noise = { q_pp = ..., qdot_pp = ... }")

    points: list[tuple[tuple[int, int, int], dict[str, Any]]] = []
    seen: set[str] = set()
    for gi, g in enumerate(grids):
        combos = itertools.product(*(g[k] for k in GRID_ORDER))
        for ci, combo in enumerate(combos):
            p = dict(zip(GRID_ORDER, combo))
            noiseless = base_noise is None or p["noise_scale"] == 0.0 or (
                base_noise.q_pp == 0 and base_noise.qdot_pp == 0 and base_noise.nan_rate == 0)
            for rank, seed in enumerate(g["seeds"]):
                q = dict(p)
                q["seed"] = None if noiseless else seed
                rid = run_id(q)
                if rid in seen:
                    continue
                seen.add(rid)
                q["run_id"] = rid
                q["_seed_rank"] = rank
                points.append(((rank, gi, ci), q))
                if noiseless:
                    break
    points.sort(key=lambda t: t[0])
    return Sweep(experiment, base, base_noise, tuple(p for _, p in points), options, config_hash(experiment))


def load_sweep(file: str | Path) -> Sweep:
    return parse_sweep(load_experiment(file))


# --- one run, in a worker ----------------------------------------------------------


@dataclass(frozen=True)
class _Job:
    """What every worker needs (pickled once per worker / put once in Ray's object store)."""

    experiment: Experiment
    base: RunSpec
    base_noise: NoiseSpec | None
    options: dict[str, dict[str, Any]]
    config_hash: str


_SETUPS: dict[tuple, Any] = {}  # per worker process: (config_hash, tau_scale, qdot_scale) -> Setup


def _variant(job: _Job, p: dict[str, Any]):
    """The experiment, run spec and prepared setup of one grid point."""

    from atls.run import Setup, setup

    e = job.experiment
    ts, qs = p["tau_scale"], p["qdot_scale"]
    key = (job.config_hash, ts, qs)
    if (ts, qs) != (1.0, 1.0):
        lim = _base_setup(job).robot.limits
        limits = {"tau_max": tuple(lim.tau_max * ts), "tau_min": tuple(lim.tau_min * ts),
                  "qdot_max": tuple(lim.qdot_max * qs), "qdot_min": tuple(lim.qdot_min * qs)}
    else:
        limits = e.limits
    kp = tuple(float(k) * p["kp_scale"] for k in e.kp)
    kv = tuple(float(k) * p["kv_scale"] for k in e.kv)
    options = dict(job.base.options) if p["scaler"] == job.base.scaler else {}
    options.update(job.options.get(p["scaler"], {}))
    noise = None
    if p["seed"] is not None and job.base_noise is not None:
        b = job.base_noise
        noise = NoiseSpec(b.kind, b.q_pp * p["noise_scale"], b.qdot_pp * p["noise_scale"], int(p["seed"]), b.nan_rate)
    spec = RunSpec(job.base.name, p["scaler"], options, noise,
                   job.base.mass_scale * p["mass_scale"], job.base.friction_scale * p["friction_scale"])
    ev = dataclasses.replace(e, limits=limits, kp=kp, kv=kv, runs=(spec,))
    s = _SETUPS.get(key)
    if s is None:
        s = setup(ev)  # load_robot gives the motors the (scaled) torque bounds as their ranges
        _SETUPS[key] = s
    return ev, spec, Setup(ev, s.robot, s.path, s.timelaw)


def _base_setup(job: _Job):
    from atls.run import setup

    key = (job.config_hash, 1.0, 1.0, "base")
    if key not in _SETUPS:
        _SETUPS[key] = setup(job.experiment)
    return _SETUPS[key]


def _scalar(v: Any) -> Any:
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, sort_keys=True, default=str)
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalars
        v = v.item()
    return v


def execute(job: _Job, p: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point; return its table row.  Never raises (a failure is a row too)."""
    row: dict[str, Any] = {"run_id": p["run_id"], "config_hash": job.config_hash, "status": "ok", "error": None,
                           "seed": p["seed"]}
    for k in GRID_ORDER:
        row[k] = p[k]
    b = job.base_noise
    on = p["seed"] is not None and b is not None
    row["noise_kind"] = b.kind if on else None
    row["q_pp"] = b.q_pp * p["noise_scale"] if on else 0.0
    row["qdot_pp"] = b.qdot_pp * p["noise_scale"] if on else 0.0
    row["nan_rate"] = b.nan_rate if on else 0.0
    caught: list = []
    try:
        from atls.summary import summary_row
        from atls.run import run

        ev, spec, prepared = _variant(job, p)
        row["options"] = _scalar(spec.options)
        with warnings.catch_warnings(record=True) as caught:  # kept in the row, not printed over the progress line
            warnings.simplefilter("always")
            result = run(ev, spec, prepared)
        summary = summary_row(result)
        for k, v in summary.items():
            if k in ("noise", "options", "scaler"):
                continue
            row[k] = _scalar(v)
        bad = [k for k in ("e_max", "e_max_measured") if not (isinstance(row.get(k), float) and math.isfinite(row[k]))]
        if bad:
            row["status"], row["error"] = "failed", "non-finite " + ", ".join(f"{k} = {row.get(k)}" for k in bad)
        elif summary.get("finite") is False:
            row["status"], row["error"] = "failed", "NaN or inf in the logged signals"
    except Exception as exc:  # a failed run is recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}{where}"
    msgs = dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught)
    row["warnings"] = "; ".join(msgs) if msgs else None
    return row


# --- backends --------------------------------------------------------------------

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
_WORKER_JOB: _Job | None = None


def _exit_with_parent() -> None:
    """A worker whose parent is gone (killed) exits, instead of waiting for work forever."""
    import multiprocessing as mp
    import threading
    from multiprocessing.connection import wait

    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="atls-parent-watch", daemon=True).start()


def _pool_init(job: _Job) -> None:
    import signal

    global _WORKER_JOB
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    _exit_with_parent()
    _WORKER_JOB = job
    import atls.run  # noqa: F401  (imports before the first run, not during it)


def _pool_execute(p: dict[str, Any]) -> dict[str, Any]:
    assert _WORKER_JOB is not None
    return execute(_WORKER_JOB, p)


@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Workers started inside inherit one BLAS/OpenMP thread each (no oversubscription)."""
    old = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _local_backend(job: _Job, points: list[dict], workers: int) -> Iterator[dict]:
    """Rows as runs finish, from a spawn-context process pool, at most ``workers`` runs in flight.

    A worker process that dies (a crash in native code) breaks the pool: a new one
    is started and the runs in flight then are tried again; a run in flight at two
    such breaks is recorded as failed."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    todo = list(reversed(points))
    strikes: dict[str, int] = {}
    with _single_threaded_env():  # held while the pool runs: it starts its processes as work arrives
        yield from _pool_loop(job, todo, workers, ctx, strikes)


def _pool_loop(job: _Job, todo: list[dict], workers: int, ctx, strikes: dict[str, int]) -> Iterator[dict]:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    while todo:
        pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))), mp_context=ctx,
                                   initializer=_pool_init, initargs=(job,))
        broken = False
        try:
            inflight: dict[Any, dict] = {}
            while todo or inflight:
                while todo and len(inflight) < workers:
                    p = todo.pop()
                    inflight[pool.submit(_pool_execute, p)] = p
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for f in done:
                    p = inflight.pop(f)
                    try:
                        row = f.result()
                    except BrokenProcessPool:
                        broken = True
                        strikes[p["run_id"]] = strikes.get(p["run_id"], 0) + 1
                        if strikes[p["run_id"]] >= 2:
                            yield _failed_row(job, p, "the worker process died while running it")
                        else:
                            todo.append(p)
                        continue
                    except Exception as exc:  # e.g. a result that would not unpickle
                        row = _failed_row(job, p, f"{type(exc).__name__}: {exc}")
                    yield row
                if broken:
                    for f, p in inflight.items():  # the rest of the broken pool's runs: try again
                        f.cancel()
                        strikes[p["run_id"]] = strikes.get(p["run_id"], 0) + 1
                        if strikes[p["run_id"]] >= 2:
                            yield _failed_row(job, p, "the worker process died while running it")
                        else:
                            todo.append(p)
                    inflight.clear()
                    break
        except BaseException:  # interrupted (Ctrl-C, SIGTERM) or the consumer stopped: stop the workers now
            for proc in list(getattr(pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        else:
            pool.shutdown(wait=not broken, cancel_futures=True)


def _failed_row(job: _Job, p: dict, error: str) -> dict:
    row = {"run_id": p["run_id"], "config_hash": job.config_hash, "status": "failed", "error": error,
           "seed": p["seed"]}
    for k in GRID_ORDER:
        row[k] = p[k]
    return row


RAY_INSTALL = "Ray is not installed: pip install -e '.[ray]' (or pip install 'ray>=2.40')"


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("atls sweep", "--backend ray", RAY_INSTALL) from None
    return ray


def _ray_execute(job: _Job, p: dict[str, Any]) -> dict[str, Any]:
    return execute(job, p)


def _portable(job: _Job) -> _Job:
    """For a remote cluster: the model path relative to the project root, which Ray uploads
    as the working directory of every worker."""
    from atls.config import REPO_ROOT

    model = Path(job.experiment.model)
    with contextlib.suppress(ValueError):
        model = model.relative_to(REPO_ROOT)
    return dataclasses.replace(job, experiment=dataclasses.replace(job.experiment, model=model))


@contextlib.contextmanager
def ray_session(workers: int | None, address: str | None):
    """A local Ray instance with ``workers`` CPUs, or a connection to the cluster at ``address``."""
    import logging

    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned:
        if address:
            from atls.config import REPO_ROOT

            runtime_env = {"working_dir": str(REPO_ROOT),
                           "excludes": [".git", ".venv", ".ci-venv", "runs", "*.rrd", "*.parquet", "__pycache__"],
                           "env_vars": {k: "1" for k in _THREAD_VARS}}
            ray.init(address=address, runtime_env=runtime_env, logging_level=logging.WARNING,
                     log_to_driver=False)
        else:
            with _single_threaded_env():
                ray.init(address="local", num_cpus=workers or default_workers(), include_dashboard=False,
                         logging_level=logging.WARNING, log_to_driver=False)
    try:
        yield ray
    finally:
        if owned:
            ray.shutdown()


def _ray_backend(job: _Job, points: list[dict], workers: int | None, address: str | None) -> Iterator[dict]:
    with ray_session(workers, address) as ray:
        if address:
            job = _portable(job)
        slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(num_cpus=1, max_retries=1)(_ray_execute)
        job_ref = ray.put(job)
        todo = list(reversed(points))
        inflight: dict[Any, dict] = {}
        try:
            while todo or inflight:
                while todo and len(inflight) < 2 * slots:  # a queue ahead of the workers hides the round trip
                    p = todo.pop()
                    inflight[remote.remote(job_ref, p)] = p
                done, _ = ray.wait(list(inflight), num_returns=1)
                for ref in done:
                    p = inflight.pop(ref)
                    try:
                        yield ray.get(ref)
                    except Exception as exc:  # the task's worker died, or Ray failed it
                        yield _failed_row(job, p, f"Ray: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        finally:
            for ref in inflight:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)


# --- the table ---------------------------------------------------------------------

_STRING_COLUMNS = {"run_id", "config_hash", "status", "error", "scaler", "name", "options", "noise_kind",
                   "warnings"}


def _columns(rows: list[dict]) -> list[str]:
    cols: list[str] = []
    seen: set[str] = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def write_table(path: Path, rows: list[dict]) -> None:
    """``rows`` into ``path`` (Parquet or CSV by its suffix), atomically."""
    cols = _columns(rows)
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        arrays = {}
        for c in cols:
            vals = [r.get(c) for r in rows]
            if c in _STRING_COLUMNS:
                arrays[c] = pa.array([None if v is None else str(v) for v in vals], type=pa.string())
            elif all(v is None or isinstance(v, bool) for v in vals):
                arrays[c] = pa.array(vals, type=pa.bool_() if any(v is not None for v in vals) else pa.null())
            elif all(v is None or isinstance(v, int) and not isinstance(v, bool) for v in vals):
                arrays[c] = pa.array(vals, type=pa.int64())
            elif all(v is None or isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                arrays[c] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
            else:
                arrays[c] = pa.array([None if v is None else str(v) for v in vals], type=pa.string())
        table = pa.table(arrays)
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    else:
        with atomic_path(path) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(cols)
                for r in rows:
                    w.writerow(["" if r.get(c) is None else repr(r[c]) if isinstance(r.get(c), float) else r[c]
                                for c in cols])


def _parse_csv_value(col: str, s: str) -> Any:
    if s == "":
        return None
    if col in _STRING_COLUMNS:
        return s
    if s in ("True", "False"):
        return s == "True"
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def read_table(path: Path) -> list[dict]:
    path = Path(path)
    if path.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise ConfigError(path, "", "reading a Parquet table needs pyarrow (pip install pyarrow)") from None
        return pq.read_table(path).to_pylist()
    with open(path, newline="", encoding="utf-8") as fh:
        rd = csv.reader(fh)
        header = next(rd, None)
        if header is None:
            return []
        return [{c: _parse_csv_value(c, s) for c, s in zip(header, line)} for line in rd]


# --- progress ------------------------------------------------------------------------


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """One status line on stderr: runs done, runs failed, rate, time left (redrawn on a terminal,
    printed every 10 % or 30 s otherwise)."""

    def __init__(self, total: int, done: int = 0, failed: int = 0, stream=None, enabled: bool = True) -> None:
        self.total, self.done, self.failed = total, done, failed
        self.start_done = done
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._last_pct = -1
        self.show(force=True)

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        self.show()

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        new = self.done - self.start_done
        rate = new / el if el > 0 and new else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 24
        fill = int(width * self.done / self.total) if self.total else width
        return (f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} runs done, {self.failed} failed, "
                f"{rate * 60:.1f} runs/min, {_hms(left)} left")

    def show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            if force or now - self._last >= 0.2 or self.done == self.total:
                self.stream.write("\r" + self.line() + "\x1b[K")
                self.stream.flush()
                self._last = now
        else:
            pct = int(10 * self.done / self.total) if self.total else 10
            if force or pct != self._last_pct or now - self._last >= 30:
                self.stream.write(self.line() + "\n")
                self.stream.flush()
                self._last, self._last_pct = now, pct

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


# --- the sweep -------------------------------------------------------------------------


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


def output_dir(sweep: Sweep, out_root: Path) -> Path:
    return Path(out_root) / sweep.experiment.name


def _table_path(out_dir: Path, resume: bool) -> Path:
    if resume:
        for n in TABLE_NAMES:
            if (out_dir / n).exists():
                return out_dir / n
    return out_dir / ("runs.parquet" if have_pyarrow() else "runs.csv")


def _clear_outputs(out_dir: Path) -> None:
    from atls.sweep_stats import plot_files_in

    for p in [*(out_dir / n for n in (*TABLE_NAMES, "stats.json")), *plot_files_in(out_dir)]:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def run_sweep(sweep: Sweep, out_root: Path | str = "runs", *, workers: int | None = None, backend: str = "local",
              address: str | None = None, force: bool = False, resume: bool = False, limit: int | None = None,
              progress: bool = True, stream=None, err=None, report: bool = True,
              write_every_s: float = 0.0) -> SweepResult:
    """Run the missing points of ``sweep``, write the table as runs finish; then statistics and plots.

    The table is rewritten after every finished run, except that rewriting takes at most 2 % of
    the time (a table of thousands of rows is rewritten every second or two) and at most every
    ``write_every_s``; it is always written at the end and when interrupted (Ctrl-C, SIGTERM)."""
    from atls import sweep_stats

    stream = stream or sys.stdout
    err = err or sys.stderr
    if backend not in ("local", "ray"):
        raise ConfigError("atls sweep", "--backend", f"must be 'local' or 'ray', got {backend!r}")
    if address and backend != "ray":
        raise ConfigError("atls sweep", "--address", "is for --backend ray")
    if workers is not None and workers < 1:
        raise ConfigError("atls sweep", "--workers", f"must be >= 1, got {workers}")
    if backend == "ray":
        _import_ray()
    out_dir = output_dir(sweep, Path(out_root))
    existing = [n for n in (*TABLE_NAMES, "stats.json") if (out_dir / n).exists()]
    if existing and not (force or resume):
        raise OutputExists(f"{out_dir} already holds {', '.join(existing)} from an earlier sweep; pass --resume to "
                           "run only what is missing, --force to start over, or --out to write elsewhere")
    if force and not resume:
        _clear_outputs(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = _table_path(out_dir, resume)

    kept: list[dict] = []
    if resume and table.exists():
        kept = read_table(table)
        other = sorted({r.get("config_hash") for r in kept} - {sweep.config_hash} - {None})
        if other:
            raise ConfigError(table, "", f"was written for a different experiment (config {other[0]}, now "
                              f"{sweep.config_hash}): the base config changed; pass --force to start over "
                              "(or --out to write elsewhere)")
    by_id = {r["run_id"]: r for r in kept}
    missing = [p for p in sweep.points if p["run_id"] not in by_id]
    if limit is not None:
        missing = missing[:limit]
    job = _Job(sweep.experiment, sweep.base, sweep.base_noise, sweep.options, sweep.config_hash)
    n_workers = workers or (default_workers() if backend == "local" else None)
    total = len(sweep.points)
    already = sum(1 for p in sweep.points if p["run_id"] in by_id)
    failed_before = sum(1 for p in sweep.points if by_id.get(p["run_id"], {}).get("status") == "failed")
    if report:
        where = f"{n_workers} worker process{'es' if n_workers != 1 else ''}" if backend == "local" else (
            f"Ray at {address}" if address else f"a local Ray instance ({n_workers or default_workers()} CPUs)")
        print(f"sweep {sweep.experiment.name}: {total} runs ({already} done before, {len(missing)} to run now) "
              f"on {where}; table {table}", file=stream, flush=True)

    order = {p["run_id"]: i for i, p in enumerate(sweep.points)}

    def ordered() -> list[dict]:
        rows = list(by_id.values())
        rows.sort(key=lambda r: (order.get(r["run_id"], len(order)), r["run_id"]))
        return rows

    t0 = time.perf_counter()
    bar = Progress(total, already, failed_before, stream=err, enabled=progress)
    interrupted = False
    new = 0
    last_write = write_cost = 0.0
    try:
        if missing:
            rows_iter: Iterable[dict] = (_local_backend(job, missing, n_workers) if backend == "local"
                                         else _ray_backend(job, missing, workers, address))
            for row in rows_iter:
                by_id[row["run_id"]] = row
                new += 1
                bar.update(row["status"] != "ok")
                now = time.perf_counter()
                if now - last_write >= max(write_every_s, 50 * write_cost):
                    write_table(table, ordered())
                    last_write = time.perf_counter()
                    write_cost = last_write - now
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if new or not table.exists():
            write_table(table, ordered())
    wall = time.perf_counter() - t0
    rows = [by_id[p["run_id"]] for p in sweep.points if p["run_id"] in by_id]
    if interrupted:
        print(f"interrupted: {len(rows)} of {total} runs are in {table}; `--resume` runs the rest", file=err)
        return SweepResult(out_dir, table, rows, new, wall, None, [table], interrupted=True)
    stats = sweep_stats.compute_stats(sweep, rows)
    stats["wall_s_this_session"] = wall
    write_json(out_dir / "stats.json", sweep_stats.json_safe(stats))
    files = ([table] if new else []) + [out_dir / "stats.json"]
    files += sweep_stats.sweep_plots(out_dir, sweep, rows)
    if report:
        print(sweep_stats.format_stats(stats), file=stream)
        rate = f" ({60 * new / wall:.1f} runs/min)" if new and wall > 0 else ""
        print(f"{new} runs in {wall:.1f} s{rate}; wrote " + ", ".join(str(p) for p in files), file=stream)
    return SweepResult(out_dir, table, rows, new, wall, stats, files)


# --- the command -------------------------------------------------------------------------


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Run the [sweep] of an experiment config: every grid point of noise seeds and amplitudes, "
                     "limit scales, gains, model mismatch and scalers; write runs.parquet, stats.json and plots.")
    p.add_argument("config", metavar="CONFIG", help="experiment TOML file with a [sweep] section")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (local: default all cores) or Ray tasks in flight (default: the cluster's CPUs)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks (pip install -e '.[ray]')")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="the Ray cluster to run on (default: a local Ray instance)")
    p.add_argument("--out", default="runs", metavar="DIR", help="output folder (default: runs); the sweep writes DIR/<experiment>/")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="start over, replacing an earlier sweep's outputs")
    g.add_argument("--resume", action="store_true", help="keep the runs in the table, run only the missing ones")
    p.add_argument("--limit", type=int, default=None, metavar="N", help="run at most N of the missing runs now")
    p.add_argument("--seeds", type=int, default=None, metavar="N", help="use only the first N seeds of every grid")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")


def command(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.config)
    if args.seeds is not None:
        if args.seeds < 1:
            raise ConfigError("atls sweep", "--seeds", f"must be >= 1, got {args.seeds}")
        sweep = sweep.limited(args.seeds)
    if args.limit is not None and args.limit < 0:
        raise ConfigError("atls sweep", "--limit", f"must be >= 0, got {args.limit}")
    import signal

    def terminate(signum, frame):  # SIGTERM stops the sweep like Ctrl-C: the table keeps what is done
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, terminate)
    try:
        result = run_sweep(sweep, Path(args.out), workers=args.workers, backend=args.backend,
                           address=args.address, force=args.force, resume=args.resume, limit=args.limit,
                           progress=not args.no_progress)
    finally:
        signal.signal(signal.SIGTERM, old)
    return 130 if result.interrupted else 0
