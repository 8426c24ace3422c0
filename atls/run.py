"""One run of an experiment: robot, path, time-law -> scaler -> controller -> plant -> log -> metrics.

``run(experiment, spec)`` builds everything it needs from the (picklable)
experiment, so runs can go to worker processes unchanged; nothing global
survives it (the plant uninstalls the MuJoCo callback even on error).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from atls import scalers
from atls.config import Experiment, RunSpec, build_path, build_timelaw
from atls.control import ComputedTorque, ControlCallback
from atls.log import Log
from atls.metrics import compute_metrics
from atls.noise import Sensor
from atls.plant import Plant
from atls.robots import InverseDynamics, Robot, load_robot

__all__ = ["Setup", "RunResult", "setup", "run"]


@dataclass
class Setup:
    """The objects an experiment's runs share (built once, reused across runs)."""

    experiment: Experiment
    robot: Robot
    path: object
    timelaw: object

    @property
    def n_samples(self) -> int:
        return int(round(self.experiment.duration / self.experiment.sample_time)) + 1

    @property
    def substeps(self) -> int:
        return int(round(self.experiment.sample_time / self.robot.mj_model.opt.timestep))


@dataclass
class RunResult:
    spec: RunSpec
    log: Log
    metrics: dict
    wall_s: float
    realtime_factor: float
    dropouts: int


def setup(experiment: Experiment) -> Setup:
    robot = load_robot(
        experiment.model,
        **{k: list(v) for k, v in experiment.limits.items()},
        timestep=experiment.timestep,
        integrator=experiment.integrator,
    )
    return Setup(experiment, robot, build_path(experiment.path, experiment.model), build_timelaw(experiment.timelaw))


def scaler_context(s: Setup, dynamics: InverseDynamics) -> scalers.ScalerContext:
    e = s.experiment
    return scalers.ScalerContext(
        robot=s.robot, dynamics=dynamics, path=s.path, timelaw=s.timelaw, limits=s.robot.limits,
        kp=np.array(e.kp), kv=np.array(e.kv), T=e.sample_time, duration=e.duration,
    )


def run(experiment: Experiment, spec: RunSpec, prepared: Setup | None = None, *,
        wrap: Callable[[scalers.Scaler], scalers.Scaler] | None = None) -> RunResult:
    """Simulate one run.  ``wrap``, when given, wraps the scaler before the run
    (``atls compare`` times each ``sample`` call this way)."""
    s = prepared or setup(experiment)
    e = s.experiment
    robot = s.robot
    # one model of the robot for the KBE and the controller (off by the mismatch factors; the plant keeps the truth)
    dynamics = InverseDynamics(robot, spec.mass_scale, spec.friction_scale)
    scaler = scalers.build(spec.scaler, scaler_context(s, dynamics), spec.options)
    if wrap is not None:
        scaler = wrap(scaler)
    controller = ComputedTorque(dynamics, robot.limits, np.array(e.kp), np.array(e.kv),
                                saturate=e.torque_saturation)
    plant = Plant(robot, saturate_velocity=e.velocity_saturation)
    n_samples = s.n_samples
    log = Log(n_samples, robot.n, e.sample_time, plant.h)
    sensor = Sensor(robot.n, n_samples, spec.noise)
    callback = ControlCallback(
        scaler, s.path, controller, sensor, log, e.sample_time, plant.h,
        robot.clock_adr, plant.actuator_joint, plant.actuator_gear,
    )
    g = np.zeros((3, robot.n))
    s.path.evaluate(s.path.x_start, g)
    plant.reset(g[0])
    sensor.start(plant.data.qpos, plant.data.qvel)
    callback.reset()
    t0 = time.perf_counter()
    plant.run(callback, n_samples, s.substeps, log._vel_clipped)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(log, robot.limits, s.path.x_end, s.timelaw.t_end)
    metrics["dropouts"] = sensor.dropouts
    metrics["torque_held_samples"] = controller.held
    metrics["velocity_clip_max"] = plant.clip_max
    sim_time = n_samples * e.sample_time
    return RunResult(spec, log, metrics, wall, sim_time / wall if wall > 0 else math.inf, sensor.dropouts)
