"""One grid point, in whatever process runs it: the variant, the run, its table row.

A run's result depends only on the experiment, the template and the point:
each worker builds the variant from them alone.  Each process keeps what it
prepared (:data:`_PREPARED`): the robot, path and time-law once per value of the
parameters that change the robot, the scalers (TOPP-RA's profile, the
look-ahead's backward pass) once per scaler, options, model mismatch and gains.
"""

from __future__ import annotations

import json
import math
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from atls.config import ConfigError, Experiment, RunSpec
from atls.noise import NoiseSpec
from atls.sweep.parameters import GRID_ORDER, PARAMETERS, Variant

__all__ = ["Job", "execute", "failed_row", "variant"]


@dataclass(frozen=True)
class Job:
    """What every worker needs (pickled once per worker / put once in Ray's object store)."""

    experiment: Experiment
    base: RunSpec
    base_noise: NoiseSpec | None
    options: dict[str, dict[str, Any]]
    config_hash: str


_PREPARED: dict[tuple, Any] = {}
"""Per process: (config hash, values of the robot-changing parameters) -> Prepared."""


def _prepared(job: Job, experiment: Experiment, key: tuple):
    from atls.prepare import prepare

    full = (job.config_hash, *key)
    if full not in _PREPARED:
        _PREPARED[full] = prepare(experiment, build_scalers=False)
    return _PREPARED[full]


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
    options = dict(job.base.options) if p["scaler"] == job.base.scaler else {}
    options.update(job.options.get(p["scaler"], {}))
    from atls import scalers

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
    return row


def failed_row(job: Job, p: dict[str, Any], error: str) -> dict[str, Any]:
    """The row of a point that could not run."""
    row = _point_columns(job, p)
    row["status"], row["error"] = "failed", error
    return row


def _judge(row: dict[str, Any]) -> None:
    bad = [k for k in ("e_max", "e_max_measured") if not (isinstance(row.get(k), float) and math.isfinite(row[k]))]
    if bad:
        row["status"], row["error"] = "failed", "non-finite " + ", ".join(f"{k} = {row.get(k)}" for k in bad)
    elif row.get("finite") is False:
        row["status"], row["error"] = "failed", "NaN or inf in the logged signals"


def execute(job: Job, p: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point; return its table row.  Never raises (a failure is a row too)."""
    from atls import run as run_module
    from atls.summary import summary_row

    row = _point_columns(job, p)
    caught: list = []
    try:
        ev, spec, prepared = variant(job, p)
        row["options"] = _scalar(spec.options)
        with warnings.catch_warnings(record=True) as caught:  # kept in the row, not printed over the progress bar
            warnings.simplefilter("always")
            result = run_module.run(prepared, spec)
        for k, v in summary_row(result).items():
            if k not in ("noise", "options", "scaler", "mass_scale", "friction_scale"):
                row[k] = _scalar(v)
        _judge(row)
    except ConfigError as exc:  # the variant fails a check the config gets
        row["status"], row["error"] = "failed", f"refused by the config check: {exc.key}: {exc.message}"
    except Exception as exc:  # a failed run is recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}{where}"
    msgs = dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught)
    row["warnings"] = "; ".join(msgs) if msgs else None
    return row

