"""Statistics of a sweep's table, per scaler and values of the swept parameters.

Runs are grouped per scaler and values of the swept parameters (every
parameter that takes more than one value, besides the seed): each group is one
cell of the grid, its runs the Monte-Carlo seeds.  For each group,
``compute_stats`` gives the number of runs, the failures, and for ``e_max``,
``e_max_measured``, ``t_complete``, ``torque_saturation_s`` and
``velocity_saturation_s`` the median, the 5th and 95th percentiles (linear
interpolation, numpy's default) and the worst (largest) value over the runs
that did not fail; ``t_complete`` also counts the runs that never completed
the path (not in its percentiles).  The interface check's figures (:data:`INTERFACE_METRICS`:
the samples a real controller would reject, the largest torque-rate and jerk ratios to the
robot's interface limits) are summarised the same way, over the runs whose robot declares the
limit (a ratio is ``None`` otherwise); :func:`format_stats` prints them where some run has one.

e_max is in the robot's joint units (m for slides, rad for hinges), given by the
``units`` the statistics are computed with.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from atls.experiment.tables import fmt, render
from atls.sweep.parameters import BY_NAME

__all__ = ["METRICS", "INTERFACE_METRICS", "compute_stats", "format_stats"]

INTERFACE_METRICS = ("interface_rejected", "tau_rate_max_ratio", "jerk_max_ratio")
"""The interface check's figures (:class:`atls.experiment.metrics.RunMetrics`) the statistics summarise."""

METRICS = ("e_max", "e_max_measured", "t_complete", "torque_saturation_s", "velocity_saturation_s",
           *INTERFACE_METRICS)


def _summary(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "p5": None, "p95": None, "worst": None}
    a = np.asarray(values, dtype=float)
    return {"n": int(a.size), "median": float(np.median(a)), "p5": float(np.percentile(a, 5)),
            "p95": float(np.percentile(a, 95)), "worst": float(a.max())}


def _group_key(sweep, p: dict) -> tuple:
    return (p["scaler"], *(p[k] for k in sweep.varied if k != "scaler"))


def compute_stats(sweep, rows: Sequence[dict], e_unit: str) -> dict:
    """Statistics per scaler and values of the swept parameters (see the module docstring);
    ``e_unit`` is the unit of e_max (the robot's joint unit)."""
    varied = [k for k in sweep.varied if k != "scaler"]
    planned: dict[tuple, int] = {}
    for p in sweep.points:
        k = _group_key(sweep, p)
        planned[k] = planned.get(k, 0) + 1
    members: dict[tuple, list[dict]] = {k: [] for k in planned}
    for r in rows:
        members.setdefault(_group_key(sweep, r), []).append(r)
    groups = []
    for key in planned:  # in grid order of first appearance (seeds outermost, so: the grid's order)
        rs = members[key]
        ok = [r for r in rs if r.get("status") == "ok"]
        failed = [r for r in rs if r.get("status") != "ok"]
        g: dict[str, Any] = {"scaler": key[0], "params": dict(zip(varied, key[1:])), "planned": planned[key],
                             "runs": len(rs), "failures": len(failed),
                             "errors": sorted({str(r.get("error")) for r in failed})[:5]}
        for m in METRICS:
            vals = [float(r[m]) for r in ok if r.get(m) is not None and math.isfinite(float(r[m]))]
            g[m] = _summary(vals)
        g["t_complete"]["incomplete"] = sum(1 for r in ok if r.get("t_complete") is None)
        groups.append(g)
    # order: scalers as listed, then parameter values ascending
    scaler_order = {s: i for i, s in enumerate(dict.fromkeys(p["scaler"] for p in sweep.points))}
    groups.sort(key=lambda g: (scaler_order.get(g["scaler"], 1 << 30), *(g["params"][k] for k in varied)))
    n_failed = sum(1 for r in rows if r.get("status") != "ok")
    b = sweep.base_noise
    return {
        "experiment": sweep.experiment.name,
        "config": str(sweep.experiment.source),
        "config_hash": sweep.config_hash,
        "template_run": sweep.base.name,
        "base_noise": None if b is None else b.as_dict(),
        "varied": list(sweep.varied),
        "runs_planned": len(sweep.points),
        "runs_done": len(rows),
        "runs_failed": n_failed,
        "percentiles": "linear interpolation (numpy default) over the runs that did not fail",
        "units": {"e_max": e_unit, "e_max_measured": e_unit, "t_complete": "s", "torque_saturation_s": "s",
                  "velocity_saturation_s": "s", "interface_rejected": "samples", "tau_rate_max_ratio": "1",
                  "jerk_max_ratio": "1"},
        "groups": groups,
    }


def _pv(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def format_stats(stats: dict) -> str:
    """The statistics as two tables: tracking errors; completion and saturation times."""
    varied = [k for k in stats["varied"] if k != "scaler"]
    key_heads = ["scaler", *(BY_NAME[k].short if k in BY_NAME else k for k in varied), "runs", "fail"]
    unit = stats.get("units", {}).get("e_max", "joint units")
    keys = []
    for g in stats["groups"]:
        runs = f"{g['runs']}" if g["runs"] == g["planned"] else f"{g['runs']}/{g['planned']}"
        keys.append([g["scaler"], *(_pv(g["params"][k]) for k in varied), runs, str(g["failures"])])
    q = ("median", "p5", "p95", "worst")
    t1 = render(None, [*key_heads, *q, *q],
                [k + [fmt(g[m][s]) for m in ("e_max", "e_max_measured") for s in q]
                 for k, g in zip(keys, stats["groups"])],
                groups=[("", len(key_heads)), (f"e_max [{unit}] (true q)", 4), (f"e_max [{unit}] (measured q)", 4)])
    t2 = render(None, [*key_heads, *q, "n/a", *q, *q],
                [k + [fmt(g["t_complete"][s], ".4g") for s in q] + [str(g["t_complete"]["incomplete"])]
                 + [fmt(g[m][s]) for m in ("torque_saturation_s", "velocity_saturation_s") for s in q]
                 for k, g in zip(keys, stats["groups"])],
                groups=[("", len(key_heads)), ("t_complete [s]", 5), ("torque sat. [s]", 4),
                        ("velocity sat. [s]", 4)])
    tables = [t1, "", t2]
    if any(g.get(m, {}).get("n") for g in stats["groups"] for m in INTERFACE_METRICS[1:]):
        tables += ["", render(None, [*key_heads, *q, *q, *q],
                              [k + [fmt(g[m][s]) for m in INTERFACE_METRICS for s in q]
                               for k, g in zip(keys, stats["groups"])],
                              groups=[("", len(key_heads)), ("rejected samples", 4), ("torque rate / limit", 4),
                                      ("jerk / limit", 4)])]
    b = stats.get("base_noise")
    noise = "" if b is None else (f"; noise scale 1 = {b['kind']} q_pp {b['q_pp']:g} {unit}, qdot_pp "
                                  f"{b['qdot_pp']:g} {unit}/s (peak to peak)")
    head = (f"== sweep {stats['experiment']}: {stats['runs_done']}/{stats['runs_planned']} runs, "
            f"{stats['runs_failed']} failed{noise} ==")
    foot = "percentiles over the runs that did not fail; t_complete n/a: runs that never completed the path"
    if len(tables) > 3:
        foot += ("; rejected samples: those a real controller would reject (beyond the robot's interface limits), "
                 "ratios: the largest over the limit")
    return "\n".join([head, *tables, foot])
