"""Benchmark: the cost of one control cycle without the physics, per robot.

One cycle is what the 1 kHz control callback does at a sampling instant:
measure (with noise), the scaler (KBE (9)-(15) + filter (17)-(31) for ``atls``),
the joint reference (1), (3), (4), computed torque (8) and saturation (6), the
write to ``data.ctrl`` and the log row.  The callback is called directly with
MuJoCo's time and clock set to each sampling instant, the robot held at the
path's start plus a small offset, so no physics step is timed.  Prints the
median and 90th percentile in microseconds; target on the Panda: <= 50 us.

    python benchmarks/control_cycle.py [--cycles 20000] [--scaler atls]
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import numpy as np

from atls import scalers
from atls.config import load_experiment
from atls.control import ComputedTorque, ControlCallback
from atls.log import Log
from atls.noise import NoiseSpec, Sensor
from atls.plant import Plant
from atls.robots import InverseDynamics
from atls.prepare import prepare

EXPERIMENTS = ["paper_cartesian", "planar_2r_spline", "ur5_ellipse", "panda_spline"]


def time_cycles(name: str, cycles: int, scaler_name: str) -> tuple[float, float, int]:
    e = load_experiment(name)
    s = prepare(e, build_scalers=False)
    robot = s.robot
    dyn = InverseDynamics(robot)
    scaler = scalers.build(scaler_name, s.context(dyn))
    ctl = ComputedTorque(InverseDynamics(robot), robot.limits, np.array(e.kp), np.array(e.kv))
    plant = Plant(robot)
    log = Log(cycles, robot.n, e.sample_time, plant.h)
    sensor = Sensor(robot.n, cycles, NoiseSpec("uniform", 1e-3, 1e-2, 1))
    cb = ControlCallback(scaler, s.path, ctl, sensor, log, e.sample_time, plant.h, robot.clock_adr,
                         plant.actuator_joint, plant.actuator_gear)
    g = np.zeros((3, robot.n))
    s.path.evaluate(s.path.x_start, g)
    plant.reset(g[0])
    m, d = plant.model, plant.data
    d.qpos[:] += 1e-3
    cb.reset()
    clock = robot.clock_adr
    pc = time.perf_counter_ns
    ts = [0] * cycles
    gc.disable()
    try:
        for k in range(cycles):
            t = k * e.sample_time
            d.time = t
            d.sensordata[clock] = t
            t0 = pc()
            cb(m, d)
            ts[k] = pc() - t0
    finally:
        gc.enable()
    assert cb.k == cycles, "the callback skipped a sampling instant"
    ts.sort()
    return statistics.median(ts) / 1e3, ts[int(0.9 * cycles)] / 1e3, robot.n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--scaler", default="atls")
    args = ap.parse_args()
    from atls.filter import IMPLEMENTATION

    print(f"control cycle without physics, scaler {args.scaler}, filter core {IMPLEMENTATION}, "
          f"{args.cycles} cycles each")
    print(f"{'experiment':<20}{'joints':>7}{'median us':>11}{'p90 us':>9}{'of 1 ms':>9}")
    for name in EXPERIMENTS:
        med, p90, n = time_cycles(name, args.cycles, args.scaler)
        print(f"{name:<20}{n:>7}{med:>11.2f}{p90:>9.2f}{med / 1e3:>9.1%}")


if __name__ == "__main__":
    main()
