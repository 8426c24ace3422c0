"""The benchmark's judgement: when a bound counts as crossed, when the path counts as lost, the ranking.

Each (experiment, scaler) is judged on its **noise-free run** and falls in one tier:

0. ``clean``: it reached the end of the path, crossed no bound, held the path and sent
   nothing a real arm's controller would reject;
1. ``interface limit crossed``: clean but for samples a real controller would reject (the
   applied torque's rate, the reference jerk or acceleration beyond the robot's declared
   interface limit by more than :data:`~atls.experiment.metrics.INTERFACE_TOL` of it,
   :func:`atls.experiment.metrics.interface_figures`); only a robot that declares interface
   limits (the Panda: Franka's) can land here;
2. ``bound crossed``: the unsaturated torque command (8) went beyond its bound (6) by
   more than :data:`TORQUE_CROSS_TOL` of the bound, or ``xdot`` went above
   ``xdot^+(x)`` (15) by more than :data:`VELOCITY_LEAVE_TOL` of it
   (:func:`atls.experiment.compare.velocity_bound_left`), while the path was held;
3. ``path lost``: its e_max (true q) is above :data:`PATH_LOST_FRACTION` of the path's
   size in joint space (:func:`path_size`), or it never reached the end of the path
   within the experiment's duration;
4. ``failed``: the run raised or gave non-finite figures.

The tier numbers are :data:`CLEAN`, :data:`INTERFACE`, :data:`CROSSED`, :data:`LOST` and
:data:`FAILED`.  The interface tier re-ranked the built-in Panda experiment (``panda_spline``)
when it came: a scaler clean there before may now stand below the clean ones.

Within a tier the earlier completion wins (the same order as completion time over
TOPP-RA's), then the smaller e_max of the noise-free run, then the smaller median e_max
over the noisy seeds; among the runs that lost the path the smaller e_max comes first
(how fast a lost path was run says nothing), then the completion.  Equal keys share a rank.  Over the suite, scalers are ordered by
their mean rank over the experiments, then by the number of experiments where they are
clean (more first).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from atls.core.paths import points_along
from atls.experiment.compare import VELOCITY_LEAVE_TOL
from atls.experiment.metrics import INTERFACE_TOL

__all__ = ["TORQUE_CROSS_TOL", "VELOCITY_LEAVE_TOL", "INTERFACE_TOL", "PATH_LOST_FRACTION", "TIERS", "CLEAN",
           "INTERFACE", "CROSSED", "LOST", "FAILED", "RULE", "PATH_LOST_RULE", "INTERFACE_RULE", "path_size", "num",
           "judge", "rank_key", "competition_ranks", "rank_suite"]

TORQUE_CROSS_TOL = 0.01
"""A torque bound counts as crossed where the command (8) exceeds it by more than 1 % of the bound:
a time-optimal profile rides the bound, and the feedback's correction of a few tenths of a percent
over it is saturated away without harm (TOPP-RA on the paper's experiment: 0.46 %)."""

PATH_LOST_FRACTION = 0.01
"""The path counts as lost where e_max (true q, noise-free) exceeds 1 % of the path's size."""

TIERS = ("clean", "interface limit crossed", "bound crossed", "path lost", "failed")
CLEAN, INTERFACE, CROSSED, LOST, FAILED = range(len(TIERS))
"""The tiers' numbers (indices of :data:`TIERS`): smaller ranks first."""

INTERFACE_RULE = ("a run crosses an interface limit when a real arm's controller would reject some of its samples: "
                  "the rate of the applied torque (gravity included: stricter than Franka's own check), the "
                  "reference joint jerk or the reference joint acceleration beyond the robot's declared interface "
                  f"limit by more than {INTERFACE_TOL:.0%} of it. Only robots that declare such limits can cross "
                  "them (the Panda carries Franka's, from libfranka's rate_limiting.h); the tier came after the "
                  "others and re-ranks the Panda experiment on purpose: a scaler whose torque rate is beyond "
                  "1,000 N m/s is no longer clean there")

PATH_LOST_RULE = ("the path counts as lost when the noise-free run's e_max (against the true q) exceeds "
                  f"{PATH_LOST_FRACTION:.0%} of the path's size in joint space (the diagonal of the box its joint "
                  "coordinates span, 1001 points of x), or when the run never reaches the end of the path within "
                  "the experiment's duration. A hundredth of the path's extent is about what a plot of the path "
                  "shows, and several times the noise-free tracking error of a scaler that keeps its bounds")

RULE = ("Each scaler is judged on its noise-free run of each experiment: first the tier (clean: the path "
        "completed, no bound crossed, the path held, no sample a real controller would reject; then interface "
        "limit crossed: the torque rate, the reference jerk or acceleration beyond the robot's interface limit "
        f"by more than {INTERFACE_TOL:.0%} of it; then bound crossed: the torque command (8) beyond its "
        f"bound by more than {TORQUE_CROSS_TOL:.0%} of it, or xdot above xdot+(x) by more than "
        f"{VELOCITY_LEAVE_TOL:.0%}; then path lost; then failed runs), then the completion time (the order of "
        "completion time over TOPP-RA's), then the noise-free e_max, then the median e_max over the noisy seeds; "
        "among the runs that lost the path the smaller e_max comes first, then the completion time; "
        "equal keys share a rank. Over the suite: the mean rank over the experiments, then the number of "
        "experiments where the scaler is clean (more first).")


def path_size(path, points: int = 1001) -> float:
    """The diagonal of the box that the path's joint coordinates span (joint units)."""
    q = points_along(path, points)
    return float(np.linalg.norm(q.max(axis=0) - q.min(axis=0)))


def num(v: Any) -> float | None:
    """``v`` as a finite float, or ``None`` (a missing, boolean or non-finite table value)."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def judge(row: dict[str, Any] | None, threshold: float) -> dict[str, Any]:
    """The verdict on a noise-free run's table row: its tier and the facts behind it."""
    if row is None or row.get("status") != "ok":
        return {"tier": FAILED, "verdict": TIERS[FAILED], "completed": False, "torque_crossed": False,
                "velocity_left": False, "bound_crossed": False, "interface_crossed": False, "path_lost": False}
    completed = num(row.get("t_complete")) is not None
    torque = (num(row.get("torque_cross_s")) or 0.0) > 0.0
    velocity = (num(row.get("velocity_bound_left_s")) or 0.0) > 0.0
    interface = (num(row.get("interface_rejected")) or 0.0) > 0.0  # a table of before the check: none
    e = num(row.get("e_max"))
    lost = (not completed) or e is None or e > threshold
    tier = LOST if lost else CROSSED if torque or velocity else INTERFACE if interface else CLEAN
    return {"tier": tier, "verdict": TIERS[tier], "completed": completed, "torque_crossed": torque,
            "velocity_left": velocity, "bound_crossed": torque or velocity, "interface_crossed": interface,
            "path_lost": lost}


def rank_key(entry: dict[str, Any]) -> tuple:
    """The sort key of an experiment's entry (see the module text); smaller is better."""
    def val(k: str) -> float:
        v = num(entry.get(k))
        return math.inf if v is None else v

    if entry["tier"] == LOST:  # a lost path: how far it was lost matters, not how fast it was run
        return (LOST, val("e_max"), val("t_complete"), val("e_max_median"))
    return (entry["tier"], val("t_complete"), val("e_max"), val("e_max_median"))


def competition_ranks(keys: Sequence[tuple]) -> list[int]:
    """1-based ranks of ``keys`` (smaller first); equal keys share the rank of the first of them."""
    order = sorted(range(len(keys)), key=lambda i: keys[i])
    ranks = [0] * len(keys)
    for pos, i in enumerate(order):
        prev = order[pos - 1] if pos else None
        ranks[i] = ranks[prev] if prev is not None and keys[prev] == keys[i] else pos + 1
    return ranks


def rank_suite(entries: Sequence[dict[str, Any]], scalers: Sequence[str],
               experiments: Sequence[str]) -> list[dict[str, Any]]:
    """The suite's ranking: per scaler its mean rank over the experiments (a missing entry counts as
    last), the experiments where it is clean, its rank per experiment; ordered, with the suite rank."""
    by = {(e["experiment"], e["scaler"]): e for e in entries}
    out = []
    for s in scalers:
        ranks = {x: (by[(x, s)]["rank"] if (x, s) in by else len(scalers)) for x in experiments}
        clean = sum(1 for x in experiments if (x, s) in by and by[(x, s)]["tier"] == CLEAN)
        out.append({"scaler": s, "mean_rank": float(np.mean(list(ranks.values()))), "clean": clean,
                    "experiments": len(experiments), "ranks": ranks})
    keys = [(round(r["mean_rank"], 9), -r["clean"]) for r in out]
    for r, rank in zip(out, competition_ranks(keys)):
        r["rank"] = rank
    return sorted(out, key=lambda r: (r["rank"], scalers.index(r["scaler"])))
