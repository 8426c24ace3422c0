"""One grid point, in whatever process runs it: the variant, the run, its table row.

A run's result depends only on the experiment, the template and the point:
each worker builds the variant from them alone.  Each process keeps what it
prepared (:data:`_PREPARED`): the robot, path and time-law once per value of the
parameters that change the robot, the scalers (TOPP-RA's profile, the
look-ahead's backward pass) once per scaler, options, model mismatch and gains.

One invocation may run the points of several experiments (``atls bench``): the
backends then take a mapping of jobs, and each point names its job under
:data:`JOB_KEY` (``"experiment"``), which becomes a column of its row.  A point of a
sweep of one experiment names none (:func:`job_of` takes the only job), so its
row and run id are those of a plain sweep.  A point with ``_figures`` set is run with
its scaler timed (:class:`atls.experiment.compare.TimedScaler`) and its row gets the columns of
its job's ``figures`` function (``module:attribute``, called as
``figures(result, timed, prepared) -> dict``): what ``atls bench`` needs of a
noise-free run beyond its metrics.

A row records what makes its result beyond its grid point (:func:`settings`: the
template run, the scaler's effective options, the base noise of a noisy run) in its
``settings`` column, so that a resumed sweep can tell a row of other settings from one
it would make.  A failed row whose failure was not the run's own (the infrastructure's:
a lost Ray node, say) has ``retry`` set: a resumed sweep runs it again.  A run that
raises ``SystemExit`` (a plugin calling ``sys.exit``) is a failed row like any other.
"""

from __future__ import annotations

import json
import math
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Union

from atls import scalers
from atls.core.errors import ConfigError
from atls.core.registry import import_reference
from atls.experiment import run as run_module
from atls.experiment.compare import timed_run
from atls.experiment.prepare import prepare
from atls.experiment.run import run_warnings
from atls.experiment.spec import Experiment, RunSpec
from atls.experiment.summary import summary_row
from atls.sim.noise import NoiseSpec
from atls.sweep.parameters import GRID_ORDER, PARAMETERS, Variant

__all__ = ["Job", "Jobs", "JOB_KEY", "as_jobs", "job_of", "execute", "execute_point", "execute_with_result",
           "failed_row", "failed_point", "variant", "forget_prepared", "settings", "SETTINGS_KEYS"]

JOB_KEY = "experiment"
"""The key of a point that names its job in a mapping of jobs (and the column of its row)."""


@dataclass(frozen=True)
class Job:
    """What every worker needs (pickled once per worker / put once in Ray's object store)."""

    experiment: Experiment
    base: RunSpec
    base_noise: NoiseSpec | None
    options: dict[str, dict[str, Any]]
    config_hash: str
    figures: str | None = None
    """``module:attribute`` of ``figures(result, timed, prepared) -> dict``: columns added to the
    rows of the points flagged ``_figures`` (``None``: none)."""

    @classmethod
    def of(cls, sweep, figures: str | None = None) -> "Job":
        """The job of a :class:`~atls.sweep.grid.Sweep`."""
        return cls(sweep.experiment, sweep.base, sweep.base_noise, sweep.options, sweep.config_hash, figures)


Jobs = Union[Job, Mapping[str, Job]]
"""What a backend runs: one job, or jobs by name (each point names its own under :data:`JOB_KEY`)."""


def as_jobs(jobs: Jobs) -> dict[str, Job]:
    """``jobs`` as a mapping (one job: under the empty name)."""
    return {"": jobs} if isinstance(jobs, Job) else dict(jobs)


def job_of(jobs: Jobs, p: dict[str, Any]) -> Job:
    """The job of point ``p``: the one its :data:`JOB_KEY` names, or the only one."""
    if isinstance(jobs, Job):
        return jobs
    key = p.get(JOB_KEY)
    if key is None:
        if len(jobs) != 1:
            raise KeyError(f"point {p.get('run_id')!r} names no job among {sorted(jobs)}")
        return next(iter(jobs.values()))
    return jobs[key]


_PREPARED: dict[tuple, Any] = {}
"""Per process: (config hash, values of the robot-changing parameters) -> Prepared."""


def forget_prepared() -> None:
    """Drop what this process prepared (robots, TOPP-RA profiles, look-ahead passes)."""
    _PREPARED.clear()


def _prepared(job: Job, experiment: Experiment, key: tuple):
    full = (job.config_hash, *key)
    if full not in _PREPARED:
        _PREPARED[full] = prepare(experiment, build_scalers=False)
    return _PREPARED[full]


def _options(job: Job, scaler: str) -> dict[str, Any]:
    """The options a run of ``scaler`` gets: the template run's (for its own scaler) and the sweep's."""
    options = dict(job.base.options) if scaler == job.base.scaler else {}
    options.update(job.options.get(scaler, {}))
    return options


SETTINGS_KEYS = {"run": "sweep.run", "options": "sweep.options.{scaler}", "noise": "sweep.noise"}
"""The parts of :func:`settings`, and the config key that sets each (for a refused resume's message)."""


def settings(job: Job, p: dict[str, Any]) -> str:
    """What makes the result of point ``p`` beyond its grid point and the job's config hash, as a
    canonical JSON string: the template run, the scaler's effective options and the base noise of a
    noisy run (its seed is the point's)."""
    try:
        options: Any = scalers.effective(p["scaler"], _options(job, p["scaler"]))
    except Exception:  # a variant that cannot run: its row says so; its settings are the options given
        options = _options(job, p["scaler"])
    b = job.base_noise
    noise = None if p["seed"] is None or b is None else {k: v for k, v in b.as_dict().items() if k != "seed"}
    return json.dumps({"run": job.base.name, "options": options, "noise": noise}, sort_keys=True, default=str)


