"""The compare overlay: x(t) of every scaler against r(t), xdot against xdot^+(x), the tracking error."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from atls.core.bounds import velocity_bound_along
from atls.experiment.units import units_of
from atls.outputs.atomic import atomic_path

__all__ = ["overlay_figure", "make_overlay_figure"]


def make_overlay_figure(results: Sequence, prepared):
    """The overlay as a matplotlib figure: x(t) of every run against r(t), drawn above them;
    xdot against xdot_max; the tracking error (log scale).  Axes in the path's unit and the
    robot's joint unit (:func:`atls.experiment.units.units_of`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # deferred: matplotlib is heavy to import and only some calls need it
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.5, 10.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    lim = prepared.robot.limits
    top = 0.0
    first = results[0].log
    # r(t) drawn above the runs (zorder): where a run follows r exactly, r stays visible
    axes[0].plot(first.t, first.r, color="k", ls="--", lw=1.4, label="r(t) (nominal)", zorder=10)
    for i, res in enumerate(results):
        log, c = res.log, f"C{i % 10}"
        lw = max(2.6 - 0.3 * i, 0.9)  # earlier runs thicker: coinciding curves stay visible
        axes[0].plot(log.t, log.x, color=c, lw=lw, label=res.spec.name)
        axes[1].plot(log.t, log.xdot, color=c, lw=lw, label=f"ẋ {res.spec.name}")
        vmax = velocity_bound_along(prepared.path, lim, log.x)
        axes[1].plot(log.t, vmax, color=c, lw=0.8, ls=":")
        e = np.linalg.norm(log.q_d - log.q, axis=1)
        axes[2].semilogy(log.t, np.maximum(e, 1e-12), color=c, lw=1.0, label=res.spec.name)
        if log.length:
            top = max(top, float(np.nanmax(log.xdot)))
    axes[1].plot([], [], color="0.3", ls=":", lw=0.8, label="ẋ⁺(x) of each (dotted)")
    axes[1].set_ylim(min(0.0, *(float(np.nanmin(r.log.xdot)) for r in results if r.log.length)) - 0.05,
                     1.3 * top + 0.05)
    u = units_of(prepared.robot, prepared.path)
    axes[0].set_ylabel(f"x, r [{u.x}]")
    axes[1].set_ylabel(f"ẋ [{u.xdot}]")
    axes[2].set_ylabel(f"‖q_d − q‖ [{u.q}]")
    axes[2].set_xlabel("t [s]")
    axes[0].set_title(f"{prepared.experiment.name}: scalers compared", fontsize=11)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)
    fig.subplots_adjust(left=0.08, right=0.78, top=0.95, bottom=0.06, hspace=0.12)
    return fig


def overlay_figure(final: Path, results: Sequence, prepared) -> Path:
    """Write :func:`make_overlay_figure` to ``final`` (PNG, atomically)."""
    fig = make_overlay_figure(results, prepared)
    with atomic_path(final) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return Path(final)
