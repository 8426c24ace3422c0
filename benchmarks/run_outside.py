"""Benchmark: a plain ``atls run`` timed from outside, against a bare MuJoCo process on the same model.

What a user sees: the wall time of the whole process
``atls run CONFIG --no-figures --no-recording`` (interpreter start, imports,
config, prepare and its checks, every run of the experiment, metrics, the table,
summary.json), against the wall time of the smallest Python process that does the
same physics: start, ``import mujoco``, load the very model the runs step
(written by this script to an .mjb file first, in the plant's pipeline: with the
stages the plant skips as idle skipped, ``Plant.pipeline()``) and step it in a Python loop of
single ``mj_step`` calls, as many steps as all the runs together.  Figures and the
recording are switched off: they are output work the bare process has no
counterpart of (``--outputs`` times them too).  The two processes alternate,
--repeat times; medians, and the CPU time (user + system) of each, which the
machine's load disturbs less.  It also splits the ``atls run`` process into its
runs (``wall_s`` of summary.json) and the rest (the fixed cost per process), and
prints the in-process ratio of the runs to the bare loop.  Target: ratio <= 1.3.

    python benchmarks/run_outside.py [--repeat 5] [--config paper_cartesian] [--outputs]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import load_average  # benchmarks/machine.py, beside this script

BARE = """
import sys, time
t0 = time.perf_counter()
import mujoco
m = mujoco.MjModel.from_binary_path(sys.argv[1])
d = mujoco.MjData(m)
step = mujoco.mj_step
t1 = time.perf_counter()
for _ in range(int(sys.argv[2])):
    step(m, d)
print(time.perf_counter() - t1, t1 - t0)
"""


def timed(cmd: list[str], cwd: Path) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, its stdout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, text=True).stdout
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper_cartesian", help="experiment file or built-in name")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--outputs", action="store_true", help="also time atls run with its figures and recording")
    args = ap.parse_args()
    import mujoco

    from atls.experiment.config import load_experiment
    from atls.sim.plant import Plant
    from atls.experiment.prepare import prepare

    e = load_experiment(args.config)
    p = prepare(e, build_scalers=False)
    steps = len(e.runs) * p.n_samples * p.substeps
    config = str(Path(args.config).resolve()) if Path(args.config).is_file() else args.config
    atls_cmd = [sys.executable, "-m", "atls.cli", "run", config, "--out", "out", "--force"]
    cases = {"atls run": atls_cmd + ["--no-figures", "--no-recording"]}
    if args.outputs:
        cases["atls run, figures and recording"] = atls_cmd
    print(f"before: {load_average(cpus=True)}")
    res: dict[str, list[tuple[float, float, float]]] = {k: [] for k in [*cases, "bare"]}
    with tempfile.TemporaryDirectory() as tmp:
        mjb = Path(tmp) / "model.mjb"
        with Plant(p.robot).pipeline():  # the bare process steps the physics the runs step
            mujoco.mj_saveModel(p.robot.mj_model, str(mjb), None)
        bare_cmd = [sys.executable, "-c", BARE, str(mjb), str(steps)]
        for _ in range(args.repeat):
            for name, cmd in cases.items():
                wall, cpu, _ = timed(cmd, Path(tmp))
                summary = json.loads((Path(tmp) / "out" / e.name / "summary.json").read_text())
                res[name].append((wall, cpu, sum(r["wall_s"] for r in summary["runs"])))
            wall, cpu, out = timed(bare_cmd, Path(tmp))
            res["bare"].append((wall, cpu, float(out.split()[0])))
    med = {k: [statistics.median(x[i] for x in v) for i in range(3)] for k, v in res.items()}
    bw, bc, bl = med["bare"]
    print(f"experiment {e.name}: {len(e.runs)} runs, {steps} physics steps in all; medians of {args.repeat}")
    print(f"  {'process':<36}{'wall s':>8}{'CPU s':>8}{'runs s':>8}{'rest s':>8}")
    for k, (w, c, r) in med.items():
        print(f"  {k:<36}{w:8.3f}{c:8.3f}{r:8.3f}{w - r:8.3f}")
    for k in cases:
        w, c, r = med[k]
        paired = [a[0] / b[0] for a, b in zip(res[k], res["bare"])]
        print(f"  ratio {k} / bare process: wall {w / bw:6.3f} (target <= 1.3), CPU {c / bc:6.3f};  "
              f"each repetition {' '.join(f'{x:.2f}' for x in paired)}")
        print(f"  ratio of its runs to the bare loop (in-process): {r / bl:6.3f};  fixed cost per process "
              f"{w - r:.3f} s against the bare process's {bw - bl:.3f} s")
    print(f"after: {load_average(cpus=True)}")


if __name__ == "__main__":
    main()
