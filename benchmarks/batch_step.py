"""Benchmark: ``mujoco.batch`` lockstep stepping against the compiled substep loop, per physics step.

A sweep's runs of one model could step in lockstep: ``mujoco.batch.Batch`` steps
``nsim`` simulations on a thread pool, and the control and the velocity
saturation (7) would be vectorised across the runs.  The saturation acts after
every physics step, so lockstep stepping is one ``Batch.step(nstep=1)`` call and
one clip of the bound ``(nsim, n)`` qvel per substep.  This times the physics
and (7) alone (constant torques, no controller: the part lockstep could speed
up), per simulated physics step, for the paper's model:

* ``compiled``: ``nsim`` runs one after the other in ``atls.sim.plant.Plant.run_compiled``
  (what a sweep worker does);
* ``batch``: one ``Batch`` of ``nsim`` simulations, stepped in lockstep as above,
  on 1 thread and on all cores; ``batch, nstep=10`` skips (7) between the
  substeps (not the plant's eq. (7): a floor for what lockstep could reach).

It prints medians over ``--repeat`` and the ratios batch / compiled.  A sweep
already runs one run per core, so the 1-thread figures are the ones to compare;
the all-core batch is set against ``compiled`` divided by the core count.

    python benchmarks/batch_step.py [--nsim 1,8,64] [--samples 2000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import mujoco.batch
import numpy as np

from atls.experiment import builtins
from atls.sim.plant import Plant
from atls.sim.robots import load_robot

from machine import load_average  # benchmarks/machine.py, beside this script

SUBSTEPS = 10


def compiled(robot, nsim: int, samples: int) -> float:
    """Seconds per physics step: ``nsim`` runs of ``samples`` periods, one after the other."""
    plants = [Plant(robot) for _ in range(nsim)]
    for p in plants:
        p.reset(np.zeros(robot.n))
        p.data.ctrl[:] = 3.0
    clipped = np.zeros(samples, dtype=np.int32)
    t0 = time.perf_counter()
    for p in plants:
        p.run_compiled(None, samples, SUBSTEPS, clipped)
    return (time.perf_counter() - t0) / (nsim * samples * SUBSTEPS)


def batched(robot, nsim: int, samples: int, nthread: int, saturate: bool = True) -> float:
    """Seconds per physics step: ``nsim`` simulations in lockstep, (7) after every substep, in the
    plant's pipeline (the stages it skips as idle skipped, as in ``compiled``)."""
    with Plant(robot).pipeline():
        return _lockstep(robot, nsim, samples, nthread, saturate)


def _lockstep(robot, nsim: int, samples: int, nthread: int, saturate: bool) -> float:
    b = mujoco.batch.Batch(robot.mj_model, nsim=nsim, nthread=nthread)
    qvel = b.bind("qvel")
    b.ctrl = 3.0
    lo, hi = np.asarray(robot.limits.qdot_min), np.asarray(robot.limits.qdot_max)
    t0 = time.perf_counter()
    for _ in range(samples):
        if saturate:
            for _ in range(SUBSTEPS):
                b.step()
                np.clip(qvel, lo, hi, out=qvel)
        else:
            b.step(nstep=SUBSTEPS)
    return (time.perf_counter() - t0) / (nsim * samples * SUBSTEPS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nsim", default="1,8,64", help="simulations per batch, comma-separated (default 1,8,64)")
    ap.add_argument("--samples", type=int, default=2000, help="control periods per simulation (default 2000)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    robot = load_robot(builtins.model_file("cartesian_planar"))
    cores = os.cpu_count() or 1
    print(f"paper model, {SUBSTEPS} RK4 steps per period, {args.samples} periods per simulation; "
          f"ns per physics step, medians of {args.repeat}; {load_average(cpus=True)}")
    print(f"{'nsim':>5} {'compiled':>9} {'batch 1 thr':>12} {'batch all':>10} {'nstep=10':>9}"
          f" {'batch1/compiled':>16} {'batch all/(compiled/cores)':>27}")
    for nsim in (int(s) for s in args.nsim.split(",")):
        runs = {"c": [], "b1": [], "ba": [], "bn": []}
        for _ in range(args.repeat):  # interleaved, so that the load falls on every case alike
            runs["c"].append(compiled(robot, nsim, args.samples))
            runs["b1"].append(batched(robot, nsim, args.samples, 1))
            runs["ba"].append(batched(robot, nsim, args.samples, 0))
            runs["bn"].append(batched(robot, nsim, args.samples, 1, saturate=False))
        c, b1, ba, bn = (statistics.median(v) * 1e9 for v in runs.values())
        print(f"{nsim:>5} {c:>9.0f} {b1:>12.0f} {ba:>10.0f} {bn:>9.0f} {b1 / c:>16.3f} {ba / (c / cores):>27.3f}")
    print(f"after: {load_average(cpus=True)}")


if __name__ == "__main__":
    main()
