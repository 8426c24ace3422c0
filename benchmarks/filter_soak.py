#!/usr/bin/env python
"""Soak of the ATLS filter's claims (issue 12): exact minimum time, bounds, never NaN, two identical cores.

    python benchmarks/filter_soak.py [--moves 100000] [--steps 100000000] [--seed 0] [--json FILE]

Part 1, rest-to-rest moves as issue 12 drew them (T = 1e-3, from x = 0 to r in
[-10, 10], u- in [-10, -0.1], u+ in [0.1, 10], v- in [-3, -0.05], v+ in
[0.05, 3]), each with both state arithmetics (the default, the paper's update
(17) in doubles, and ``compensated=True``).  The exact discrete minimum N* comes
from ``atls.core.pathfilter.rest_to_rest_min_steps`` (rational arithmetic).  A move
settles at k when ``|x_j - r| <= 1e-13 max(1, |r|)`` and ``T |xdot_j| <= 1e-13
max(1, |r|)`` for every j >= k (checked up to N* + 3); "late" is k > N*,
"early" is k < N* where N* - 1 steps fall short by more than twice that tolerance.
Every ``--compare-every``-th move also runs on the Python core, compared bit for bit.

Part 2, ``--steps`` random steps across extreme ranges: episodes of random length
with T from 1e-6 to 0.1 s; acceleration bounds of magnitude 1e-9 to 1e9 drawn
independently (ratios up to 1e18), sometimes infinite, NaN, tiny (1e-200), beyond
the cap (1e12) or with a range that excludes zero or is empty; velocity bounds
from 1e-9 to 1e3, infinite on either side, NaN, 1e306; held, redrawn every step
or piecewise constant; references as ramps with jumps, NaN, inf, 1e120 and
rdot = 1e308.  Both cores run every step and are compared bit for bit (outputs
and state).  Counted: non-finite outputs or states, acceleration-bound crossings
(``xddot`` outside the conditioned range, exact), next-state velocity-bound
crossings beyond ``2e-12 (|xdot_k| + |rdot_k| + |xdot_{k+1} - xdot_k|)`` that the
step made worse and that are not braked at the full bound, Python-core
exceptions and core mismatches.

Then the steps per second of both cores (``step`` called in a Python loop on
prebuilt inputs, the same for both).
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
    import atls.core.filter as filt
except ImportError:  # run from a checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import atls.core.filter as filt

from atls.core.filter import ATLSFilter, Bounds
from atls.core.pathfilter import ACCEL_LIMIT, BoundConditioner, ReferenceHold, rest_to_rest_min_steps

SETTLE_RTOL = 1e-13
VEL_CHECK_RTOL = 2e-12
INF = math.inf
NAN = math.nan


def _same(a: tuple, b: tuple) -> bool:
    """Identical bits (signed zeros and NaN payloads included)."""
    return len(a) == len(b) and struct.pack(f"{len(a)}d", *a) == struct.pack(f"{len(b)}d", *b)


# ------------------------------------------------------------------ part 1: moves


def issue_move(rng: random.Random) -> tuple[float, Bounds]:
    r = rng.uniform(-10, 10)
    return r, Bounds(rng.uniform(-10, -0.1), rng.uniform(0.1, 10), rng.uniform(-3, -0.05), rng.uniform(0.05, 3))


def settle(r: float, b: Bounds, T: float, n_star: int, compensated: bool, pure: bool):
    """(settle index - N*, residuals at N*, outputs near the end) of one move."""
    f = ATLSFilter(T, compensated=compensated, pure_python=pure)
    step = f.step
    for _ in range(n_star - 2):
        step(r, 0.0, b)
    scale = max(1.0, abs(r))
    tol = SETTLE_RTOL * scale
    ok, trace = [], []
    for j in range(6):  # states N* - 2 .. N* + 3
        x, xdot = f.state
        ok.append(abs(x - r) <= tol and T * abs(xdot) <= tol)
        if j == 2:
            res = (abs(x - r) / scale, T * abs(xdot) / scale)
        trace.append(step(r, 0.0, b))
    i = len(ok)
    while i > 0 and ok[i - 1]:
        i -= 1
    offset = i - 2 if i < len(ok) else None  # None: not settled by N* + 3
    return offset, res, trace, f.state


def run_moves(n: int, seed: int, compare_every: int, progress) -> dict:
    T = 1e-3
    rng = random.Random(seed)
    out = {m: {"on_time": 0, "late": 0, "early": 0, "unsettled": 0, "max_res_x": 0.0, "max_res_v": 0.0,
               "late_examples": []} for m in ("plain", "compensated")}
    compared = mismatches = steps = 0
    t0 = time.perf_counter()
    for i in range(n):
        r, b = issue_move(rng)
        n_star, short = rest_to_rest_min_steps(r, *b, T)
        early_allowed = -short <= 2 * SETTLE_RTOL * max(1.0, abs(r))
        for mode, comp in (("plain", False), ("compensated", True)):
            o = out[mode]
            off, res, trace, state = settle(r, b, T, n_star, comp, False)
            steps += n_star + 4
            o["max_res_x"] = max(o["max_res_x"], res[0])
            o["max_res_v"] = max(o["max_res_v"], res[1])
            if off is None:
                o["unsettled"] += 1
            elif off > 0:
                o["late"] += 1
                if len(o["late_examples"]) < 5:
                    o["late_examples"].append({"r": r, "bounds": list(b), "n_star": n_star, "late_by": off})
            elif off < 0 and not (off == -1 and early_allowed):
                o["early"] += 1
            else:
                o["on_time"] += 1
            if compare_every and i % compare_every == 0:
                _, _, trace_p, state_p = settle(r, b, T, n_star, comp, True)
                compared += n_star + 4
                same = all(_same(a[:3], c[:3]) and a[3] == c[3] for a, c in zip(trace, trace_p))
                mismatches += not (same and _same(state, state_p))
        if progress and (i + 1) % max(1, n // 20) == 0:
            progress(f"moves {i + 1}/{n}  {time.perf_counter() - t0:.0f} s  "
                     f"late plain {out['plain']['late']}, compensated {out['compensated']['late']}")
    return {"moves": n, "T": T, "steps": steps, "compared_steps": compared, "core_mismatches": mismatches,
            "settle_rtol": SETTLE_RTOL, "seconds": time.perf_counter() - t0, **out}


# ------------------------------------------------------------------ part 2: extreme random steps


def _magnitude(rng: random.Random) -> float:
    return 10.0 ** rng.uniform(-9, 9)


def _accel_pair(rng: random.Random) -> tuple[float, float]:
    p = rng.random()
    lo, hi = -_magnitude(rng), _magnitude(rng)  # independent: ratios up to 1e18
    if p < 0.06:
        lo, hi = sorted([_magnitude(rng), _magnitude(rng)])  # must accelerate (gravity)
    elif p < 0.12:
        lo, hi = sorted([-_magnitude(rng), -_magnitude(rng)])  # must brake
    elif p < 0.16:
        lo, hi = _magnitude(rng), -_magnitude(rng)  # empty range
    special = [INF, -INF, NAN, 1e-200, -1e-200, 1e12, -1e12, 0.0, 1e300]
    if rng.random() < 0.15:
        lo = rng.choice([-INF, NAN, -1e-200, -1e12, 0.0, INF, -1e300] + special[:2])
    if rng.random() < 0.15:
        hi = rng.choice(special)
    return lo, hi


def _velocity_pair(rng: random.Random) -> tuple[float, float]:
    v_min = rng.choice([0.0, 0.0, -(10.0 ** rng.uniform(-9, 3)), 10.0 ** rng.uniform(-9, 1)])
    v_max = 10.0 ** rng.uniform(-9, 3)
    if rng.random() < 0.12:
        v_min = rng.choice([-INF, NAN, INF, 1e306, -1e306, -sys.float_info.max])
    if rng.random() < 0.12:
        v_max = rng.choice([INF, NAN, -INF, -1e306, 1e306, sys.float_info.max, -(10.0 ** rng.uniform(-9, 1))])
    return v_min, v_max


def draw_bounds(rng: random.Random) -> Bounds:
    return Bounds(*_accel_pair(rng), *_velocity_pair(rng))


class Checker:
    """The claims for one step, from an independent copy of the conditioned bounds and reference."""

    def __init__(self) -> None:
        self.bounds = BoundConditioner()
        self.ref = ReferenceHold()
        self.counts = {"non_finite": 0, "accel_crossings": 0, "velocity_crossings": 0, "infeasible_steps": 0}
        self.worst_velocity = None

    def check(self, T: float, x: float, xdot: float, r: float, rdot: float, b: Bounds, s, nxt: float,
              x_next: float) -> None:
        c = self.counts
        _, rdot = self.ref(r, rdot, x, T)
        u_min, u_max, v_min, v_max = self.bounds(*b)
        rdot = v_max if rdot > v_max else (v_min if rdot < v_min else rdot)
        u = s.xddot
        if not (math.isfinite(s.x) and math.isfinite(s.xdot) and math.isfinite(u)
                and math.isfinite(nxt) and math.isfinite(x_next)):
            c["non_finite"] += 1
            return
        tol = VEL_CHECK_RTOL * (abs(xdot) + abs(rdot) + abs(nxt - xdot))
        if u_min <= u_max:
            if not u_min <= u <= u_max:
                c["accel_crossings"] += 1
            up = nxt > max(v_max, xdot) + tol and u != u_min
            down = nxt < min(v_min, xdot) - tol and u != u_max
        else:
            c["infeasible_steps"] += 1
            if abs(u) > ACCEL_LIMIT:
                c["accel_crossings"] += 1
            up = nxt > max(v_max, xdot) + tol and abs(u) != ACCEL_LIMIT
            down = nxt < min(v_min, xdot) - tol and abs(u) != ACCEL_LIMIT
        if up or down:
            c["velocity_crossings"] += 1
            if self.worst_velocity is None:
                self.worst_velocity = {"T": T, "xdot": xdot, "next": nxt, "bounds": list(b), "xddot": u}


def run_random(total: int, seed: int, progress) -> dict:
    rng = random.Random(seed + 1)
    counts = {"steps": 0, "episodes": 0, "core_mismatches": 0, "python_exceptions": 0, "c_exceptions": 0}
    checks = Checker()
    first_mismatch = None
    t0 = time.perf_counter()
    next_report = total // 20
    while counts["steps"] < total:
        T = rng.choice([1e-6, 1e-4, 1e-3, 1e-3, 1e-2, 0.1])
        n = min(int(10 ** rng.uniform(2, 4.5)), total - counts["steps"])
        x0 = rng.choice([0.0, rng.uniform(-10, 10), rng.uniform(-1e3, 1e3), 1e15])
        compensated = rng.random() < 0.5
        fc = ATLSFilter(T, x0, rng.uniform(-5, 5), compensated=compensated)
        fp = ATLSFilter(T, fc.x, fc.xdot, compensated=compensated, pure_python=True)
        checks.bounds.reset()
        checks.ref.reset()
        mode = rng.random()  # bounds held, redrawn every step, or piecewise constant
        b = draw_bounds(rng)
        r, rdot = rng.uniform(-10, 10), math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)
        for _ in range(n):
            if mode < 0.2 or (mode > 0.6 and rng.random() < 0.02):
                b = draw_bounds(rng)
            p = rng.random()
            if p < 0.01:
                rdot = math.copysign(10.0 ** rng.uniform(-3, 3), rng.random() - 0.5)
            elif p < 0.012:
                r += rng.uniform(-100, 100)
            rr, rd = r, rdot
            if p > 0.995:
                rr, rd = rng.choice([(NAN, rdot), (r, INF), (1e120, rdot), (r, 1e308), (-INF, NAN)])
            x, xdot = fc.x, fc.xdot
            try:
                sc = fc.step(rr, rd, b)
            except Exception:  # noqa: BLE001 - counted, never expected
                counts["c_exceptions"] += 1
                break
            try:
                sp = fp.step(rr, rd, b)
            except Exception:  # noqa: BLE001
                counts["python_exceptions"] += 1
                break
            if not (sc[3] == sp[3] and _same((*sc[:3], fc.x, fc.xdot), (*sp[:3], fp.x, fp.xdot))):
                counts["core_mismatches"] += 1
                if first_mismatch is None:
                    first_mismatch = {"T": T, "x": x, "xdot": xdot, "r": rr, "rdot": rd, "bounds": list(b),
                                      "c": list(sc), "python": list(sp)}
                fp = ATLSFilter(T, fc.x, fc.xdot, compensated=compensated, pure_python=True)  # resync
            checks.check(T, x, xdot, rr, rd, b, sc, fc.xdot, fc.x)
            r += T * rdot
            counts["steps"] += 1
        counts["episodes"] += 1
        if progress and counts["steps"] >= next_report:
            next_report += total // 20
            progress(f"random steps {counts['steps']:.3g}/{total:.3g}  {time.perf_counter() - t0:.0f} s  "
                     f"{checks.counts}  mismatches {counts['core_mismatches']}")
    return {**counts, **checks.counts, "velocity_check_rtol": VEL_CHECK_RTOL, "first_mismatch": first_mismatch,
            "first_velocity_crossing": checks.worst_velocity, "seconds": time.perf_counter() - t0}


# ------------------------------------------------------------------ steps per second


def steps_per_second(n: int, seed: int) -> dict:
    rng = random.Random(seed + 2)
    inputs = []
    b = draw_bounds(rng)
    r = 0.0
    for k in range(n):
        if rng.random() < 0.02:
            b = Bounds(-rng.uniform(0.1, 5), rng.uniform(0.1, 5), -rng.uniform(0, 2), rng.uniform(0.1, 2))
        r += 1e-3 * 0.7
        inputs.append((r + math.sin(k * 1e-3), 0.7, b))
    out = {}
    for name, pure, comp in (("C", False, False), ("C compensated", False, True), ("Python", True, False),
                             ("Python compensated", True, True)):
        if not pure and filt.IMPLEMENTATION != "C":
            continue
        f = ATLSFilter(1e-3, compensated=comp, pure_python=pure)
        step = f.step
        m = n if not pure else n // 5
        t0 = time.perf_counter()
        for r, rdot, bb in inputs[:m]:
            step(r, rdot, bb)
        out[name] = m / (time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moves", type=int, default=100_000, help="rest-to-rest moves (default 100000)")
    ap.add_argument("--steps", type=float, default=1e8, help="random steps across extreme ranges (default 1e8)")
    ap.add_argument("--compare-every", type=int, default=50, help="run every n-th move on the Python core too")
    ap.add_argument("--rate-steps", type=int, default=1_000_000, help="steps timed per core (default 1e6)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here as JSON")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    progress = None if args.quiet else (lambda msg: print("  " + msg, flush=True))
    print(f"ATLS filter soak: core {filt.IMPLEMENTATION}, Python {platform.python_version()} on "
          f"{platform.machine()}, seed {args.seed}", flush=True)
    result = {"implementation": filt.IMPLEMENTATION, "seed": args.seed,
              "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])}
    if args.moves > 0:
        mv = run_moves(args.moves, args.seed, args.compare_every, progress)
        result["moves"] = mv
        print(f"\nrest-to-rest moves: {mv['moves']} (T = 1e-3; {mv['steps']:.3g} steps; settled: |x - r| and "
              f"T |xdot| <= {SETTLE_RTOL:g} max(1, |r|)), {mv['seconds']:.0f} s")
        print(f"{'state':<13}{'on time':>9}{'late':>7}{'early':>7}{'unsettled':>10}{'max |x-r| at N*':>17}"
              f"{'max T|xdot| at N*':>19}")
        for m in ("plain", "compensated"):
            o = mv[m]
            print(f"{m:<13}{o['on_time']:>9}{o['late']:>7}{o['early']:>7}{o['unsettled']:>10}"
                  f"{o['max_res_x']:>17.3g}{o['max_res_v']:>19.3g}")
        print(f"C vs Python on every {args.compare_every}th move: {mv['compared_steps']:.3g} steps, "
              f"{mv['core_mismatches']} moves differing")
    if args.steps > 0:
        rr = run_random(int(args.steps), args.seed, progress)
        result["random"] = rr
        print(f"\nrandom steps across extreme ranges: {rr['steps']:.3g} in {rr['episodes']} episodes, "
              f"{rr['seconds']:.0f} s, both cores every step")
        for k in ("non_finite", "accel_crossings", "velocity_crossings", "core_mismatches", "python_exceptions",
                  "c_exceptions", "infeasible_steps"):
            print(f"  {k:<20}{rr[k]:>12}")
        print(f"  (velocity crossings counted beyond {VEL_CHECK_RTOL:g} (|xdot_k| + |rdot_k| + |xdot_k+1 - xdot_k|))")
        if rr["first_mismatch"]:
            print("  first mismatch:", rr["first_mismatch"])
        if rr["first_velocity_crossing"]:
            print("  first velocity crossing:", rr["first_velocity_crossing"])
    if args.rate_steps > 0:
        rates = steps_per_second(args.rate_steps, args.seed)
        result["steps_per_second"] = rates
        print("\nsteps per second (step() in a Python loop, prebuilt inputs):")
        for k, v in rates.items():
            print(f"  {k:<20}{v:>12,.0f}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    bad = 0
    if "moves" in result:
        bad += result["moves"]["compensated"]["late"] + result["moves"]["compensated"]["early"]
        bad += result["moves"]["compensated"]["unsettled"] + result["moves"]["core_mismatches"]
    if "random" in result:
        rr = result["random"]
        bad += sum(rr[k] for k in ("non_finite", "accel_crossings", "velocity_crossings", "core_mismatches",
                                   "python_exceptions", "c_exceptions"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