def variant(job: Job, p: dict[str, Any]):
    """The experiment, run spec and prepared experiment of grid point ``p``; a variant the config
    check refuses (say an arm that cannot hold itself under the scaled torques) raises its ConfigError."""
    e = job.experiment
    base = _prepared(job, e, ("base",))
    v = Variant(base.robot.limits, dict(e.limits), e.kp, e.kv, job.base_noise if p["seed"] is not None else None,
                job.base.mass_scale, job.base.friction_scale)
    for param in PARAMETERS:
        param.apply(v, p[param.name])
    if v.noise is not None:
        v.noise = NoiseSpec(v.noise.kind, v.noise.q_pp, v.noise.qdot_pp, int(p["seed"]), v.noise.nan_rate)
    options = _options(job, p["scaler"])
    spec = RunSpec(job.base.name, p["scaler"], scalers.effective(p["scaler"], options), v.noise,
                   v.mass_scale, v.friction_scale)
    ev = e.replace(limits=v.limits, kp=v.kp, kv=v.kv, runs=(spec,))
    key = tuple(p[q.name] for q in PARAMETERS if q.prepares)
    prepared = base if all(p[q.name] == q.default for q in PARAMETERS if q.prepares) else _prepared(job, ev, key)
    return ev, spec, prepared.variant(ev)


def _scalar(v: Any) -> Any:
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, sort_keys=True, default=str)
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalars
        v = v.item()
    return v


def _point_columns(job: Job, p: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": p["run_id"]}
    if JOB_KEY in p:
        row[JOB_KEY] = p[JOB_KEY]
    row.update(config_hash=job.config_hash, settings=settings(job, p), status="ok", error=None, retry=False,
               seed=p["seed"])
    for k in GRID_ORDER:
        row[k] = p[k]
    b = job.base_noise
    on = p["seed"] is not None and b is not None
    row["noise_kind"] = b.kind if on else None
    row["q_pp"] = b.q_pp * p["noise_scale"] if on else 0.0
    row["qdot_pp"] = b.qdot_pp * p["noise_scale"] if on else 0.0
    row["nan_rate"] = b.nan_rate if on else 0.0
    return row


def failed_row(job: Job, p: dict[str, Any], error: str, retry: bool = False) -> dict[str, Any]:
    """The row of a point that could not run (``retry``: not for a reason of its own; a resumed
    sweep runs it again)."""
    row = _point_columns(job, p)
    row["status"], row["error"], row["retry"] = "failed", error, retry
    return row


def _judge(row: dict[str, Any]) -> None:
    bad = [k for k in ("e_max", "e_max_measured") if not (isinstance(row.get(k), float) and math.isfinite(row[k]))]
    if bad:
        row["status"], row["error"] = "failed", "non-finite " + ", ".join(f"{k} = {row.get(k)}" for k in bad)
    elif row.get("finite") is False:
        row["status"], row["error"] = "failed", "NaN or inf in the logged signals"


def failed_point(jobs: Jobs, p: dict[str, Any], error: str, retry: bool = False) -> dict[str, Any]:
    """The row of a point of ``jobs`` that could not run (its worker died, say; see :func:`failed_row`)."""
    return failed_row(job_of(jobs, p), p, error, retry)


def _run(job: Job, p: dict[str, Any], prepared, spec) -> tuple[Any, dict[str, Any]]:
    """The run of point ``p``, timed and with its job's figures when the point asks for them."""
    if not (job.figures and p.get("_figures")):
        return run_module.run(prepared, spec), {}
    result, timed = timed_run(prepared, spec)
    return result, import_reference(job.figures)(result, timed, prepared)


def execute_with_result(job: Job, p: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """Run one grid point; return its table row and its :class:`~atls.experiment.run.RunResult` (``None`` when
    it could not run).  Never raises (a failure is a row too)."""
    row = _point_columns(job, p)
    caught: list = []
    result = None
    try:
        with warnings.catch_warnings():  # the experiment's: the sweep gave them when it checked it, once
            warnings.simplefilter("ignore")
            ev, spec, prepared = variant(job, p)
        row["options"] = _scalar(spec.options)
        with warnings.catch_warnings(record=True) as caught:  # kept in the row, not printed over the progress bar
            warnings.simplefilter("always")
            result, extra = _run(job, p, prepared, spec)
            for w in run_warnings(result, prepared):  # too slow for real time, not completed: in the row too
                warnings.warn(w)
        for k, v in {**summary_row(result), **extra}.items():
            if k not in ("noise", "options", "scaler", "mass_scale", "friction_scale"):
                row[k] = _scalar(v)
        _judge(row)
    except ConfigError as exc:  # the variant fails a check the config gets
        row["status"], row["error"] = "failed", f"refused by the config check: {exc.key}: {exc.message}"
    except (Exception, SystemExit) as exc:  # a failed run is recorded, the sweep goes on (sys.exit too)
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}{where}"
    msgs = dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught)
    row["warnings"] = "; ".join(msgs) if msgs else None
    return row, result


def execute(job: Job, p: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point; return its table row.  Never raises (a failure is a row too)."""
    return execute_with_result(job, p)[0]


def execute_point(jobs: Jobs, p: dict[str, Any]) -> dict[str, Any]:
    """:func:`execute` for a point of ``jobs`` (its own job)."""
    return execute(job_of(jobs, p), p)
