"""The paper's Figs. 5-9 (Sec. IV) as PNG files, from the runs of an experiment.

``paper_figures(out_dir, results, setup)`` picks the runs each figure needs:

* Fig. 5 ``fig5_no_filter.png``: the first run with scaler ``none`` and no noise:
  (a) reference and actual path in the plane, (b) joint torques, (c) joint velocities.
* Fig. 6 ``fig6_filter.png``: the first run with scaler ``atls`` and no noise:
  (a) xdot and xdot_max, (b) xddot with U_max and U_min, (c) torques, (d) velocities.
* Fig. 7 ``fig7_x_vs_r.png``: x(t) of that run against the nominal r(t).
* Fig. 8 ``fig8_noise_torques.png``: torques with sensor noise, (a) without the filter
  (scaler ``none``) and (b) with it (``atls``); needs both noisy runs.
* Fig. 9 ``fig9_noise_bounds.png``: the noisy ``atls`` run: (a) xdot and xdot_max,
  (b) xddot with U bounds.

A figure whose runs are missing is not produced.  Torques are the controller's
command (8) before the saturation (6), as in the paper, where Fig. 5(b) shows
tau_2 crossing its bound; the torque applied is that command clipped to the
bounds.  Joint velocities are the plant's (clipped at (7) when velocity
saturation is on); the reference ``qdot_d = Gamma' xdot`` is drawn thin beside
them.  Infinite acceleration bounds (where ``Gamma' = 0``) are clipped to the
edge of the plot.  Files are written atomically; matplotlib is used without
pyplot (Agg canvas), so no display and no global backend switch are needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from atls.experiment.units import units_of
from atls.outputs.atomic import atomic_path
from atls.outputs.plots import display_limit, has_bounds

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["paper_figures", "make_paper_figures", "FIGURE_FILES", "select_runs"]

FIGURE_FILES = {
    "fig5": "fig5_no_filter.png",
    "fig6": "fig6_filter.png",
    "fig7": "fig7_x_vs_r.png",
    "fig8": "fig8_noise_torques.png",
    "fig9": "fig9_noise_bounds.png",
}

DPI = 130
_JOINT_STYLES = ["-", "--", "-.", ":"]
_JOINT_COLORS = ["C0", "C1", "C2", "C4", "C5", "C6", "C8"]


# --- choosing runs ----------------------------------------------------------------------


def _first(results: Sequence, scaler: str, noisy: bool):
    for r in results:
        if r.spec.scaler == scaler and (r.spec.noise is not None) == noisy:
            return r
    return None


def select_runs(results: Sequence) -> dict:
    """The runs the figures use: ``no_filter``, ``filter``, ``no_filter_noise``, ``filter_noise`` (or None)."""
    return {
        "no_filter": _first(results, "none", False),
        "filter": _first(results, "atls", False),
        "no_filter_noise": _first(results, "none", True),
        "filter_noise": _first(results, "atls", True),
    }


# --- units and labels -------------------------------------------------------------------


def _joint_label(names: Sequence[str], symbol: str, i: int) -> str:
    """``symbol`` with joint index i + 1, and the joint's name when that says more."""
    name = names[i] if i < len(names) else ""
    plain = f"{symbol}{i + 1}"
    return plain if name in ("", f"q{i + 1}", plain) else f"{plain} ({name})"


class _Units:
    """The robot's units (:func:`atls.experiment.units.units_of`) and joint names, for labels."""

    def __init__(self, setup) -> None:
        self.u = units_of(setup.robot, setup.path)
        self.joints = [str(n) for n in setup.robot.joint_names]

    def __getattr__(self, name: str) -> str:
        return getattr(self.__dict__["u"], name)

    def joint(self, symbol: str, i: int) -> str:
        return _joint_label(self.joints, symbol, i)


# --- panels -----------------------------------------------------------------------------


