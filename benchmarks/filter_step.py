#!/usr/bin/env python
"""Per-cycle cost of the ATLS filter, side by side with Ruckig as a 1-DoF tracking filter.

    python benchmarks/filter_step.py [--cycles N]

Both trackers follow the same reference, the paper's time-law (32) looped:
r(t) = pi/12 t^2 on [0, 2], pi/3 (t - 1) on [2, 6], pi/6 (t + 4) on [6, 8],
2 pi on [8, 10]; each 10 s loop adds 2 pi, so r stays continuous.  The bounds
change at every cycle and are asymmetric:
u_min = -(2 + sin(2 pi t / 1.7)), u_max = 1 + 0.5 cos(2 pi t / 2.3),
v_min = -0.3 (``--v-min``), v_max = 1 + 0.3 sin(2 pi t / 3.1); T = 1 ms.
Where rdot > v_max (pi/3 > v_max for part of [2, 6]) the reference is abandoned
and later re-hooked.

Ruckig plans toward the target *state* (r_k, rdot_k) as if it were at rest
there, so it lags a moving reference; when that lag is shorter than the
distance Ruckig needs to change its velocity to rdot_k, the target can only be
reached by overshooting and coming back, which v_min = 0 forbids: Ruckig then
raises "error in step 1" (no profile).  With ``--v-min 0`` (the robot case of the
paper) that happens on about one cycle in ten; the script then retries that
cycle with min_velocity = -v_max (the time of the failed call and of the retry
both count) and reports how often it did.  The default v_min = -0.3 avoids it.

One cycle, as a controller would run it:
* filter: build the Bounds and call ``step(r, rdot, bounds)``;
* Ruckig: set the target position and velocity (the velocity clipped into
  [v_min, v_max], since Ruckig rejects a target velocity outside its limits),
  the four limits (max_jerk = inf, set once: acceleration-limited profiles),
  ``update()``, and ``pass_to_input()`` (current state from the previous output).

The two are timed in the same loop, each cycle with its own pair of
``time.perf_counter_ns`` calls, the order alternating from cycle to cycle; the
garbage collector is off while timing.  Reported: the median per cycle, raw and
less the median cost of an empty timer pair.  A second pass times the bare
calls (``step`` with prebuilt Bounds, ``update`` alone) for reference; a third and
a fourth the pure-Python core and the ``compensated=True`` state on the same cycle.
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import math
import platform
import statistics
import sys
import time
from pathlib import Path

try:
    from atls.core.filter import ATLSFilter, Bounds
except ImportError:  # run from a checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from atls.core.filter import ATLSFilter, Bounds

from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError

T = 1e-3
PERIOD = 10.0  # the 8 s time-law, then 2 s at 2 pi
TWO_PI = 2.0 * math.pi


def timelaw(t: float) -> tuple[float, float]:
    """Eq. (32) looped every PERIOD seconds, each loop 2 pi further on."""
    n, tau = divmod(t, PERIOD)
    base = TWO_PI * n
    if tau <= 2.0:
        return base + math.pi / 12 * tau * tau, math.pi / 6 * tau
    if tau <= 6.0:
        return base + math.pi / 3 * (tau - 1.0), math.pi / 3
    if tau <= 8.0:
        return base + math.pi / 6 * (tau + 4.0), math.pi / 6
    return base + TWO_PI, 0.0


def bounds_at(t: float, v_min: float) -> tuple[float, float, float, float]:
    u_min = -(2.0 + math.sin(TWO_PI * t / 1.7))
    u_max = 1.0 + 0.5 * math.cos(TWO_PI * t / 2.3)
    v_max = 1.0 + 0.3 * math.sin(TWO_PI * t / 3.1)
    return u_min, u_max, v_min, v_max


def median_us(ns: list[int]) -> float:
    return statistics.median(ns) / 1000.0


def quantile_us(ns: list[int], q: float) -> float:
    s = sorted(ns)
    return s[min(len(s) - 1, int(q * len(s)))] / 1000.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=200_000, help="filter cycles to time (default 200000)")
    ap.add_argument("--v-min", type=float, default=-0.3, help="lower velocity bound (default -0.3; 0 is the robot case)")
    args = ap.parse_args(argv)
    n = args.cycles
    if n < 1:
        ap.error("--cycles must be positive")

    # inputs, computed before timing (plain Python floats)
    ref = [timelaw(k * T) for k in range(n)]
    bnd = [bounds_at(k * T, args.v_min) for k in range(n)]

    f = ATLSFilter(T, 0.0, 0.0)
    otg = Ruckig(1, T)
    inp, out = InputParameter(1), OutputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_acceleration = [0.0]
    inp.max_jerk = [math.inf]

    pc = time.perf_counter_ns
    t_filter = [0] * n
    t_ruckig = [0] * n
    xf = [0.0] * n
    xr = [0.0] * n
    vr = [0.0] * n
    ar = [0.0] * n
    uf = [0.0] * n
    vf = [0.0] * n
    errors = 0
    retries = 0

    gc.disable()
    try:
        # timer cost: an empty pair of calls
        t_empty = []
        for _ in range(min(n, 100_000)):
            a = pc()
            b = pc()
            t_empty.append(b - a)

        for k in range(n):
            r, rdot = ref[k]
            u_min, u_max, v_min, v_max = bnd[k]
            for which in ((0, 1) if k & 1 else (1, 0)):
                if which == 0:
                    t0 = pc()
                    s = f.step(r, rdot, Bounds(u_min, u_max, v_min, v_max))
                    t1 = pc()
                    t_filter[k] = t1 - t0
                else:
                    t0 = pc()
                    inp.target_position = [r]
                    inp.target_velocity = [v_min if rdot < v_min else (v_max if rdot > v_max else rdot)]
                    inp.min_velocity = [v_min]
                    inp.max_velocity = [v_max]
                    inp.min_acceleration = [u_min]
                    inp.max_acceleration = [u_max]
                    try:
                        res = otg.update(inp, out)
                    except RuckigError:  # no profile with v >= v_min: let it reverse
                        inp.min_velocity = [-v_max]
                        res = otg.update(inp, out)
                        retries += 1
                    out.pass_to_input(inp)
                    t1 = pc()
                    t_ruckig[k] = t1 - t0
            if res != Result.Working and res != Result.Finished:
                errors += 1
            xf[k], vf[k], uf[k] = f.x, f.xdot, s.xddot  # both: state at t_{k+1}
            xr[k], vr[k], ar[k] = out.new_position[0], out.new_velocity[0], out.new_acceleration[0]

        # second pass: the bare calls, for reference
        f2 = ATLSFilter(T, 0.0, 0.0)
        prebuilt = [Bounds(*b) for b in bnd]
        t_step = [0] * n
        t_update = [0] * n
        otg2 = Ruckig(1, T)
        inp2, out2 = InputParameter(1), OutputParameter(1)
        inp2.current_position, inp2.current_velocity, inp2.current_acceleration = [0.0], [0.0], [0.0]
        inp2.target_acceleration, inp2.max_jerk = [0.0], [math.inf]
        for k in range(n):
            r, rdot = ref[k]
            bk = prebuilt[k]
            t0 = pc()
            f2.step(r, rdot, bk)
            t1 = pc()
            t_step[k] = t1 - t0
            inp2.target_position = [r]
            inp2.target_velocity = [min(max(rdot, bk.v_min), bk.v_max)]
            inp2.min_velocity, inp2.max_velocity = [bk.v_min], [bk.v_max]
            inp2.min_acceleration, inp2.max_acceleration = [bk.u_min], [bk.u_max]
            t0 = pc()
            try:
                otg2.update(inp2, out2)
            except RuckigError:
                t1 = pc()
                inp2.min_velocity = [-bk.v_max]
                otg2.update(inp2, out2)
            else:
                t1 = pc()
            t_update[k] = t1 - t0
            out2.pass_to_input(inp2)

        # third pass: the pure-Python core (the reference implementation), same cycle
        f3 = ATLSFilter(T, 0.0, 0.0, pure_python=True)
        t_py = [0] * n
        for k in range(n):
            r, rdot = ref[k]
            u_min, u_max, v_min, v_max = bnd[k]
            t0 = pc()
            f3.step(r, rdot, Bounds(u_min, u_max, v_min, v_max))
            t1 = pc()
            t_py[k] = t1 - t0

        # fourth pass: the default core with the compensated (double-word) state, same cycle
        f4 = ATLSFilter(T, 0.0, 0.0, compensated=True)
        t_comp = [0] * n
        for k in range(n):
            r, rdot = ref[k]
            u_min, u_max, v_min, v_max = bnd[k]
            t0 = pc()
            f4.step(r, rdot, Bounds(u_min, u_max, v_min, v_max))
            t1 = pc()
            t_comp[k] = t1 - t0
    finally:
        gc.enable()

    timer = median_us(t_empty)
    mf, mr = median_us(t_filter), median_us(t_ruckig)
    print(f"ATLS filter vs Ruckig {importlib.metadata.version('ruckig')}, Python {platform.python_version()} on {platform.machine()}, {n} cycles, T = {T * 1e3:g} ms, v_min = {args.v_min:g}")
    print(f"timer: median empty perf_counter_ns pair {timer:.3f} us")
    print(f"{'per cycle (us)':<34}{'median':>9}{'net':>9}{'p10':>9}{'p90':>9}")
    for name, ts in (("filter: Bounds(...) + step()", t_filter), ("ruckig: set inputs + update() + pass", t_ruckig)):
        m = median_us(ts)
        print(f"{name:<34}{m:9.3f}{m - timer:9.3f}{quantile_us(ts, 0.1):9.3f}{quantile_us(ts, 0.9):9.3f}")
    print(f"ratio filter/ruckig (median per cycle): {mf / mr:.3f} raw, {(mf - timer) / (mr - timer):.3f} net of the timer")
    print(f"bare calls: filter step() {median_us(t_step):.3f} us, ruckig update() {median_us(t_update):.3f} us (medians, raw)")
    print(f"filter core used above: {f.implementation}; the pure-Python core, same cycle: "
          f"{median_us(t_py):.3f} us (ratio to ruckig {median_us(t_py) / mr:.3f}); "
          f"{f4.implementation} core with compensated=True: {median_us(t_comp):.3f} us")

    # how the two outputs compare
    dx = [abs(a - b) for a, b in zip(xf, xr)]
    k_worst = max(range(n), key=dx.__getitem__)
    r_next = [timelaw((k + 1) * T)[0] for k in range(n)]
    err_f = [r - x for r, x in zip(r_next, xf)]
    err_r = [r - x for r, x in zip(r_next, xr)]
    print(f"agreement: max |x_filter - x_ruckig| = {dx[k_worst]:.4g} rad at t = {(k_worst + 1) * T:.3f} s, "
          f"mean {sum(dx) / n:.3g} rad, final {dx[-1]:.3g} rad")
    print(f"r - x: filter max lag {max(err_f):.4g} rad, max lead {-min(err_f):.4g} rad; "
          f"ruckig max lag {max(err_r):.4g} rad, max lead {-min(err_r):.4g} rad")
    # against the bounds each was given at cycle k (velocity: the state at t_{k+1})
    def violations(vs, lo, hi):
        return sum(1 for v, b in zip(vs, bnd) if v > b[hi] + 1e-9 or v < b[lo] - 1e-9)

    print(f"bound violations (> 1e-9): filter velocity {violations(vf, 2, 3)}, acceleration {violations(uf, 0, 1)}; "
          f"ruckig velocity {violations(vr, 2, 3)}, acceleration {violations(ar, 0, 1)}; ruckig error results {errors}")
    print(f"ruckig cycles retried with min_velocity = -v_max (no profile within the limits): {retries}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
