"""One run of a prepared experiment: scaler -> controller -> plant -> log -> metrics.

``run(prepared, spec)`` simulates one run and returns its log and metrics,
writing nothing; nothing global survives it (the plant uninstalls the MuJoCo
callback even on error, the lean cycle hands the KBE back), so runs can go to
worker processes unchanged.

Two plant loops and two control cycles give the same bits (``tests/test_plant_compiled.py``
compares every logged value of every experiment): the compiled loop
(:meth:`atls.sim.plant.Plant.run_compiled`) with the lean cycle (:mod:`atls.sim.cycle`)
where they are built, the default; the compiled loop with the reference cycle
(:class:`atls.sim.control.ControlCallback`, called before each period); and the Python
loop with the reference cycle as a MuJoCo callback (:meth:`atls.sim.plant.Plant.run`),
the reference and the fall-back.  ``RunResult.plant_loop`` and ``control_cycle``
(``"C"`` or ``"Python"``, in summary.json) say which ran.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from atls import scalers
from atls.core.errors import AtlsWarning
from atls.core import filter as filters
from atls.experiment import interrupts
from atls.experiment.metrics import RunMetrics, compute_metrics
from atls.experiment.prepare import Prepared
from atls.experiment.spec import RunSpec
from atls.sim import cycle as lean, plant as plants
from atls.sim.control import ComputedTorque, ControlCallback
from atls.sim.log import Log
from atls.sim.noise import Sensor
from atls.sim.plant import Plant

__all__ = ["RunResult", "RunFailure", "run", "run_all", "run_each", "attempt", "check_samples", "failure_text",
           "run_warnings", "SlowScalerWarning", "IncompleteRunWarning", "FILTER_CORE", "PLANT_LOOP", "CONTROL_CYCLE",
           "choose"]

def _default_cycle(loop: str) -> str:
    """The control cycle a loop runs by default: the lean one where built, in the compiled loop only."""
    return lean.IMPLEMENTATION if loop == "C" else "Python"


def __getattr__(name: str) -> str:
    """``PLANT_LOOP`` (the plant loop a run uses by default: ``"C"`` or ``"Python"``), ``CONTROL_CYCLE``
    (its control cycle: ``"C"``, the lean cycle in the compiled loop only, or ``"Python"``) and
    ``FILTER_CORE`` (the filter's core), read when asked: the compiled parts' checks run on first use,
    not when this module is imported."""
    if name == "PLANT_LOOP":
        return plants.IMPLEMENTATION
    if name == "CONTROL_CYCLE":
        return _default_cycle(plants.IMPLEMENTATION)
    if name == "FILTER_CORE":
        return filters.IMPLEMENTATION
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class RunResult:
    """What one run gives (:func:`atls.api.run`): its spec, the log, the metrics, and its cost.

    ``spec`` is the :class:`~atls.experiment.spec.RunSpec` that ran (options effective, defaults
    filled in); ``log`` the :class:`~atls.sim.log.Log` of every control sample (``log.frame()``: a
    pandas DataFrame; times [s], joint units, torques [N m]); ``metrics`` the
    :class:`~atls.experiment.metrics.RunMetrics`; ``wall_s`` the wall-clock time of the run [s];
    ``realtime_factor`` simulated time over wall time (> 1: faster than real time); ``filter_core``
    the ATLS filter's core that ran (``"C"`` or ``"Python"``, :mod:`atls.core.compiled`).
    """

    spec: RunSpec
    log: Log
    metrics: RunMetrics
    wall_s: float
    realtime_factor: float
    filter_core: str = dataclasses.field(default_factory=lambda: filters.IMPLEMENTATION)
    plant_loop: str = "Python"
    """The substep loop that ran: ``"C"`` (atls/sim/_cplant.c) or ``"Python"`` (the reference)."""
    control_cycle: str = "Python"
    """The control cycle that ran: ``"C"`` (the lean cycle, atls/sim/_ccycle.c) or ``"Python"`` (the reference)."""
    plant_skipped: tuple[str, ...] = ()
    """MuJoCo pipeline stages the plant skipped as idle for this model (:attr:`atls.sim.plant.Plant.skipped_stages`)."""
    sample_us_median: float | None = None
    """The median time of one ``scaler.sample`` call, over the timed ones (one in 16,
    :data:`atls.scalers.TIMED_MASK`) [us]; not in summary.json (a figure of the machine)."""


@dataclass
class RunFailure:
    """A run that did not finish: its spec and why (the scaler's error, or what else stopped it)."""

    spec: RunSpec
    error: str


class SlowScalerWarning(AtlsWarning):
    """A scaler whose ``sample`` calls take longer than the sample time: it cannot run in real time."""


class IncompleteRunWarning(AtlsWarning):
    """A run whose path motion did not reach the end within the experiment's duration."""


def choose(plant_loop: str | None = None, control_cycle: str | None = None) -> tuple[str, str]:
    """The ``(plant_loop, control_cycle)`` a run uses: each ``"C"``, ``"Python"`` or ``None`` (the
    default: compiled where built).  ValueError for another value, for ``"C"`` where it is not built,
    and for the lean cycle in the Python loop (there the cycle is a MuJoCo callback)."""
    for name, value in (("plant_loop", plant_loop), ("control_cycle", control_cycle)):
        if value not in (None, "C", "Python"):
            raise ValueError(f"{name} must be 'C', 'Python' or None, got {value!r}")
    loop = plant_loop or plants.IMPLEMENTATION
    if loop == "C" and plants.IMPLEMENTATION != "C":
        raise ValueError(f"the compiled plant loop is not available: {plants.C_LOOP_PROBLEM or 'ATLS_PURE_PYTHON'}")
    cycle = control_cycle or _default_cycle(loop)
    if cycle == "C" and lean.IMPLEMENTATION != "C":
        raise ValueError(f"the lean control cycle is not available: {lean.C_CYCLE_PROBLEM or 'ATLS_PURE_PYTHON'}")
    if cycle == "C" and loop != "C":
        raise ValueError("the lean control cycle runs in the compiled plant loop only")
    return loop, cycle


def run(prepared: Prepared, spec: RunSpec | str, *,
        wrap: Callable[[scalers.Scaler], scalers.Scaler] | None = None,
        plant_loop: str | None = None, control_cycle: str | None = None, lean_stages: bool = True) -> RunResult:
    """Simulate one run (``spec`` or the name of one of the experiment's runs).  ``wrap``, when
    given, wraps the scaler for this run (``atls compare`` times each ``sample`` call this way).
    ``plant_loop`` and ``control_cycle`` choose the implementations (:func:`choose`; by default
    the compiled ones where built: the results are the same); ``lean_stages=False`` runs MuJoCo's
    whole pipeline, also the stages the plant would skip as idle (the same results, slower)."""
    loop, cycle = choose(plant_loop, control_cycle)
    e = prepared.experiment
    if isinstance(spec, str):
        spec = e.run(spec)
    robot = prepared.robot
    built = prepared.scaler(spec)
    scaler = wrap(built.scaler) if wrap is not None else built.scaler
    controller = ComputedTorque(built.dynamics, robot.limits, np.array(e.kp), np.array(e.kv),
                                saturate=e.torque_saturation)
    plant = Plant(robot, saturate_velocity=e.velocity_saturation, lean_stages=lean_stages)
    n_samples = prepared.n_samples
    log = Log(n_samples, robot.n, e.sample_time, plant.h)
    sensor = Sensor(robot.n, n_samples, spec.noise)
    g = np.zeros((3, robot.n))
    prepared.path.evaluate(prepared.path.x_start, g)
    plant.reset(g[0])
    sensor.start(plant.data.qpos, plant.data.qvel)
    _reset(scaler)
    t0 = time.perf_counter()
    timed = _simulate(plant, loop, cycle, scaler, prepared.path, controller, sensor, log, prepared.substeps,
                      e.sample_time, robot.clock_adr)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(log, robot.limits, prepared.path.x_end, prepared.timelaw.t_end,
                              dropouts=sensor.dropouts, torque_held_samples=controller.held,
                              velocity_clip_max=plant.clip_max)
    sim_time = n_samples * e.sample_time
    return RunResult(spec, log, metrics, wall, sim_time / wall if wall > 0 else math.inf,
                     plant_loop=loop, control_cycle=cycle, plant_skipped=plant.skipped_stages,
                     sample_us_median=float(np.median(timed)) * 1e-3 if timed else None)


def _reset(scaler: scalers.Scaler) -> None:
    """``scaler.reset()``; what it raises told as the scaler's failure (:func:`atls.scalers.blame`)."""
    try:
        scaler.reset()
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # SystemExit too: the plugin's, not the user's
        failure = scalers.blame(exc, scaler, "reset")
        if failure is exc:
            raise
        raise failure from exc


def check_samples(result: RunResult, scaler: scalers.Scaler) -> None:
    """A :class:`atls.scalers.ScalerError` for the first sample of ``result`` whose path motion or
    reference is not finite: what the commands check after a run (the cycle checks only the type of
    what ``sample`` returns; :func:`run` itself gives such a run, ``metrics.finite`` false)."""
    log = result.log
    values = np.stack([log.x, log.xdot, log.xddot, log.r, log.rdot])
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    k = int(np.argmax(bad.any(axis=0)))
    field = int(np.argmax(bad[:, k]))
    problem = f"returned {scalers.PathSample._fields[field]} = {float(values[field, k])!r}, not a finite number"
    raise scalers.ScalerError.returned(scaler, problem, k, float(log.t[k]))


def _simulate(plant: Plant, loop: str, cycle: str, scaler: scalers.Scaler, path, controller: ComputedTorque,
              sensor: Sensor, log: Log, substeps: int, T: float, clock_adr: int) -> list[int]:
    """Every control period of the run, in the chosen loop and cycle (the scaler, the path, the
    controller, the sensor and the log all reset; ``clock_adr``: the clock sensor the reference
    callback tells a step's start by); returns the timed ``sample`` calls [ns]."""
    n_samples = log.n_samples
    if cycle == "C":
        with lean.LeanCycle(scaler, path, controller, sensor, log, plant.data, plant.actuator_joint,
                            plant.actuator_gear, T) as lean_cycle:
            plant.run_compiled(lean_cycle.control(), n_samples, substeps, log.clipped_steps)
        return lean_cycle.sample_ns
    callback = ControlCallback(scaler, path, controller, sensor, log, T, plant.h, clock_adr, plant.actuator_joint,
                               plant.actuator_gear)
    if loop == "C":
        plant.run_compiled(functools.partial(callback.sample_now, plant.data), n_samples, substeps,
                           log.clipped_steps)
    else:
        plant.run(callback, n_samples, substeps, log.clipped_steps)
    return callback.sample_ns


def run_all(prepared: Prepared, *, progress: Callable[[RunSpec], None] | None = None) -> list[RunResult]:
    """Every run of the experiment, in order (``progress`` is told of each before it starts)."""
    return _each(prepared, run, progress)


def _each(prepared: Prepared, one: Callable, progress: Callable[[RunSpec], None] | None) -> list:
    """``one(prepared, spec)`` for every run of the experiment, in order, ``progress`` told of each first."""
    out = []
    for spec in prepared.experiment.runs:
        if progress is not None:
            progress(spec)
        out.append(one(prepared, spec))
    return out


def failure_text(exc: Exception) -> str:
    """The one-line reason a run failed, for its row: the scaler's failure as it was told
    (:func:`atls.scalers.failure_of`), another error with its type."""
    return scalers.failure_of(exc) or f"{type(exc).__name__}: {exc}"


def attempt(prepared: Prepared, spec: RunSpec, **options) -> RunResult | RunFailure:
    """:func:`run`, then :func:`check_samples`; a run that fails (its scaler, or anything else that
    raises an Exception) given as a :class:`RunFailure`, so that the other runs go on.  Interrupts
    stop the work as ever."""
    try:
        result = run(prepared, spec, **options)
        check_samples(result, prepared.scaler(spec).scaler)
        return result
    except Exception as exc:
        interrupts.check()  # an interrupt the scaler turned into another exception still stops it all
        return RunFailure(spec, failure_text(exc))


def run_each(prepared: Prepared, *, progress: Callable[[RunSpec], None] | None = None
             ) -> list[RunResult | RunFailure]:
    """Every run of the experiment, in order, each as :func:`attempt` gives it."""
    return _each(prepared, attempt, progress)


def run_warnings(result: RunResult, prepared: Prepared, sample_us: float | None = None) -> list[AtlsWarning]:
    """What a command warns of after a run: a scaler slower than the sample time (``sample_us``: the
    median of its calls [us], by default the run's :attr:`RunResult.sample_us_median`) and a path
    motion that did not reach the end within the duration."""
    e, spec = prepared.experiment, result.spec
    label = f"{e.name}/{spec.name} ({spec.scaler})"
    out: list[AtlsWarning] = []
    median = result.sample_us_median if sample_us is None else sample_us
    if median is not None and median * 1e-6 > e.sample_time:
        out.append(SlowScalerWarning(
            f"{label}: one sample() call takes {median * 1e-3:.3g} ms (median), more than the sample time "
            f"{e.sample_time * 1e3:.3g} ms: this scaler cannot run in real time"))
    if result.metrics.t_complete is None and result.log.length:
        x = float(result.log.x[result.log.length - 1])
        out.append(IncompleteRunWarning(
            f"{label}: did not complete within the duration {e.duration:g} s: x = {x:.6g} at the end, "
            f"x_end = {prepared.path.x_end:g}"))
    return out