def _legend(ax) -> None:
    """Legend to the right of a time plot, out of the curves' way."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)


def _panel_label(ax, letter: str) -> None:
    ax.set_title(f"({letter})", loc="left", fontsize=10, fontweight="bold")


def _bound_lines(ax, lo: np.ndarray, hi: np.ndarray, label: str) -> None:
    """Horizontal bound lines; one pair when every joint has the same bounds."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.allclose(lo, lo[0]) and np.allclose(hi, hi[0]):
        ax.axhline(hi[0], color="k", ls=":", lw=1.2, label=label)
        ax.axhline(lo[0], color="k", ls=":", lw=1.2)
    else:
        for i in range(lo.size):
            c = _JOINT_COLORS[i % len(_JOINT_COLORS)]
            ax.axhline(hi[i], color=c, ls=":", lw=1.0, label=f"{label} ({i + 1})")
            ax.axhline(lo[i], color=c, ls=":", lw=1.0)


def _margin_ylim(ax, values: Sequence[np.ndarray], pad: float = 0.08) -> None:
    v = np.concatenate([np.ravel(np.asarray(a, float)) for a in values])
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo or max(abs(hi), 1.0)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _torques(ax, result, setup, u: _Units, title: str | None = None) -> None:
    log, lim = result.log, setup.robot.limits
    for i in range(log.n):
        ax.plot(log.t, log.tau_cmd[:, i], color=_JOINT_COLORS[i % len(_JOINT_COLORS)],
                ls=_JOINT_STYLES[i % len(_JOINT_STYLES)], lw=1.2, label=u.joint("τ", i))
    _bound_lines(ax, lim.tau_min, lim.tau_max, "bounds (6)")
    _margin_ylim(ax, [log.tau_cmd, lim.tau_min, lim.tau_max])
    # the paper's torque plots show the controller's command (8), before the saturation (6)
    ax.set_ylabel(f"commanded torque (8) [{u.tau}]\n(before saturation)", fontsize=9)
    if title:
        ax.set_title(title, fontsize=10)
    _legend(ax)


def _velocities(ax, result, setup, u: _Units) -> None:
    log, lim = result.log, setup.robot.limits
    for i in range(log.n):
        c = _JOINT_COLORS[i % len(_JOINT_COLORS)]
        ax.plot(log.t, log.qdot_d[:, i], color=c, lw=0.7, alpha=0.45, ls=_JOINT_STYLES[i % len(_JOINT_STYLES)],
                label=u.joint("q̇d", i) + " reference")
    for i in range(log.n):
        ax.plot(log.t, log.qdot[:, i], color=_JOINT_COLORS[i % len(_JOINT_COLORS)],
                ls=_JOINT_STYLES[i % len(_JOINT_STYLES)], lw=1.4, label=u.joint("q̇", i))
    _bound_lines(ax, lim.qdot_min, lim.qdot_max, "bounds (7)")
    _margin_ylim(ax, [log.qdot, log.qdot_d, lim.qdot_min, lim.qdot_max])
    ax.set_ylabel(f"joint velocity [{u.qdot}]")
    _legend(ax)


def _xdot(ax, result, u: _Units) -> None:
    log = result.log
    ax.plot(log.t, log.xdot, color="C0", lw=1.4, label="ẋ")
    if np.isfinite(log.v_max).any():
        limit = display_limit(log.v_max, log.xdot, factor=1.3)
        vmax = np.clip(log.v_max, -limit, limit)
        ax.plot(log.t, vmax, color="C3", ls=":", lw=1.4, label="ẋ⁺ (velocity bound)")
    ax.set_ylabel(f"ẋ [{u.xdot}]")
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(log.xdot))) - 0.05)
    _legend(ax)


