"""summary.json: one row per run, the documented fields first, then every other metric."""

from __future__ import annotations

import math

__all__ = ["SUMMARY_FIELDS", "summary_row", "json_safe", "experiment_header"]

SUMMARY_FIELDS = (
    "e_max", "e_max_measured", "t_complete", "torque_saturation_s", "velocity_saturation_s",
)


def summary_row(result) -> dict:
    """One run of summary.json: the documented fields first, then every other metric."""
    spec, m = result.spec, result.metrics
    row = {
        "name": spec.name,
        "scaler": spec.scaler,
        "options": spec.options,
        "noise": None if spec.noise is None else {"q_pp": spec.noise.q_pp, "qdot_pp": spec.noise.qdot_pp,
                                                  "kind": spec.noise.kind, "seed": spec.noise.seed,
                                                  "nan_rate": spec.noise.nan_rate},
    }
    for k in SUMMARY_FIELDS:
        row[k] = m[k]
    row["wall_s"] = result.wall_s
    row["realtime_factor"] = result.realtime_factor
    for k, v in m.items():
        row.setdefault(k, v)
    return row


def json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_safe(x) for x in v]
    return v


def experiment_header(experiment) -> dict:
    """The fields of summary.json that describe the experiment (the runs follow)."""
    return {
        "experiment": experiment.name,
        "description": experiment.description,
        "config": str(experiment.source),
        "model": str(experiment.model),
        "duration": experiment.duration,
        "sample_time": experiment.sample_time,
    }
