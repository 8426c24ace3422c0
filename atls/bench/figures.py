"""The report's figures, as PNG bytes: per experiment the small multiples and the e_max scatter.

* :func:`small_multiples`: one row per scaler, three panels: (a) x(t) against r(t),
  (b) xdot against its bound xdot^+(x) (recomputed from the path and the
  joint-velocity limits at each logged x, as :func:`atls.experiment.compare.velocity_bound_left`
  does, so it exists for scalers that log no bounds), (c) the torque command (8) of
  every joint over its bound (6) (so that the bounds are +-1 for every joint);
  where a bound counts as crossed (:mod:`atls.bench.rules`) the samples are marked red.
* :func:`scatter`: e_max against completion time over TOPP-RA's, one marker per
  scaler (filled: noise-free; hollow: median over the noisy seeds), with the
  path-lost threshold.

matplotlib without pyplot (an Agg canvas), nothing global changed.
"""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from atls.bench import rules
from atls.core.bounds import velocity_bound_along
from atls.experiment.units import units_of

__all__ = ["small_multiples", "scatter", "scaler_color", "DPI"]

DPI = 90
_JOINT_COLORS = ("0.15", "#8c564b", "0.55", "#bcbd22", "0.35", "#c49c94", "0.7")
_MARKERS = {rules.CLEAN: "o", rules.INTERFACE: "D", rules.CROSSED: "^", rules.LOST: "X", rules.FAILED: "s"}


def scaler_color(i: int) -> str:
    """The colour of the suite's ``i``-th scaler in every figure."""
    return f"C{i % 10}"


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _torque_ratio(log, limits) -> np.ndarray:
    tau = log.tau_cmd
    return np.where(tau >= 0, tau / np.abs(limits.tau_max), tau / np.abs(limits.tau_min))


def _t_shown(results: Sequence, prepared) -> float:
    ends = [r.metrics.t_complete for r in results if r.metrics.t_complete is not None]
    t = max([prepared.timelaw.t_end, *ends]) * 1.12
    return min(prepared.experiment.duration, max(t, 10 * prepared.experiment.sample_time))


def _row(axes, result, prepared, color: str, t_max: float) -> None:
    log, lim = result.log, prepared.robot.limits
    ax_x, ax_v, ax_t = axes
    ax_x.plot(log.t, log.r, color="k", ls="--", lw=1.0)
    ax_x.plot(log.t, log.x, color=color, lw=1.5)
    vmax = velocity_bound_along(prepared.path, lim, log.x)
    shown = log.t <= t_max
    finite = vmax[np.isfinite(vmax) & shown]
    top = max(float(np.nanmax(log.xdot[shown])) if shown.any() else 0.0,
              float(np.percentile(finite, 95)) if finite.size else 0.0)
    ax_v.plot(log.t, np.minimum(vmax, 10 * top + 1), color="k", ls=":", lw=1.0)
    ax_v.plot(log.t, log.xdot, color=color, lw=1.3)
    with np.errstate(invalid="ignore"):
        left = (log.xdot > (1 + rules.VELOCITY_LEAVE_TOL) * vmax) & (log.x <= prepared.path.x_end)
    ax_v.plot(log.t[left], log.xdot[left], ".", color="red", ms=2)
    ax_v.set_ylim(min(0.0, float(np.nanmin(log.xdot[shown])) if shown.any() else 0.0) - 0.05 * top, 1.3 * top + 1e-9)
    ratio = _torque_ratio(log, lim)
    for j in range(ratio.shape[1]):  # joints in greys and browns: the scalers' colours stay theirs
        ax_t.plot(log.t, ratio[:, j], lw=0.8, alpha=0.9, color=_JOINT_COLORS[j % len(_JOINT_COLORS)])
    for b in (-1.0, 1.0):
        ax_t.axhline(b, color="k", ls=":", lw=1.0)
    over = np.abs(ratio) > 1 + rules.TORQUE_CROSS_TOL
    k, j = np.nonzero(over)
    ax_t.plot(log.t[k], np.clip(ratio[k, j], -1.6, 1.6), ".", color="red", ms=2)
    ax_t.set_ylim(-1.7, 1.7)


def small_multiples(results: Sequence, names: Sequence[str], colors: Sequence[str], prepared,
                    verdicts: Sequence[str]) -> bytes:
    """One row per run of ``results`` (labelled ``names`` and ``verdicts``), three panels each."""
    u = units_of(prepared.robot, prepared.path)
    n = len(results)
    fig = Figure(figsize=(11.0, 0.9 + 1.45 * n))
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(n, 3, sharex=True, squeeze=False))
    t_max = _t_shown(results, prepared)
    for i, (res, name, color, verdict) in enumerate(zip(results, names, colors, verdicts)):
        _row(axes[i], res, prepared, color, t_max)
        axes[i, 0].set_ylabel(f"{name}\n({verdict})", fontsize=8.5, color=color if verdict == "clean" else "0.2")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
    axes[0, 0].set_title(f"(a) x(t) [{u.x}] against r(t) (dashed)", fontsize=9, loc="left")
    axes[0, 1].set_title(f"(b) ẋ [{u.xdot}] against ẋ⁺(x) (dotted); red: left", fontsize=9, loc="left")
    axes[0, 2].set_title("(c) τ (8) / bound (6), per joint; red: beyond", fontsize=9, loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]", fontsize=8)
        ax.set_xlim(0.0, t_max)
    fig.subplots_adjust(left=0.1, right=0.99, top=1 - 0.35 / fig.get_figheight(), bottom=0.5 / fig.get_figheight(),
                        hspace=0.18, wspace=0.2)
    return _png(fig)


def scatter(entries: Sequence[dict], colors: dict[str, str], threshold: float, q_unit: str,
            x_key: str = "t_over_toppra", x_label: str = "completion time / TOPP-RA's") -> bytes:
    """e_max against completion time over TOPP-RA's (``x_key``), one marker per entry (see the module text)."""
    fig = Figure(figsize=(5.2, 3.9))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    xs_all = []
    for e in entries:
        x, y = e.get(x_key), e.get("e_max")
        if x is None or y is None or y <= 0:
            continue
        c = colors[e["scaler"]]
        ax.plot([x], [y], _MARKERS[e["tier"]], color=c, ms=8, label=f"{e['scaler']} ({e['verdict']})")
        ym = e.get("e_max_median")
        if e.get("noisy_runs") and ym and ym > 0:
            ax.plot([x], [ym], _MARKERS[e["tier"]], mfc="none", color=c, ms=8)
            ax.plot([x, x], [y, ym], color=c, lw=0.8, alpha=0.6)
        xs_all.append(x)
    ax.axhline(threshold, color="red", ls="--", lw=1.0, label="path lost above")
    ax.set_yscale("log")
    ax.set_xlabel(x_label, fontsize=9)
    ax.set_ylabel(f"e_max [{q_unit}] (filled: noise-free,\nhollow: median over seeds)", fontsize=9)
    if xs_all:
        lo, hi = min(xs_all), max(xs_all)
        pad = 0.05 * (hi - lo) + 0.01
        ax.set_xlim(lo - pad, hi + pad)
    ax.grid(True, which="both", alpha=0.25)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.subplots_adjust(left=0.2, right=0.62, top=0.96, bottom=0.14)
    return _png(fig)
