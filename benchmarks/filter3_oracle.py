#!/usr/bin/env python
"""The third-order filter against the exact discrete minimum: rest-to-rest moves, N - N*.

    python benchmarks/filter3_oracle.py [--moves 1000] [--seed 0] [--max-samples 3000] [--json FILE]

Each move starts at rest at 0 and goes to rest at ``r`` under constant asymmetric bounds, T = 1e-3:
``|r|`` log-uniform in [1e-3, 10] (either sign), ``v_max``, ``-v_min`` in [1e-2, 10], ``u_max``, ``-u_min`` in
[0.1, 100], ``j_max``, ``-j_min`` in [1, 1e4], each log-uniform and drawn independently (ratios up to
1e3, 1e3 and 1e4), the jerk symmetric in 30 % of the moves.  Moves of fewer than 5 or more than
``--max-samples`` samples are drawn again (counted).

* N: the first sample from which the filter stays settled, ``|x - r| <= 1e-9 max(1, |r|)`` and
  ``|xdot|, |xddot| <= 1e-9`` (checked for 20 samples more).
* N*: the least N for which the linear program over N jerk samples (the jerk bounds on every sample,
  the velocity and acceleration bounds at every sample, the end state ``(r, 0, 0)``) is feasible.
  The LP maximises the displacement from rest to rest (scipy.optimize.linprog, method "highs",
  feasibility and optimality tolerances 1e-10 in units scaled to the bounds); the moves of N samples
  reach every displacement up to that maximum (the reachable set is convex and holds 0), so N is
  feasible when the maximum reaches ``|r|``.  Feasibility is monotone in N: the search gallops down from
  the filter's N and bisects the bracket.  A case whose N* - 1 falls short, or whose N* reaches, by less
  than ``LP_RTOL = 1e-7`` of ``|r|`` is reported and not counted.
* Bounds at the samples: the jerk exactly in its range, the velocity and acceleration within 1e-12 of
  the bound's magnitude (the law's normalised arithmetic rounds differently from the state update).
* For symmetric jerk, Ruckig's continuous optimum (``ruckig.Ruckig(1).calculate``): N* T >= duration.
* Every move also runs on the Python core: its samples must have the C core's bits.

Exit status 1 when a counted move settles earlier than N* or more than 2 samples after it, leaves a
bound, breaks the Ruckig bound or differs between the cores.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import platform
import random
import struct
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

try:
    import atls.core.filter3 as f3
except ImportError:  # run from a checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import atls.core.filter3 as f3

from atls.core.filter3 import ATLSFilter3, Bounds3

T = 1e-3
SETTLE_TOL = 1e-9
SETTLE_TAIL = 20
LP_TOL = 1e-10
LP_RTOL = 1e-7
BOUND_RTOL = 1e-12
MAX_LATE = 2


def draw_move(rng: random.Random) -> tuple[float, Bounds3]:
    """One move: ``(r, bounds)`` as the module docstring draws them."""
    r = math.copysign(10.0 ** rng.uniform(-3, 1), rng.random() - 0.5)
    v_max, v_min = 10.0 ** rng.uniform(-2, 1), -(10.0 ** rng.uniform(-2, 1))
    u_max, u_min = 10.0 ** rng.uniform(-1, 2), -(10.0 ** rng.uniform(-1, 2))
    j_max, j_min = 10.0 ** rng.uniform(0, 4), -(10.0 ** rng.uniform(0, 4))
    if rng.random() < 0.3:
        j_min = -j_max
    return r, Bounds3(u_min=u_min, u_max=u_max, v_min=v_min, v_max=v_max, j_min=j_min, j_max=j_max)


def run_filter(r: float, b: Bounds3, pure: bool = False, max_samples: int = 3000):
    """``(N or None, samples, worst bound excess)`` of one move on one core: N the settle sample, None
    when not settled within ``max_samples``; the excess is relative to the bound's magnitude (jerk: any
    crossing counts as 1)."""
    f = ATLSFilter3(T, pure_python=pure)
    step = f.step
    tol = SETTLE_TOL * max(1.0, abs(r))
    settled, samples, excess = None, [], 0.0
    for k in range(max_samples + SETTLE_TAIL + 1):
        x, v, a = f.state
        if abs(x - r) <= tol and abs(v) <= SETTLE_TOL and abs(a) <= SETTLE_TOL:
            if settled is None:
                settled = k
            if k - settled >= SETTLE_TAIL:
                return settled, samples, excess
        else:
            settled = None
        s = step(r, 0.0, 0.0, b)
        samples.append(s)
        if not b.j_min <= s.xdddot <= b.j_max:
            excess = max(excess, 1.0)
        for val, lo, hi in ((s.xddot, b.u_min, b.u_max), (s.xdot, b.v_min, b.v_max)):
            if val > hi:
                excess = max(excess, (val - hi) / abs(hi))
            elif val < lo:
                excess = max(excess, (lo - val) / abs(lo))
    return None, samples, excess


def max_reach(n: int, r: float, b: Bounds3) -> float:
    """The largest displacement, in units of ``|r|``, of ``n`` jerk samples from rest to rest in the
    direction of ``r`` (HiGHS).  Variables: the jerks, the accelerations and velocities at the samples
    1..n-1 (those at n are 0), each scaled by its bound; the position is a linear function of the jerks."""
    jn, jp, an, ap, vn, vp = b.j_min, b.j_max, b.u_min, b.u_max, b.v_min, b.v_max
    if r < 0:
        jn, jp, an, ap, vn, vp = -jp, -jn, -ap, -an, -vp, -vn
    dist = abs(r)
    jm = max(-jn, jp)
    am = min(max(-an, ap), jm * T * n)
    vm = min(max(-vn, vp), am * T * n)
    ia = lambda k: n + k - 1  # noqa: E731 - a_k, k = 1..n-1
    iv = lambda k: 2 * n - 1 + k - 1  # noqa: E731
    rows, cols, vals = [], [], []
    row = 0
    for k in range(n):
        # a_{k+1} - a_k - T j_k = 0 and v_{k+1} - v_k - T a_k - T^2/2 j_k = 0, scaled
        if k + 1 < n:
            rows.append(row), cols.append(ia(k + 1)), vals.append(1.0)
        if k > 0:
            rows.append(row), cols.append(ia(k)), vals.append(-1.0)
        rows.append(row), cols.append(k), vals.append(-T * jm / am)
        row += 1
        if k + 1 < n:
            rows.append(row), cols.append(iv(k + 1)), vals.append(1.0)
        if k > 0:
            rows += [row, row]
            cols += [iv(k), ia(k)]
            vals += [-1.0, -T * am / vm]
        rows.append(row), cols.append(k), vals.append(-T * T / 2 * jm / vm)
        row += 1
    a_eq = sp.csr_matrix((vals, (rows, cols)), shape=(row, 3 * n - 2))
    q = np.arange(n - 1, -1, -1, dtype=float)
    c = np.zeros(3 * n - 2)
    c[:n] = -(T ** 3 / 6) * (1 + 3 * q + 3 * q * q) * jm / dist  # x_n = sum_k j_k T^3 (1 + 3q + 3q^2)/6
    bounds = [(jn / jm, jp / jm)] * n + [(an / am, ap / am)] * (n - 1) + [(vn / vm, vp / vm)] * (n - 1)
    res = linprog(c, A_eq=a_eq, b_eq=np.zeros(row), bounds=bounds, method="highs",
                  options={"primal_feasibility_tolerance": LP_TOL, "dual_feasibility_tolerance": LP_TOL})
    if res.status != 0:
        raise RuntimeError(f"HiGHS: {res.message}")
    return -res.fun


def exact_min_samples(r: float, b: Bounds3, guess: int) -> tuple[int, float, float, int]:
    """``(N*, reach of N* - 1, reach of N*, LPs solved)``: the least feasible N, by galloping from
    ``guess`` and bisecting the bracket (reaches in units of ``|r|``)."""
    memo = {}

    def reach(n: int) -> float:
        if n not in memo:
            memo[n] = max_reach(n, r, b) if n >= 3 else 0.0
        return memo[n]

    if reach(guess) >= 1.0:  # gallop down to an infeasible N
        hi, step = guess, 1
        while True:
            lo = hi - step
            if lo < 1 or reach(lo) < 1.0:
                lo = max(lo, 0)
                break
            hi, step = lo, step * 2
    else:  # the filter was faster than the LP allows: gallop up
        lo, step = guess, 1
        while True:
            hi = lo + step
            if reach(hi) >= 1.0:
                break
            lo, step = hi, step * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if reach(mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    n_star = hi
    return n_star, (reach(n_star - 1) if n_star > 1 else 0.0), reach(n_star), len(memo)


def ruckig_duration(r: float, b: Bounds3) -> float:
    """Ruckig's continuous time-optimal duration of the move (symmetric jerk only)."""
    from ruckig import InputParameter, Ruckig, Trajectory

    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [r]
    inp.max_velocity, inp.min_velocity = [b.v_max], [b.v_min]
    inp.max_acceleration, inp.min_acceleration = [b.u_max], [b.u_min]
    inp.max_jerk = [b.j_max]
    traj = Trajectory(1)
    Ruckig(1).calculate(inp, traj)
    return traj.duration


