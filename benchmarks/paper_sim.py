"""Benchmark: the paper's 14-s filter run against bare MuJoCo stepping of the same model.

Prints, as medians over --repeat repetitions in one process: the wall time of
the full run (KBE + filter + computed torque + logging + velocity saturation +
physics), the wall time of bare ``mj_step`` for the same number of physics
steps (a Python loop of single steps, and one ``mj_step(m, d, nstep=N)`` call),
their ratios, and the real-time factor.  Target: ratio <= 1.3 against the
Python loop.

    python benchmarks/paper_sim.py [--repeat 5] [--run filter] [--config experiments/paper_cartesian.toml]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from atls.config import load_experiment
from atls.prepare import prepare
from atls.run import run


def bare_loop(model: mujoco.MjModel, steps: int) -> float:
    d = mujoco.MjData(model)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(model, d)
    return time.perf_counter() - t0


def bare_batch(model: mujoco.MjModel, steps: int) -> float:
    d = mujoco.MjData(model)
    t0 = time.perf_counter()
    mujoco.mj_step(model, d, nstep=steps)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper_cartesian", help="experiment file or built-in name")
    ap.add_argument("--run", default="filter", help="run name in the config (default: filter)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    e = load_experiment(args.config)
    s = prepare(e)
    spec = e.run(args.run)
    steps = s.n_samples * s.substeps
    sim_time = s.n_samples * e.sample_time
    full, loop, batch = [], [], []
    for _ in range(args.repeat):
        full.append(run(s, spec).wall_s)
        loop.append(bare_loop(s.robot.mj_model, steps))
        batch.append(bare_batch(s.robot.mj_model, steps))
    f, lp, b = (statistics.median(v) for v in (full, loop, batch))
    print(f"experiment {e.name}, run {spec.name} ({spec.scaler}), {sim_time:.3f} s simulated, "
          f"{s.n_samples} control samples, {steps} physics steps "
          f"({mujoco.mjtIntegrator(s.robot.mj_model.opt.integrator).name}, h = {s.robot.mj_model.opt.timestep:g} s); "
          f"medians of {args.repeat}")
    print(f"  full run (scaler + control + log + plant): {f:8.3f} s   real-time factor {sim_time / f:6.2f}")
    print(f"  bare mj_step, Python loop of single steps: {lp:8.3f} s   real-time factor {sim_time / lp:6.2f}")
    print(f"  bare mj_step(m, d, nstep={steps}):        {b:8.3f} s   real-time factor {sim_time / b:6.2f}")
    print(f"  ratio full / bare loop:  {f / lp:6.3f}   (target <= 1.3)")
    print(f"  ratio full / bare batch: {f / b:6.3f}")
    print(f"  control cycle overhead: {(f - lp) / s.n_samples * 1e6:6.2f} us per 1 ms sample")


if __name__ == "__main__":
    main()
