"""Benchmark: the cost of one control cycle without the physics, per robot, reference and lean.

One cycle is what the 1 kHz controller does at a sampling instant: measure (with
noise), the scaler (KBE (9)-(15) + filter (17)-(31) for ``atls``), the joint
reference (1), (3), (4), computed torque (8) and saturation (6), the write to
``data.ctrl`` and the log row.  Two implementations, with the same bits:

* reference: :class:`atls.sim.control.ControlCallback`, called directly with MuJoCo's
  time and clock set to each sampling instant (the MuJoCo callback of the Python
  plant loop, the implementation before issue 14);
* lean: :class:`atls.sim.cycle.LeanCycle`'s per-sample callable, as the compiled plant
  loop calls it (the default where ``atls.sim._ccycle`` is built).

The robot is held at the path's start plus a small offset, so no physics step is
timed.  The two alternate in blocks of 1000 cycles, so that the machine's load
falls on both alike.  Prints the medians and 90th percentiles in microseconds,
their ratio, and the load average; target on the Panda: lean <= 12 us.

    python benchmarks/control_cycle.py [--cycles 20000] [--scaler atls]
    python benchmarks/control_cycle.py --versus atls,atls3 [--experiment panda_franka]

``--versus a,b`` times the lean cycles of two scalers side by side instead (alternating blocks on
one experiment, by default ``panda_franka``, whose Panda declares Franka's interface limits: the
third-order scalers' KBE there holds every constraint) and prints their medians and ratio b / a.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import numpy as np

from atls.sim import cycle
from atls import scalers
from atls.experiment.config import load_experiment
from atls.sim.control import ComputedTorque, ControlCallback
from atls.sim.log import Log
from atls.sim.noise import NoiseSpec, Sensor
from atls.sim.plant import Plant
from atls.experiment.prepare import prepare
from atls.sim.dynamics3 import InverseDynamics3

from machine import load_average  # benchmarks/machine.py, beside this script

EXPERIMENTS = ["paper_cartesian", "planar_2r_spline", "ur5_ellipse", "panda_spline"]
BLOCK = 1000


class _Case:
    """One implementation's cycle on its own plant, log, sensor and scaler."""

    def __init__(self, prepared, scaler_name: str, cycles: int, lean: bool) -> None:
        e, robot = prepared.experiment, prepared.robot
        dyn = InverseDynamics3(robot)  # the third-order constraints' model (the same bits for the others)
        scaler = scalers.build(scaler_name, prepared.context(dyn))
        ctl = ComputedTorque(dyn, robot.limits, np.array(e.kp), np.array(e.kv))
        self.plant = plant = Plant(robot)
        self.log = log = Log(cycles, robot.n, e.sample_time, plant.h)
        sensor = Sensor(robot.n, cycles, NoiseSpec("uniform", 1e-3, 1e-2, 1))
        g = np.zeros((3, robot.n))
        prepared.path.evaluate(prepared.path.x_start, g)
        plant.reset(g[0])
        plant.data.qpos[:] += 1e-3
        sensor.start(plant.data.qpos, plant.data.qvel)
        scaler.reset()
        self.T, self.clock = e.sample_time, robot.clock_adr
        self.lean = None
        if lean:
            self.lean = cycle.LeanCycle(scaler, prepared.path, ctl, sensor, log, plant.data, plant.actuator_joint,
                                        plant.actuator_gear, e.sample_time).__enter__()
            self.call = self.lean.control()
        else:
            cb = ControlCallback(scaler, prepared.path, ctl, sensor, log, e.sample_time, plant.h, robot.clock_adr,
                                 plant.actuator_joint, plant.actuator_gear)
            m, d = plant.model, plant.data
            self.call = lambda: cb(m, d)
        self.k = 0

    def block(self, out: list[int]) -> None:
        d, clock, call, pc = self.plant.data, self.clock, self.call, time.perf_counter_ns
        for k in range(self.k, self.k + BLOCK):
            d.time = t = k * self.T
            d.sensordata[clock] = t
            t0 = pc()
            call()
            out.append(pc() - t0)
        self.k += BLOCK

    def close(self) -> None:
        if self.lean is not None:
            self.lean.__exit__(None, None, None)


