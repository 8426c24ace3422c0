"""One run of a prepared experiment: scaler -> controller -> plant -> log -> metrics.

``run(prepared, spec)`` simulates one run and returns its log and metrics,
writing nothing; nothing global survives it (the plant uninstalls the MuJoCo
callback even on error), so runs can go to worker processes unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from atls import scalers
from atls.config import RunSpec
from atls.control import ComputedTorque, ControlCallback
from atls.filter import IMPLEMENTATION as FILTER_CORE
from atls.log import Log
from atls.metrics import RunMetrics, compute_metrics
from atls.noise import Sensor
from atls.plant import Plant
from atls.prepare import Prepared

__all__ = ["RunResult", "run", "run_all", "FILTER_CORE"]


@dataclass
class RunResult:
    """What one run gives: its spec (options effective), the log, the metrics, and its cost."""

    spec: RunSpec
    log: Log
    metrics: RunMetrics
    wall_s: float
    realtime_factor: float
    filter_core: str = FILTER_CORE


def run(prepared: Prepared, spec: RunSpec | str, *,
        wrap: Callable[[scalers.Scaler], scalers.Scaler] | None = None) -> RunResult:
    """Simulate one run (``spec`` or the name of one of the experiment's runs).  ``wrap``, when
    given, wraps the scaler for this run (``atls compare`` times each ``sample`` call this way)."""
    e = prepared.experiment
    if isinstance(spec, str):
        spec = e.run(spec)
    robot = prepared.robot
    built = prepared.scaler(spec)
    scaler = wrap(built.scaler) if wrap is not None else built.scaler
    controller = ComputedTorque(built.dynamics, robot.limits, np.array(e.kp), np.array(e.kv),
                                saturate=e.torque_saturation)
    plant = Plant(robot, saturate_velocity=e.velocity_saturation)
    n_samples = prepared.n_samples
    log = Log(n_samples, robot.n, e.sample_time, plant.h)
    sensor = Sensor(robot.n, n_samples, spec.noise)
    callback = ControlCallback(
        scaler, prepared.path, controller, sensor, log, e.sample_time, plant.h,
        robot.clock_adr, plant.actuator_joint, plant.actuator_gear,
    )
    g = np.zeros((3, robot.n))
    prepared.path.evaluate(prepared.path.x_start, g)
    plant.reset(g[0])
    sensor.start(plant.data.qpos, plant.data.qvel)
    callback.reset()
    t0 = time.perf_counter()
    plant.run(callback, n_samples, prepared.substeps, log.clipped_steps)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(log, robot.limits, prepared.path.x_end, prepared.timelaw.t_end,
                              dropouts=sensor.dropouts, torque_held_samples=controller.held,
                              velocity_clip_max=plant.clip_max)
    sim_time = n_samples * e.sample_time
    return RunResult(spec, log, metrics, wall, sim_time / wall if wall > 0 else math.inf)


def run_all(prepared: Prepared, *, progress: Callable[[RunSpec], None] | None = None) -> list[RunResult]:
    """Every run of the experiment, in order (``progress`` is told of each before it starts)."""
    out = []
    for spec in prepared.experiment.runs:
        if progress is not None:
            progress(spec)
        out.append(run(prepared, spec))
    return out