def _xddot(ax, result, u: _Units) -> None:
    log = result.log
    bounds = np.column_stack([log.u_min, log.u_max])
    limit = display_limit(bounds, log.xddot)
    shown = np.clip(bounds, -limit, limit)
    noisy = result.spec.noise is not None
    lw = 0.6 if noisy else 1.3
    ax.plot(log.t, shown[:, 1], color="C3", ls=":", lw=lw, label="U⁺")
    ax.plot(log.t, shown[:, 0], color="C2", ls=":", lw=lw, label="U⁻")
    ax.plot(log.t, log.xddot, color="C0", lw=1.2, label="ẍ")
    ax.set_ylim(-1.05 * limit, 1.05 * limit)
    if np.any(np.abs(bounds[np.isfinite(bounds)]) > limit) or not np.all(np.isfinite(bounds[~np.isnan(bounds)])):
        ax.text(0.01, 0.02, f"U bounds clipped to ±{limit:.3g}", transform=ax.transAxes, fontsize=7, color="0.3")
    ax.set_ylabel(f"ẍ [{u.xddot}]")
    _legend(ax)


def _plane(ax, result, setup, u: _Units) -> None:
    log = result.log
    path = setup.path
    xs = np.linspace(path.x_start, path.x_end, 721)
    g = np.zeros((3, path.n))
    ref = np.empty((xs.size, path.n))
    for k, x in enumerate(xs):
        path.evaluate(float(x), g)
        ref[k] = g[0]
    ax.plot(ref[:, 0], ref[:, 1], color="k", ls="--", lw=1.2, label="reference path Γ(x)")
    ax.plot(log.q[:, 0], log.q[:, 1], color="C0", lw=1.4, label="actual path q")
    ax.plot(log.q[0, 0], log.q[0, 1], "o", color="C0", ms=5, label="start")
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"{u.joint('q', 0)} [{u.q}]")
    ax.set_ylabel(f"{u.joint('q', 1)} [{u.q}]")
    ax.grid(True, alpha=0.3)
    e = result.metrics.e_max
    if e is not None:
        ax.plot([], [], " ", label=f"e_max = max ||q_d - q|| = {e:.4g} {u.q}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)


def _figure(width: float, height: float) -> "Figure":
    """A paper-sized figure; matplotlib is imported here, so that a run without figures never loads it
    (about 0.6 s of a command's start)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _time_axes(fig: Figure, rows: int):
    axes = fig.subplots(rows, 1, sharex=True)
    axes = np.atleast_1d(axes)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return axes


def _run_caption(result) -> str:
    s = result.spec
    noise = "" if s.noise is None else f", noise q {s.noise.q_pp:g} / q̇ {s.noise.qdot_pp:g} peak to peak"
    return f"run '{s.name}' (scaler {s.scaler}{noise})"


# --- figures ----------------------------------------------------------------------------


def _fig5(run, setup, u: _Units) -> Figure:
    fig = _figure(8.5, 10.5)
    gs = fig.add_gridspec(3, 1, height_ratios=[1.35, 1, 1])
    ax_a = fig.add_subplot(gs[0])
    ax_b = fig.add_subplot(gs[1])
    ax_c = fig.add_subplot(gs[2], sharex=ax_b)
    if run.log.n >= 2:
        _plane(ax_a, run, setup, u)
    else:
        ax_a.set_axis_off()
    _panel_label(ax_a, "a")
    _torques(ax_b, run, setup, u)
    _panel_label(ax_b, "b")
    ax_b.text(0.01, 0.03, "controller command (8) before saturation (6)", transform=ax_b.transAxes, fontsize=7,
              color="0.3")
    _velocities(ax_c, run, setup, u)
    _panel_label(ax_c, "c")
    for ax in (ax_b, ax_c):
        ax.grid(True, alpha=0.3)
    ax_c.set_xlabel("t [s]")
    fig.suptitle(f"Fig. 5 — without the scaling filter: {_run_caption(run)}", fontsize=11)
    return fig


def _fig6(run, setup, u: _Units) -> Figure:
    fig = _figure(8.5, 11)
    ax = _time_axes(fig, 4)
    _xdot(ax[0], run, u)
    _xddot(ax[1], run, u)
    _torques(ax[2], run, setup, u)
    _velocities(ax[3], run, setup, u)
    for a, letter in zip(ax, "abcd"):
        _panel_label(a, letter)
    e = run.metrics.e_max
    extra = f", e_max = {e:.4g} {u.q}" if e is not None else ""
    fig.suptitle(f"Fig. 6 — with the ATLS filter: {_run_caption(run)}{extra}", fontsize=11)
    return fig


def _fig7(run, setup, u: _Units) -> Figure:
    fig = _figure(8.5, 4.5)
    ax = fig.subplots()
    log = run.log
    ax.plot(log.t, log.x, color="C0", lw=1.6, label="x(t), filter output")
    ax.plot(log.t, log.r, color="C3", ls="--", lw=1.4, label="r(t), nominal time-law")
    ax.axhline(setup.path.x_end, color="0.4", ls=":", lw=1.0, label="path end")
    t_c = run.metrics.t_complete
    if t_c is not None:
        ax.axvline(t_c, color="0.6", ls="-.", lw=0.9, label=f"x reaches the end, t = {t_c:.3g} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"x, r [{u.x}]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    fig.suptitle(f"Fig. 7 — filter output x against reference r: {_run_caption(run)}", fontsize=11)
    return fig


def _fig8(without, with_, setup, u: _Units) -> Figure:
    fig = _figure(8.5, 7.5)
    ax = _time_axes(fig, 2)
    _torques(ax[0], without, setup, u, title=f"without the filter: {_run_caption(without)}")
    _torques(ax[1], with_, setup, u, title=f"with the filter: {_run_caption(with_)}")
    lo = min(a.get_ylim()[0] for a in ax)
    hi = max(a.get_ylim()[1] for a in ax)
    for a, letter in zip(ax, "ab"):
        a.set_ylim(lo, hi)
        _panel_label(a, letter)
    fig.suptitle("Fig. 8 — joint torques (command (8)) with sensor noise", fontsize=11)
    return fig


def _fig9(run, setup, u: _Units) -> Figure:
    fig = _figure(8.5, 6.5)
    ax = _time_axes(fig, 2)
    _xdot(ax[0], run, u)
    _xddot(ax[1], run, u)
    for a, letter in zip(ax, "ab"):
        _panel_label(a, letter)
    fig.suptitle(f"Fig. 9 — filter with sensor noise: {_run_caption(run)}", fontsize=11)
    return fig


def _save(fig: Figure, final: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # deferred: matplotlib is heavy to import and only some calls need it

    FigureCanvasAgg(fig)
    with atomic_path(final) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return final


def make_paper_figures(results: Sequence, setup) -> dict[str, Figure]:
    """The paper's Figs. 5-9 that ``results`` allow, as matplotlib figures keyed ``fig5`` ... ``fig9``.

    ``results`` are :class:`atls.experiment.run.RunResult`, ``setup`` the experiment's
    :class:`atls.experiment.prepare.Prepared`.  Runs are picked by scaler and noise (see
    :func:`select_runs`); a figure whose runs are absent is left out.
    """
    runs = select_runs(results)
    u = _Units(setup)
    nf, f, nfn, fn = runs["no_filter"], runs["filter"], runs["no_filter_noise"], runs["filter_noise"]
    plans: list[tuple[str, Callable[[], Figure] | None]] = [
        ("fig5", (lambda: _fig5(nf, setup, u)) if nf is not None else None),
        ("fig6", (lambda: _fig6(f, setup, u)) if f is not None and has_bounds(f.log) else None),
        ("fig7", (lambda: _fig7(f, setup, u)) if f is not None else None),
        ("fig8", (lambda: _fig8(nfn, fn, setup, u)) if nfn is not None and fn is not None else None),
        ("fig9", (lambda: _fig9(fn, setup, u)) if fn is not None and has_bounds(fn.log) else None),
    ]
    return {key: make() for key, make in plans if make is not None}


def paper_figures(out_dir: str | Path, results: Sequence, setup) -> list[Path]:
    """Write the figures of :func:`make_paper_figures` into ``out_dir`` (PNG); return the files."""
    return [_save(fig, Path(out_dir) / FIGURE_FILES[key]) for key, fig in make_paper_figures(results, setup).items()]
