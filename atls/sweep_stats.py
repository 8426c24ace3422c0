"""Statistics and plots of a sweep's table.

Runs are grouped per scaler and values of the swept parameters (every
parameter that takes more than one value, besides the seed): each group is one
cell of the grid, its runs the Monte-Carlo seeds.  For each group,
``compute_stats`` gives the number of runs, the failures, and for ``e_max``,
``e_max_measured``, ``t_complete``, ``torque_saturation_s`` and
``velocity_saturation_s`` the median, the 5th and 95th percentiles (linear
interpolation, numpy's default) and the worst (largest) value over the runs
that did not fail; ``t_complete`` also counts the runs that never completed
the path (not in its percentiles).

Plots (PNG, matplotlib without pyplot):

* ``e_max_vs_noise.png``: e_max (true q, and measured q) against the noise
  amplitude q_pp, per scaler: the median, the 5-95 % band, the worst;
* ``t_complete.png``: the completion time per scaler (box plots, per noise amplitude
  where it is swept);
* ``e_max_vs_<parameter>.png`` for every other swept number (mass_scale, tau_scale, ...).

Each plot holds the parameters it does not show at their reference value: 1 where
it was swept, else the first value listed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["METRICS", "compute_stats", "format_stats", "sweep_plots", "plot_files_in", "json_safe"]

METRICS = ("e_max", "e_max_measured", "t_complete", "torque_saturation_s", "velocity_saturation_s")
LABELS = {
    "e_max": "e_max [m]", "e_max_measured": "e_max meas [m]", "t_complete": "t_complete [s]",
    "torque_saturation_s": "tau sat [s]", "velocity_saturation_s": "qdot sat [s]",
}
SHORT = {"noise_scale": "noise", "mass_scale": "mass", "friction_scale": "friction", "tau_scale": "tau",
         "qdot_scale": "qdot", "kp_scale": "kp", "kv_scale": "kv"}


def json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def _summary(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "p5": None, "p95": None, "worst": None}
    a = np.asarray(values, dtype=float)
    return {"n": int(a.size), "median": float(np.median(a)), "p5": float(np.percentile(a, 5)),
            "p95": float(np.percentile(a, 95)), "worst": float(a.max())}


def _group_key(sweep, p: dict) -> tuple:
    return (p["scaler"], *(p[k] for k in sweep.varied if k != "scaler"))


def compute_stats(sweep, rows: Sequence[dict]) -> dict:
    """Statistics per scaler and values of the swept parameters (see the module docstring)."""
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
        "groups": groups,
    }


def _f(v: Any, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return format(v, spec)


def _pv(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _table(head_groups: list[tuple[str, list[str]]], rows: list[list[str]], left: int) -> list[str]:
    heads = [h for _, hs in head_groups for h in hs]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(heads)]
    # the group titles span their columns
    top, i = [], 0
    for title, hs in head_groups:
        span = sum(widths[i:i + len(hs)]) + 2 * (len(hs) - 1)
        top.append(title.center(span) if title else " " * span)
        i += len(hs)
    line = lambda cells: "  ".join(c.ljust(w) if j < left else c.rjust(w)  # noqa: E731
                                   for j, (c, w) in enumerate(zip(cells, widths)))
    out = ["  ".join(top).rstrip(), line(heads), line(["-" * w for w in widths])]
    return out + [line(r) for r in rows]


def format_stats(stats: dict) -> str:
    """The statistics as two tables: tracking errors; completion and saturation times."""
    varied = [k for k in stats["varied"] if k != "scaler"]
    key_heads = ["scaler", *(SHORT.get(k, k) for k in varied), "runs", "fail"]
    left = 1
    keys = []
    for g in stats["groups"]:
        runs = f"{g['runs']}" if g["runs"] == g["planned"] else f"{g['runs']}/{g['planned']}"
        keys.append([g["scaler"], *(_pv(g["params"][k]) for k in varied), runs, str(g["failures"])])
    q = ("median", "p5", "p95", "worst")
    t1 = _table([("", key_heads), ("e_max [m] (true q)", list(q)), ("e_max [m] (measured q)", list(q))],
                [k + [_f(g[m][s]) for m in ("e_max", "e_max_measured") for s in q]
                 for k, g in zip(keys, stats["groups"])], left)
    t2 = _table([("", key_heads), ("t_complete [s]", [*q, "n/a"]), ("torque sat. [s]", list(q)),
                 ("velocity sat. [s]", list(q))],
                [k + [_f(g["t_complete"][s], ".4g") for s in q] + [str(g["t_complete"]["incomplete"])]
                 + [_f(g[m][s]) for m in ("torque_saturation_s", "velocity_saturation_s") for s in q]
                 for k, g in zip(keys, stats["groups"])], left)
    b = stats.get("base_noise")
    noise = "" if b is None else (f"; noise scale 1 = {b['kind']} q_pp {b['q_pp']:g} m, qdot_pp {b['qdot_pp']:g} "
                                  "(peak to peak)")
    head = (f"== sweep {stats['experiment']}: {stats['runs_done']}/{stats['runs_planned']} runs, "
            f"{stats['runs_failed']} failed{noise} ==")
    foot = ("percentiles over the runs that did not fail; t_complete n/a: runs that never completed the path")
    return "\n".join([head, *t1, "", *t2, foot])


# --- plots ------------------------------------------------------------------------


def plot_files_in(out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    return sorted(out_dir.glob("e_max_vs_*.png")) + ([out_dir / "t_complete.png"] if (out_dir / "t_complete.png").exists() else [])


def _reference(sweep, k: str) -> Any:
    vals = list(dict.fromkeys(p[k] for p in sweep.points))
    return 1.0 if 1.0 in vals else vals[0]


def _at_reference(sweep, rows: Sequence[dict], free: Sequence[str]) -> list[dict]:
    fixed = {k: _reference(sweep, k) for k in sweep.varied if k != "scaler" and k not in free}
    return [r for r in rows if all(r.get(k) == v for k, v in fixed.items())]


def _fixed_caption(sweep, free: Sequence[str]) -> str:
    fixed = [f"{k} = {_reference(sweep, k):g}" for k in sweep.varied if k != "scaler" and k not in free]
    return ("; " + ", ".join(fixed)) if fixed else ""


def _cells(rows: Sequence[dict], scaler: str, k: str, metric: str) -> tuple[list[float], list[list[float]]]:
    by: dict[float, list[float]] = {}
    for r in rows:
        if r["scaler"] != scaler or r.get("status") != "ok" or r.get(metric) is None:
            continue
        by.setdefault(float(r[k]), []).append(float(r[metric]))
    xs = sorted(by)
    return xs, [by[x] for x in xs]


def _save(fig, final: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from atls.outputs import atomic_path

    FigureCanvasAgg(fig)
    with atomic_path(final) as tmp:
        fig.savefig(tmp, format="png", dpi=130)
    return final


def _band_plot(ax, rows, scalers, k, metric, xscale: float, colors) -> bool:
    drew = False
    for i, s in enumerate(scalers):
        xs, vals = _cells(rows, s, k, metric)
        if not xs:
            continue
        x = np.asarray(xs) * xscale
        med = [np.median(v) for v in vals]
        lo = [np.percentile(v, 5) for v in vals]
        hi = [np.percentile(v, 95) for v in vals]
        worst = [max(v) for v in vals]
        c = colors[i % len(colors)]
        ax.fill_between(x, lo, hi, color=c, alpha=0.13, lw=0)
        ax.plot(x, med, "o-", color=c, lw=1.6, ms=4, label=s)
        ax.plot(x, worst, "v:", color=c, lw=0.9, ms=3)
        drew = True
    return drew


def sweep_plots(out_dir: Path, sweep, rows: Sequence[dict]) -> list[Path]:
    """Write the plots the sweep allows; return the files written."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullLocator

    out_dir = Path(out_dir)
    scalers = list(dict.fromkeys(p["scaler"] for p in sweep.points))
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]
    written: list[Path] = []
    b = sweep.base_noise
    numeric = [k for k in sweep.varied if k != "scaler"]
    for k in numeric:
        sub = _at_reference(sweep, rows, [k])
        noise = k == "noise_scale" and b is not None and b.q_pp > 0
        xscale = b.q_pp if noise else 1.0
        fig = Figure(figsize=(11, 4.4), layout="constrained")
        axes = fig.subplots(1, 2, sharex=True)
        drew = False
        for ax, metric, title in zip(axes, ("e_max", "e_max_measured"), ("against the true q", "against the measured q")):
            drew |= _band_plot(ax, sub, scalers, k, metric, xscale, colors)
            ax.set_title(f"e_max {title}", fontsize=10)
            ax.set_ylabel("e_max [m]")
            ax.set_xlabel(f"noise amplitude q_pp [m] (qdot_pp = {b.qdot_pp / b.q_pp:g} q_pp)" if noise else k)
            ax.grid(True, which="both", alpha=0.3)
            xs = sorted({float(r[k]) * xscale for r in sub})
            if xs and min(xs) > 0 and len(xs) > 1:
                ax.set_xscale("log")
            if xs:  # ticks at the swept values, plainly labelled
                ax.set_xticks(xs, [f"{x:g}" for x in xs])
                ax.xaxis.set_minor_locator(NullLocator())
            ys = [float(r[metric]) for r in sub if r.get("status") == "ok" and r.get(metric) is not None]
            if ys and min(ys) > 0:
                ax.set_yscale("log")
        if not drew:
            continue
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper", fontsize=8,
                   title="scaler", title_fontsize=8)
        n_seeds = len({r.get("seed") for r in sub})
        what = "noise amplitude" if noise else k
        fig.suptitle(f"{sweep.experiment.name}: e_max against {what}, {n_seeds} seeds per point"
                     f"{_fixed_caption(sweep, [k])}\nsolid: median; band: 5th-95th percentile; dotted: worst",
                     fontsize=10)
        name = "e_max_vs_noise.png" if k == "noise_scale" else f"e_max_vs_{k}.png"
        written.append(_save(fig, out_dir / name))

    # completion time per scaler (per noise amplitude where swept)
    per = "noise_scale" if "noise_scale" in numeric else None
    sub = _at_reference(sweep, rows, [per] if per else [])
    levels = sorted({float(r[per]) for r in sub}) if per else [None]
    fig = Figure(figsize=(min(11.0, max(5.0, 1.0 + 0.45 * len(scalers) * len(levels))), 4.2), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(levels)
    drew = False
    handles = []
    for j, lv in enumerate(levels):
        data, pos, incomplete = [], [], []
        for i, s in enumerate(scalers):
            rs = [r for r in sub if r["scaler"] == s and r.get("status") == "ok" and (lv is None or float(r[per]) == lv)]
            vals = [float(r["t_complete"]) for r in rs if r.get("t_complete") is not None]
            if not rs:
                continue
            data.append(vals if vals else [math.nan])
            pos.append(i + (j - (len(levels) - 1) / 2) * width)
            incomplete.append(len(rs) - len(vals))
        if not data:
            continue
        c = colors[j % len(colors)]
        bp = ax.boxplot(data, positions=pos, widths=width * 0.85, whis=(5, 95), patch_artist=True,
                        showfliers=True, flierprops={"markersize": 2})
        for box in bp["boxes"]:
            box.set(facecolor=c, alpha=0.45)
        for med in bp["medians"]:
            med.set(color=c, lw=2.0)
        handles.append((bp["boxes"][0], f"noise x {lv:g}" if lv is not None else "all runs"))
        for x, n_inc, vals in zip(pos, incomplete, data):
            if n_inc:
                top = np.nanmax(vals) if np.any(np.isfinite(vals)) else 0.0
                ax.annotate(f"{n_inc} n/c", (x, top), textcoords="offset points", xytext=(0, 4),
                            ha="center", fontsize=6)
        drew = True
    if drew:
        ax.set_xticks(range(len(scalers)), scalers)
        ax.set_ylabel("completion time t_complete [s]")
        ax.grid(True, axis="y", alpha=0.3)
        if len(levels) > 1 or levels[0] is not None:
            ax.legend([h for h, _ in handles], [lab for _, lab in handles], fontsize=7, loc="best")
        ax.set_title(f"{sweep.experiment.name}: completion time per scaler{_fixed_caption(sweep, [per] if per else [])}"
                     "\nbox: 25th-75th percentile, line: median, whiskers: 5th-95th; n/c: runs that never completed",
                     fontsize=9)
        written.append(_save(fig, out_dir / "t_complete.png"))
    return written
