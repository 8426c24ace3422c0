"""Benchmark: the same 40-run sweep with 1 and with all workers, on the local pool and on a local Ray instance.

The sweep: the paper's experiment (14 s simulated per run), scalers ``none`` and
``atls``, noise at the paper's amplitude and at 2x, 10 seeds each.  For each
backend and worker count it prints the wall time of the runs (from the start of
the sweep, worker start-up included, to the last row written; a local Ray
instance's own start is timed apart, as a cluster pays it once), the runs per
minute, and the parallel efficiency: the throughput with N workers over N times
the throughput with 1.  Targets: efficiency >= 0.85 locally, and Ray's
throughput within 15 % of the local pool's.  The cases run interleaved (local 1,
Ray 1, local N, Ray N); ``--repeat R`` runs them R times and keeps the best of
each.  The load average is printed after every case, since other processes
take cores from the workers.

    python benchmarks/sweep.py [--workers N] [--seeds 10] [--backends local,ray] [--duration 14] [--repeat 1]

``--builds`` counts instead what the sweep pays for the scalers' preparation (TOPP-RA's profile,
the look-ahead's backward pass, about 0.1 s each): the paper sweep's first --seeds seeds (runs cut
to 0.05 s) dealt round-robin to N fresh worker processes, each running its points as a sweep worker
does (``atls.sweep.execute``) and counting the calls of ``atls.scalers.build``.  Once per worker and
variant (scaler, options, model mismatch, gains) is at most N x variants builds per scaler; the
last column is what building once per run would cost.

    python benchmarks/sweep.py --builds [--workers N] [--seeds 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from atls import sweep as sw
from atls.experiment.builtins import experiment_file
from atls.sweep.threads import default_workers
from atls.sweep.raycluster import ray_session

from machine import load_average  # benchmarks/machine.py, beside this script

SWEEP = """
[sweep]
run = "filter_noise"
seeds = {seeds}
noise_scale = [1.0, 2.0]
scaler = ["none", "atls"]
"""


def make_sweep(tmp: Path, seeds: int, duration: float) -> sw.Sweep:
    text = experiment_file("paper_cartesian").read_text().replace("duration = 14.0", f"duration = {duration}").replace(
        'name = "paper_cartesian"', 'name = "bench_sweep"')
    p = tmp / "bench_sweep.toml"
    p.write_text(text + SWEEP.format(seeds=seeds))
    return sw.load_sweep(p)


def _worker_builds(job: sw.Job, points: list[dict]) -> tuple[dict[str, list[float]], float]:
    """In a fresh worker process: run ``points`` as a sweep worker does (:func:`atls.sweep.execute`),
    timing every scaler build (call of :func:`atls.scalers.build`), per scaler; and the wall time."""
    from atls import scalers

    seconds: dict[str, list[float]] = {}
    build = scalers.build

    def counting(name, context, options=None):
        t0 = time.perf_counter()
        try:
            return build(name, context, options)
        finally:
            seconds.setdefault(name, []).append(time.perf_counter() - t0)

    scalers.build = counting
    t0 = time.perf_counter()
    rows = [sw.execute(job, p) for p in points]
    failed = [r for r in rows if r["status"] != "ok"]
    assert not failed, failed[0]["error"]
    return seconds, time.perf_counter() - t0


def measure_builds(tmp: Path, seeds: int, workers: int) -> None:
    """The scaler builds the paper sweep pays (see the module text): its first ``seeds`` seeds with
    runs of 0.05 s, the points dealt round-robin to ``workers`` fresh processes."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    text = experiment_file("paper_cartesian_sweep").read_text().replace("duration = 14.0", "duration = 0.05")
    p = tmp / "paper_cartesian_sweep.toml"
    p.write_text(text)
    s = sw.load_sweep(p).limited(seeds)
    job = sw.Job.of(s)
    points = list(s.points)
    print(f"builds: the paper sweep's first {seeds} seeds ({len(points)} runs of 0.05 s) on {workers} fresh worker "
          f"processes; before: {load_average()}")
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        done = list(pool.map(_worker_builds, [job] * workers, [points[i::workers] for i in range(workers)]))
    runs: dict[str, int] = {}
    variants: dict[str, set] = {}
    for q in points:
        runs[q["scaler"]] = runs.get(q["scaler"], 0) + 1
        variants.setdefault(q["scaler"], set()).add((q["mass_scale"], q["friction_scale"], q["kp_scale"],
                                                     q["kv_scale"], q["tau_scale"], q["qdot_scale"]))
    print(f"  {'scaler':<16}{'runs':>6}{'variants':>10}{'builds':>8}{'at most':>9}{'paid s':>8}{'median s':>10}"
          f"{'per run would be s':>20}")
    for name in runs:
        times = [x for t, _ in done for x in t.get(name, [])]
        med = statistics.median(times) if times else 0.0
        print(f"  {name:<16}{runs[name]:>6}{len(variants[name]):>10}{len(times):>8}{workers * len(variants[name]):>9}"
              f"{sum(times):>8.2f}{med:>10.3f}{med * runs[name]:>20.2f}")
    print("  (the first build of toppra in a worker includes importing toppra)")
    print(f"  workers' wall time: {' '.join(f'{w:.1f} s' for _, w in done)};  after: {load_average()}")


