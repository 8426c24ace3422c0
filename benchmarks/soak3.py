#!/usr/bin/env python
"""Soak of the third-order filter (atls/core/filter3.py): random steps across extreme and degenerate inputs.

    python benchmarks/soak3.py [--steps 1e8] [--python-steps 1e6] [--seed 0] [--json FILE]

Episodes of random length (100 to 30,000 steps) with T from 1e-9 to 1e3 s and a random initial state
(up to 1e15 in position); per episode a mode for the bounds: held, redrawn every step, piecewise
constant, or shrinking (every bound multiplied by a factor in [0.9, 1) each step, so that the state is
left outside).  Each bound's magnitude is log-uniform in [1e-9, 1e9] (the two sides of a range drawn
independently, so ratios up to 1e18), and sometimes infinite, NaN, tiny (1e-200), huge (1e300), zero,
a range that excludes zero or an empty one.  References: ramps and parabolas with jumps, NaN, inf, 1e120,
1e308.

Counted on every step of the C core (the whole stream): non-finite outputs or states, jerk-bound
crossings (``xdddot`` outside the conditioned jerk range whenever that range is not empty, exact; the
range from an independent :class:`atls.core.filter3.BoundConditioner3`), exceptions, infeasible steps.
The Python core runs the same stream on its first ``--python-steps`` steps (a prefix: it is about 30
times slower), compared bit for bit (outputs and state); after a difference it is resynchronised.
Exit status 1 on any non-finite output, jerk crossing, exception or difference.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import random
import struct
import sys
import time
from pathlib import Path

try:
    import atls.core.filter3 as f3
except ImportError:  # run from a checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import atls.core.filter3 as f3

from atls.core.filter3 import ATLSFilter3, BoundConditioner3

INF = math.inf
NAN = math.nan
SPECIAL = [INF, -INF, NAN, 1e-200, -1e-200, 1e300, -1e300, 0.0, -0.0, 1e12, -1e12]


def _magnitude(rng: random.Random) -> float:
    return 10.0 ** rng.uniform(-9, 9)


def _pair(rng: random.Random) -> list[float]:
    """One range ``[lo, hi]``: ordinary, excluding zero, empty, or with a special value."""
    p = rng.random()
    lo, hi = -_magnitude(rng), _magnitude(rng)
    if p < 0.06:
        lo, hi = sorted([_magnitude(rng), _magnitude(rng)])
    elif p < 0.12:
        lo, hi = sorted([-_magnitude(rng), -_magnitude(rng)])
    elif p < 0.16:
        lo, hi = _magnitude(rng), -_magnitude(rng)
    elif p < 0.18:
        lo = hi = rng.choice([0.0, _magnitude(rng), -_magnitude(rng)])  # zero width
    if rng.random() < 0.12:
        lo = rng.choice(SPECIAL)
    if rng.random() < 0.12:
        hi = rng.choice(SPECIAL)
    return [lo, hi]


def draw_bounds(rng: random.Random) -> list[float]:
    """Six bounds in :class:`atls.core.filter3.Bounds3` order."""
    return _pair(rng) + _pair(rng) + _pair(rng)


def _same(a, b) -> bool:
    """Identical bits (signed zeros and NaN payloads included)."""
    return len(a) == len(b) and struct.pack(f"{len(a)}d", *a) == struct.pack(f"{len(b)}d", *b)


def run(total: int, python_steps: int, seed: int, progress=None) -> dict:
    """The soak over ``total`` steps; see the module docstring."""
    rng = random.Random(seed)
    c = {"steps": 0, "episodes": 0, "python_steps": 0, "non_finite": 0, "jerk_crossings": 0, "core_mismatches": 0,
         "c_exceptions": 0, "python_exceptions": 0, "infeasible_steps": 0}
    first = {"mismatch": None, "jerk_crossing": None, "non_finite": None}
    cond = BoundConditioner3()
    t0 = time.perf_counter()
    next_report = total // 20
    while c["steps"] < total:
        T = rng.choice([1e-9, 1e-6, 1e-4, 1e-3, 1e-3, 1e-3, 1e-2, 0.1, 1.0, 1e3])
        n = min(int(10 ** rng.uniform(2, 4.5)), total - c["steps"])
        x0 = rng.choice([0.0, rng.uniform(-10, 10), rng.uniform(-1e3, 1e3), 1e15])
        fc = ATLSFilter3(T, x0, rng.uniform(-5, 5), rng.uniform(-5, 5))
        fp = ATLSFilter3(T, *fc.state, pure_python=True) if c["python_steps"] < python_steps else None
        cond.reset()
        mode = rng.random()
        b = draw_bounds(rng)
        r = rng.uniform(-10, 10)
        rdot = math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)
        rddot = rng.choice([0.0, math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)])
        for _ in range(n):
            if mode < 0.2 or (0.6 < mode < 0.85 and rng.random() < 0.02):
                b = draw_bounds(rng)
            elif mode >= 0.85:
                f = rng.uniform(0.9, 1.0)
                b = [v * f for v in b]
                if rng.random() < 0.005:
                    b = draw_bounds(rng)
            p = rng.random()
            if p < 0.01:
                rdot = math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)
                rddot = rng.choice([0.0, math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)])
            elif p < 0.012:
                r += rng.uniform(-100, 100)
            rr, rd, rdd = r, rdot, rddot
            if p > 0.995:
                rr, rd, rdd = rng.choice([(NAN, rdot, rddot), (r, INF, rddot), (1e120, rdot, rddot), (r, 1e308, -1e308),
                                          (-INF, NAN, NAN), (r, rdot, NAN), (1e308, -1e308, 1e308)])
            try:
                sc = fc.step(rr, rd, rdd, b)
            except Exception:  # noqa: BLE001 - counted, never expected
                c["c_exceptions"] += 1
                break
            _, _, _, _, j_lo, j_hi, empty = cond(*b, T)
            c["steps"] += 1
            c["infeasible_steps"] += sc.infeasible
            if not all(math.isfinite(v) for v in (*sc[:4], *fc.state)):
                c["non_finite"] += 1
                first["non_finite"] = first["non_finite"] or {"T": T, "r": rr, "rdot": rd, "rddot": rdd, "bounds": b}
            if not empty and not j_lo <= sc.xdddot <= j_hi:
                c["jerk_crossings"] += 1
                first["jerk_crossing"] = first["jerk_crossing"] or {"T": T, "bounds": list(b), "range": [j_lo, j_hi],
                                                                    "xdddot": sc.xdddot}
            if fp is not None:
                try:
                    sp = fp.step(rr, rd, rdd, b)
                except Exception:  # noqa: BLE001
                    c["python_exceptions"] += 1
                    fp = None
                    continue
                c["python_steps"] += 1
                if not (sc[4] == sp[4] and _same((*sc[:4], *fc.state), (*sp[:4], *fp.state))):
                    c["core_mismatches"] += 1
                    if first["mismatch"] is None:
                        first["mismatch"] = {"T": T, "r": rr, "rdot": rd, "rddot": rdd, "bounds": list(b),
                                             "c": list(sc), "python": list(sp)}
                    fp = None  # the rest of this episode on the C core only
                if c["python_steps"] >= python_steps:
                    fp = None
            r += T * rdot
            rdot += T * rddot
        c["episodes"] += 1
        if progress and c["steps"] >= next_report:
            next_report += max(1, total // 20)
            progress(f"steps {c['steps']:.3g}/{total:.3g}  {time.perf_counter() - t0:.0f} s  "
                     f"non-finite {c['non_finite']}, jerk crossings {c['jerk_crossings']}, "
                     f"mismatches {c['core_mismatches']} in {c['python_steps']:.3g} compared")
    return {**c, "first": first, "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=float, default=1e8, help="random steps on the C core (default 1e8)")
    ap.add_argument("--python-steps", type=float, default=1e6,
                    help="the prefix of the stream also run on the Python core (default 1e6)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here as JSON")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    progress = None if args.quiet else (lambda msg: print("  " + msg, flush=True))
    print(f"third-order filter soak: core {f3.IMPLEMENTATION}, Python {platform.python_version()} on "
          f"{platform.machine()}, seed {args.seed}", flush=True)
    res = run(int(args.steps), int(args.python_steps), args.seed, progress)
    res["implementation"] = f3.IMPLEMENTATION
    res["command"] = " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])
    print(f"\n{res['steps']:.4g} steps in {res['episodes']} episodes, {res['seconds']:.0f} s "
          f"(C core on all, Python core on the first {res['python_steps']:.4g})")
    for k in ("non_finite", "jerk_crossings", "core_mismatches", "c_exceptions", "python_exceptions",
              "infeasible_steps"):
        print(f"  {k:<20}{res[k]:>14}")
    for k, v in res["first"].items():
        if v:
            print(f"  first {k}: {v}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    bad = sum(res[k] for k in ("non_finite", "jerk_crossings", "core_mismatches", "c_exceptions", "python_exceptions"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
