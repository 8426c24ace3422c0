"""Plots of a sweep's table (PNG, matplotlib without pyplot).

* ``e_max_vs_noise.png``: e_max (true q, and measured q) against the noise
  amplitude q_pp, per scaler: the median, the 5-95 % band, the worst;
* ``t_complete.png``: the completion time per scaler (box plots, per noise amplitude
  where it is swept);
* ``e_max_vs_<parameter>.png`` for every other swept number (mass_scale, tau_scale, ...).

Each plot holds the parameters it does not show at their reference value: 1 where
it was swept, else the first value listed.  e_max is in the robot's joint unit.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from atls.outputs.atomic import atomic_path

__all__ = ["sweep_plots", "plot_files_in"]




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


COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]


def _save(fig, final: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # deferred: matplotlib is heavy to import and only some calls need it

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


def _e_max_plot(out_dir: Path, sweep, rows: Sequence[dict], k: str, scalers: list[str], e_unit: str) -> Path | None:
    """e_max (true and measured q) against the swept parameter ``k``, per scaler."""
    from matplotlib.figure import Figure  # deferred: matplotlib is heavy to import and only some calls need it
    from matplotlib.ticker import NullLocator

    b = sweep.base_noise
    sub = _at_reference(sweep, rows, [k])
    noise = k == "noise_scale" and b is not None and b.q_pp > 0
    xscale = b.q_pp if noise else 1.0
    fig = Figure(figsize=(11, 4.4), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True)
    drew = False
    for ax, metric, title in zip(axes, ("e_max", "e_max_measured"), ("against the true q", "against the measured q")):
        drew |= _band_plot(ax, sub, scalers, k, metric, xscale, COLORS)
        ax.set_title(f"e_max {title}", fontsize=10)
        ax.set_ylabel(f"e_max [{e_unit}]")
        ax.set_xlabel(f"noise amplitude q_pp [{e_unit}] (qdot_pp = {b.qdot_pp / b.q_pp:g} q_pp)" if noise else k)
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
        return None
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper", fontsize=8,
               title="scaler", title_fontsize=8)
    n_seeds = len({r.get("seed") for r in sub})
    what = "noise amplitude" if noise else k
    fig.suptitle(f"{sweep.experiment.name}: e_max against {what}, {n_seeds} seeds per point"
                 f"{_fixed_caption(sweep, [k])}\nsolid: median; band: 5th-95th percentile; dotted: worst",
                 fontsize=10)
    name = "e_max_vs_noise.png" if k == "noise_scale" else f"e_max_vs_{k}.png"
    return _save(fig, out_dir / name)


def _boxes(ax, sub: Sequence[dict], scalers: list[str], per: str | None, levels: list) -> list:
    """One box per scaler and level of ``per``; returns the legend handles."""
    width = 0.8 / len(levels)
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
        c = COLORS[j % len(COLORS)]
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
    return handles


def _t_complete_plot(out_dir: Path, sweep, rows: Sequence[dict], scalers: list[str]) -> Path | None:
    """The completion time per scaler (per noise amplitude where it is swept)."""
    from matplotlib.figure import Figure  # deferred: matplotlib is heavy to import and only some calls need it

    per = "noise_scale" if "noise_scale" in sweep.varied else None
    sub = _at_reference(sweep, rows, [per] if per else [])
    levels = sorted({float(r[per]) for r in sub}) if per else [None]
    fig = Figure(figsize=(min(11.0, max(5.0, 1.0 + 0.45 * len(scalers) * len(levels))), 4.2), layout="constrained")
    ax = fig.subplots()
    handles = _boxes(ax, sub, scalers, per, levels)
    if not handles:
        return None
    ax.set_xticks(range(len(scalers)), scalers)
    ax.set_ylabel("completion time t_complete [s]")
    ax.grid(True, axis="y", alpha=0.3)
    if len(levels) > 1 or levels[0] is not None:
        ax.legend([h for h, _ in handles], [lab for _, lab in handles], fontsize=7, loc="best")
    ax.set_title(f"{sweep.experiment.name}: completion time per scaler{_fixed_caption(sweep, [per] if per else [])}"
                 "\nbox: 25th-75th percentile, line: median, whiskers: 5th-95th; n/c: runs that never completed",
                 fontsize=9)
    return _save(fig, out_dir / "t_complete.png")


def sweep_plots(out_dir: Path, sweep, rows: Sequence[dict], e_unit: str) -> list[Path]:
    """Write the plots the sweep allows; return the files written (``e_unit``: e_max's unit)."""
    out_dir = Path(out_dir)
    scalers = list(dict.fromkeys(p["scaler"] for p in sweep.points))
    written = [_e_max_plot(out_dir, sweep, rows, k, scalers, e_unit) for k in sweep.varied if k != "scaler"]
    written.append(_t_complete_plot(out_dir, sweep, rows, scalers))
    return [w for w in written if w is not None]
