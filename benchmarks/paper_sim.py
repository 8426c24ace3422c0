"""Benchmark: the paper's 14-s filter run against bare MuJoCo stepping of the same model.

Prints, as medians over --repeat repetitions in one process, each repetition
running every case once in turn (so that the machine's load falls on all of them
alike): the wall time of the full run (scaler + control + logging + velocity
saturation + physics) as ``atls run`` runs it (the compiled plant loop with the
lean control cycle where they are built), the same run with the compiled loop
and the reference cycle, and with the Python loop and the reference cycle as a
MuJoCo callback (the implementation before issue 14); the wall time of bare
``mj_step`` for the same number of physics steps (a Python loop of single steps,
one ``mj_step(m, d, nstep=N)`` call, and the compiled loop with the saturation
(7) and no controller); their ratios, the same-run ratio new / old, and the
load average before and after.  Target: ratio full / bare loop <= 1.3.

Where the plant skips MuJoCo's idle constraint stage (:func:`atls.sim.plant.constraint_free`),
the bare loops are timed twice: with the model's own pipeline, and in the plant's
(``Plant.pipeline()``, the stage skipped as in the run).  The ratio against the
latter is the one that counts: it compares the run with the same physics.

    python benchmarks/paper_sim.py [--repeat 5] [--run filter] [--config paper_cartesian]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from atls.experiment import run as runs
from atls.experiment.config import load_experiment
from atls.sim.plant import Plant
from atls.experiment.prepare import prepare

from machine import load_average  # benchmarks/machine.py, beside this script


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


def bare_compiled(robot, n_samples: int, substeps: int) -> float:
    """The compiled substep loop with the saturation (7), no controller: the floor of the full run."""
    p = Plant(robot)
    clipped = np.zeros(n_samples, dtype=np.int32)
    t0 = time.perf_counter()
    p.run_compiled(None, n_samples, substeps, clipped)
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
    compiled = runs.PLANT_LOOP == "C"
    plant = Plant(s.robot)

    def in_pipeline(bare):
        def timed() -> float:
            with plant.pipeline():
                return bare(s.robot.mj_model, steps)
        return timed

    cases = {
        "full": lambda: runs.run(s, spec).wall_s,
        "full, Python loop + reference cycle (before)": lambda: runs.run(s, spec, plant_loop="Python").wall_s,
        "loop": in_pipeline(bare_loop),
        "batch": in_pipeline(bare_batch),
    }
    if plant.skipped_stages:
        cases["loop, all stages"] = lambda: bare_loop(s.robot.mj_model, steps)
    if compiled:
        cases["full, compiled loop + reference cycle"] = lambda: runs.run(s, spec, control_cycle="Python").wall_s
        cases["bare compiled"] = lambda: bare_compiled(s.robot, s.n_samples, s.substeps)
    print(f"before: {load_average(cpus=True)}")
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeat):
        for k, f in cases.items():
            times[k].append(f())
    med = {k: statistics.median(v) for k, v in times.items()}
    paired = [a / b for a, b in zip(times["full"], times["full, Python loop + reference cycle (before)"])]
    f, lp, b = med["full"], med["loop"], med["batch"]
    integrator = mujoco.mjtIntegrator(s.robot.mj_model.opt.integrator).name
    print(f"experiment {e.name}, run {spec.name} ({spec.scaler}), {sim_time:.3f} s simulated, "
          f"{s.n_samples} control samples, {steps} physics steps ({integrator}, "
          f"h = {s.robot.mj_model.opt.timestep:g} s); medians of {args.repeat}")
    print(f"  full run (plant loop {runs.PLANT_LOOP}, control cycle {runs.CONTROL_CYCLE}): "
          f"{f:8.3f} s   real-time factor {sim_time / f:6.2f}")
    for k in ("full, compiled loop + reference cycle", "full, Python loop + reference cycle (before)"):
        if k in med:
            print(f"  {k + ':':<52}{med[k]:8.3f} s   real-time factor {sim_time / med[k]:6.2f}")
    skipped = ", ".join(plant.skipped_stages)
    where = f" ({skipped} stage skipped as in the run)" if skipped else ""
    print(f"  bare mj_step, Python loop of single steps{where}: {lp:8.3f} s   real-time factor {sim_time / lp:6.2f}")
    print(f"  bare mj_step(m, d, nstep={steps}){where}: {b:8.3f} s   real-time factor {sim_time / b:6.2f}")
    if "loop, all stages" in med:
        a = med["loop, all stages"]
        pairs = [x / y for x, y in zip(times["loop"], times["loop, all stages"])]
        print(f"  bare mj_step, Python loop, every stage of the model's pipeline: {a:8.3f} s   (skipping {skipped}: "
              f"same-run ratio median {statistics.median(pairs):5.3f}, each {' '.join(f'{x:.2f}' for x in pairs)})")
    if "bare compiled" in med:
        print(f"  bare compiled loop with (7), no controller:         {med['bare compiled']:8.3f} s")
    print(f"  ratio full / bare loop:  {f / lp:6.3f}   (target <= 1.3)")
    for k in ("full, compiled loop + reference cycle", "full, Python loop + reference cycle (before)"):
        if k in med:
            print(f"  ratio {k} / bare loop: {med[k] / lp:6.3f}")
    print(f"  ratio full / bare batch: {f / b:6.3f}")
    if "loop, all stages" in med:
        print(f"  ratio full / bare loop with every stage: {f / med['loop, all stages']:6.3f}")
    print(f"  same-run ratio full / before: median {statistics.median(paired):6.3f} "
          f"(each repetition: {' '.join(f'{x:.2f}' for x in paired)})")
    print(f"  control cycle overhead: {(f - lp) / s.n_samples * 1e6:6.2f} us per {e.sample_time * 1e3:g} ms sample")
    print(f"after: {load_average(cpus=True)}")


if __name__ == "__main__":
    main()