def measure(s: sw.Sweep, out: Path, backend: str, workers: int) -> tuple[float, int, float]:
    """(wall time of the runs, runs, Ray start time or 0)."""
    if backend == "ray":
        t0 = time.perf_counter()
        with ray_session(workers, None):
            start = time.perf_counter() - t0
            res = sw.run_sweep(s, out, workers=workers, backend="ray", force=True, progress=False, report=False)
        return res.wall_s, res.new_runs, start
    res = sw.run_sweep(s, out, workers=workers, backend="local", force=True, progress=False, report=False)
    return res.wall_s, res.new_runs, 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=default_workers(), help="N (default: all cores)")
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds per cell (4 cells; default 10: 40 runs; with --builds the paper sweep's first 5)")
    ap.add_argument("--duration", type=float, default=14.0, help="simulated seconds per run (default 14)")
    ap.add_argument("--backends", default="local,ray", help="comma-separated: local, ray (default both)")
    ap.add_argument("--repeat", type=int, default=1, help="measure each case this many times, keep the best")
    ap.add_argument("--builds", action="store_true", help="measure the scaler builds a sweep pays instead")
    args = ap.parse_args()
    if args.builds:
        with tempfile.TemporaryDirectory() as d:
            measure_builds(Path(d), args.seeds or 5, args.workers)
        return
    backends = [b for b in args.backends.split(",") if b]
    if "ray" in backends:
        try:
            import ray  # noqa: F401
        except ImportError:
            print(f"skipping ray: {sw.RAY_INSTALL}")
            backends.remove("ray")
    n = args.workers
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        seeds = args.seeds or 10
        s = make_sweep(tmp, seeds, args.duration)
        print(f"sweep: {len(s.points)} runs of {args.duration:g} s simulated (paper experiment; none, atls; "
              f"noise x1, x2; {seeds} seeds); {os.cpu_count()} CPUs, {default_workers()} usable")
        print(f"before: {load_average()}")
        rates: dict[tuple[str, int], float] = {}
        # interleaved (local 1, ray 1, local N, ray N), so that the pairs compared run close in time;
        # with --repeat, the best of the repeats counts (other processes only ever slow a run down)
        for _ in range(args.repeat):
            for w in dict.fromkeys((1, n)):
                for b in backends:
                    wall, runs, start = measure(s, tmp / f"{b}{w}", b, w)
                    rate = runs / wall * 60
                    rates[(b, w)] = max(rates.get((b, w), 0.0), rate)
                    extra = f" (Ray start {start:.1f} s, not included)" if b == "ray" else ""
                    print(f"  {b:5s} {w:2d} worker{'s' if w > 1 else ' '}: {runs} runs in {wall:6.1f} s = "
                          f"{rate:6.1f} runs/min{extra}   [{load_average()}]", flush=True)
        print("results" + (f" (best of {args.repeat})" if args.repeat > 1 else "") + ":")
        for b in backends:
            if n > 1:
                eff = rates[(b, n)] / (n * rates[(b, 1)])
                target = "  (target >= 0.85)" if b == "local" else ""
                print(f"  {b:5s} parallel efficiency with {n} workers: {eff:.3f}{target}")
        if "local" in backends and "ray" in backends:
            for w in dict.fromkeys((1, n)):
                r = rates[("ray", w)] / rates[("local", w)]
                print(f"  ray / local throughput with {w} worker{'s' if w > 1 else ''}: {r:.3f}  "
                      f"(target >= 0.85, within 15 %)")
        print(f"after: {load_average()}")


if __name__ == "__main__":
    main()