def _same(a, b) -> bool:
    return len(a) == len(b) and all(struct.pack("4d?", *s) == struct.pack("4d?", *t) for s, t in zip(a, b))


def run(moves: int, seed: int, max_samples: int, progress=None) -> dict:
    """The oracle over ``moves`` counted moves; see the module docstring."""
    rng = random.Random(seed)
    hist = collections.Counter()
    reported, failures, late_cases = [], [], []
    redrawn = lps = 0
    worst_excess = 0.0
    ruckig_checked, ruckig_ratio_min = 0, math.inf
    t0 = time.perf_counter()
    t_lp = 0.0
    i = 0
    while i < moves:
        r, b = draw_move(rng)
        n_f, samples, excess = run_filter(r, b, max_samples=max_samples)
        if n_f is None or n_f < 5:
            redrawn += 1
            continue
        i += 1
        case = {"r": r, "bounds": list(b), "N": n_f}
        _, samples_p, _ = run_filter(r, b, pure=True, max_samples=max_samples)
        if not _same(samples, samples_p):
            failures.append({**case, "why": "C and Python cores differ"})
        worst_excess = max(worst_excess, excess)
        if excess > BOUND_RTOL:
            failures.append({**case, "why": f"a bound left by {excess:.3g} (relative)"})
        t1 = time.perf_counter()
        n_star, below, at, k = exact_min_samples(r, b, n_f)
        t_lp += time.perf_counter() - t1
        lps += k
        case.update({"N*": n_star, "reach N*-1": below, "reach N*": at})
        if 1.0 - below < LP_RTOL or at - 1.0 < LP_RTOL:
            reported.append({**case, "why": "N* decided within the LP tolerance"})
            continue
        late = n_f - n_star
        hist[late] += 1
        if late < 0 or late > MAX_LATE:
            failures.append({**case, "why": f"N - N* = {late}"})
        elif late > 0 and len(late_cases) < 50:
            late_cases.append(case)
        if b.j_min == -b.j_max:
            dur = ruckig_duration(r, b)
            ruckig_checked += 1
            ruckig_ratio_min = min(ruckig_ratio_min, n_star * T / dur)
            if n_star * T < dur * (1 - 1e-9):
                failures.append({**case, "why": f"N* T = {n_star * T} below Ruckig's {dur}"})
        if progress and i % max(1, moves // 20) == 0:
            progress(f"moves {i}/{moves}  {time.perf_counter() - t0:.0f} s  histogram {dict(sorted(hist.items()))}")
    return {"moves": moves, "T": T, "seed": seed, "max_samples": max_samples, "redrawn": redrawn,
            "histogram": {str(k): v for k, v in sorted(hist.items())}, "reported": reported, "failures": failures,
            "late_cases": late_cases,
            "worst_bound_excess": worst_excess, "lps": lps, "lp_seconds": t_lp,
            "ruckig_checked": ruckig_checked, "ruckig_min_ratio": ruckig_ratio_min,
            "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moves", type=int, default=1000, help="counted moves (default 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-samples", type=int, default=3000, help="longest move kept (default 3000)")
    ap.add_argument("--json", type=Path, help="write the figures here as JSON")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    progress = None if args.quiet else (lambda msg: print("  " + msg, flush=True))
    print(f"third-order filter vs the exact discrete minimum: core {f3.IMPLEMENTATION}, Python "
          f"{platform.python_version()}, seed {args.seed}", flush=True)
    res = run(args.moves, args.seed, args.max_samples, progress)
    res["implementation"] = f3.IMPLEMENTATION
    res["command"] = " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])])
    counted = sum(res["histogram"].values())
    print(f"\n{res['moves']} moves ({counted} counted, {len(res['reported'])} reported, {res['redrawn']} redrawn), "
          f"T = {T:g}; {res['lps']} LPs in {res['lp_seconds']:.0f} s; {res['seconds']:.0f} s in all")
    print("N - N*   moves")
    for k, v in res["histogram"].items():
        print(f"{k:>6}  {v:>6}")
    print(f"worst bound excess at a sample: {res['worst_bound_excess']:.3g} (relative to the bound)")
    print(f"Ruckig (symmetric jerk, {res['ruckig_checked']} moves): min N* T / duration = "
          f"{res['ruckig_min_ratio']:.6f}")
    for c in res["reported"]:
        print("  reported:", c)
    for c in res["failures"]:
        print("  FAILURE:", c)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