def time_cycles(name: str, cycles: int, scaler_name: str) -> tuple[list[float], list[float], int]:
    """Per-cycle times [ns] of the reference and the lean cycle (empty where it is not built)."""
    s = prepare(load_experiment(name), build_scalers=False)
    blocks = max(1, cycles // BLOCK)
    ref = _Case(s, scaler_name, blocks * BLOCK, lean=False)
    lean = _Case(s, scaler_name, blocks * BLOCK, lean=True) if cycle.IMPLEMENTATION == "C" else None
    t_ref: list[int] = []
    t_lean: list[int] = []
    gc.disable()
    try:
        for _ in range(blocks):
            ref.block(t_ref)
            if lean is not None:
                lean.block(t_lean)
    finally:
        gc.enable()
        if lean is not None:
            lean.close()
    assert ref.log.length == blocks * BLOCK, "the callback skipped a sampling instant"
    if lean is not None:
        assert lean.log.length == blocks * BLOCK
        assert np.array_equal(lean.log.table, ref.log.table, equal_nan=True), "the lean cycle logged other values"
    return t_ref, t_lean, s.robot.n


def time_versus(name: str, cycles: int, first: str, second: str) -> tuple[list[int], list[int]]:
    """Per-cycle times [ns] of the lean cycles of two scalers on ``name``, in alternating blocks."""
    s = prepare(load_experiment(name), build_scalers=False)
    blocks = max(1, cycles // BLOCK)
    cases = [_Case(s, n, blocks * BLOCK, lean=True) for n in (first, second)]
    times: tuple[list[int], list[int]] = ([], [])
    gc.disable()
    try:
        for _ in range(blocks):
            for case, out in zip(cases, times):
                case.block(out)
    finally:
        gc.enable()
        for case in cases:
            case.close()
    return times


def _stats(ts: list[int]) -> tuple[float, float]:
    ts = sorted(ts)
    return statistics.median(ts) / 1e3, ts[int(0.9 * len(ts))] / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--scaler", default="atls")
    ap.add_argument("--versus", default=None, help="a,b: the lean cycles of two scalers side by side")
    ap.add_argument("--experiment", default="panda_franka", help="the experiment of --versus")
    args = ap.parse_args()
    from atls.core.filter import IMPLEMENTATION
    from atls.core.filter3 import IMPLEMENTATION as IMPLEMENTATION3

    if args.versus:
        a, b = args.versus.split(",")
        print(f"lean control cycle without physics on {args.experiment}, {a} against {b}; filter cores "
              f"{IMPLEMENTATION} / {IMPLEMENTATION3}, {args.cycles} cycles each; {load_average()}")
        time_versus(args.experiment, 2 * BLOCK, a, b)  # warm-up, not timed
        ta, tb = time_versus(args.experiment, args.cycles, a, b)
        (ma, pa), (mb, pb) = _stats(ta), _stats(tb)
        print(f"{a:<18} median {ma:8.2f} us  p90 {pa:8.2f} us")
        print(f"{b:<18} median {mb:8.2f} us  p90 {pb:8.2f} us")
        print(f"ratio {b} / {a}: {mb / ma:.2f} (median), {pb / pa:.2f} (p90); after: {load_average()}")
        return

    print(f"control cycle without physics, scaler {args.scaler}, filter core {IMPLEMENTATION}, lean cycle "
          f"{cycle.IMPLEMENTATION}, {args.cycles} cycles each; {load_average()}")
    print(f"{'experiment':<20}{'joints':>7}{'ref median us':>15}{'ref p90':>9}{'lean median us':>16}{'lean p90':>10}"
          f"{'lean/ref':>10}{'lean of 1 ms':>14}")
    time_cycles(EXPERIMENTS[0], 2 * BLOCK, args.scaler)  # warm-up, not timed: the first case ran 40 % slow
    for name in EXPERIMENTS:
        t_ref, t_lean, n = time_cycles(name, args.cycles, args.scaler)
        med, p90 = _stats(t_ref)
        line = f"{name:<20}{n:>7}{med:>15.2f}{p90:>9.2f}"
        if t_lean:
            lmed, lp90 = _stats(t_lean)
            line += f"{lmed:>16.2f}{lp90:>10.2f}{lmed / med:>10.2f}{lmed / 1e3:>14.1%}"
        print(line)
    print(f"after: {load_average()}")


if __name__ == "__main__":
    main()
