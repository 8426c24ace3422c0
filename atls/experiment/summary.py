"""summary.json: the experiment's header, then one row per run (its spec, metrics and cost)."""

from __future__ import annotations

import math
from typing import Any, Mapping

from atls.experiment.metrics import RunMetrics
from atls.experiment.provenance import provenance

__all__ = ["SUMMARY_FIELDS", "summary_row", "error_row", "json_safe", "experiment_header", "robot_fields",
           "interface_fields"]

SUMMARY_FIELDS = ("e_max", "e_max_measured", "t_complete", "torque_saturation_s", "velocity_saturation_s")
"""The documented figures, first in every row (the other metrics follow)."""


def _spec_fields(spec) -> dict[str, Any]:
    return {"name": spec.name, "scaler": spec.scaler, "options": dict(spec.options),
            "noise": None if spec.noise is None else spec.noise.as_dict(),
            "mass_scale": spec.mass_scale, "friction_scale": spec.friction_scale}


def summary_row(result, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One run of summary.json: its spec (options effective), the documented figures, the cost,
    every other metric, then ``extra`` (figures a command adds, e.g. ``atls compare``'s)."""
    metrics = result.metrics.as_dict()
    row = _spec_fields(result.spec)
    row.update({k: metrics[k] for k in SUMMARY_FIELDS})
    row.update(wall_s=result.wall_s, realtime_factor=result.realtime_factor, filter_core=result.filter_core,
               plant_loop=result.plant_loop, control_cycle=result.control_cycle,
               plant_skipped=list(result.plant_skipped))
    for k, v in metrics.items():
        row.setdefault(k, v)
    row.update(extra or {})
    return row


def error_row(spec, message: str) -> dict[str, Any]:
    """A run that failed: its spec, every figure ``None``, and the error."""
    row = _spec_fields(spec)
    row.update(dict.fromkeys(RunMetrics.fields()))
    row.update(wall_s=None, realtime_factor=None, error=message)
    return row


def json_safe(v: Any) -> Any:
    """``v`` with non-finite floats as ``None`` (JSON has no NaN), tuples as lists."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def interface_fields(limits) -> dict[str, Any]:
    """The interface limits a robot's :class:`~atls.core.dynamics.Limits` declare (``qddot_max``
    [rad/s^2], ``qdddot_max`` [rad/s^3], ``tau_rate_max`` [N m/s] per joint; ``tool_speed_max``
    [m/s]) and their ``source``; empty where none is declared."""
    out: dict[str, Any] = {k: [float(x) for x in v] for k, v in limits.interface().items()}
    if limits.tool_speed_max is not None:
        out["tool_speed_max"] = float(limits.tool_speed_max)
    if out:
        out["source"] = limits.interface_source
    return out


def robot_fields(robot) -> dict[str, Any]:
    """The robot as loaded: its name, joints, the simulator-consistency check, the load notes, its
    interface limits (:func:`interface_fields`) and the name of its tool frame."""
    c = getattr(robot, "consistency", None)
    limits, tool = getattr(robot, "limits", None), getattr(robot, "tool", None)
    return {"name": robot.name, "joints": list(robot.joint_names),
            "consistency": None if c is None else c.as_dict(), "notes": list(getattr(robot, "notes", ())),
            "interface_limits": interface_fields(limits) if limits is not None else {},
            "tool_frame": None if tool is None else tool.name}


def experiment_header(experiment, robot=None) -> dict[str, Any]:
    """The fields of summary.json that describe the experiment and what produced it (runs follow);
    with ``robot``, also the robot as loaded (:func:`robot_fields`)."""
    header = {
        "experiment": experiment.name,
        "description": experiment.description,
        "config": str(experiment.source),
        "model": str(experiment.model),
        "duration": experiment.duration,
        "sample_time": experiment.sample_time,
        **provenance(experiment),
    }
    if robot is not None:
        header["robot"] = robot_fields(robot)
    return header
