"""``atls compare [CONFIG] [--scalers a,b,...] [--out DIR] [--force]``: the peers side by side.

Runs several scalers on one experiment (by default the paper's, and every
peer: ``none, atls, symmetric, dahl_nielsen, ruckig, toppra``), each on the
same robot, path, time-law, controller and plant, without noise; prints one
table and writes, into ``DIR/<experiment>/compare/``:

* ``summary.json``: one run per scaler, the schema of ``atls run`` (the run is
  named after its scaler), with these figures added to each run:
  ``compute_us_median`` / ``compute_us_p99`` (wall-clock time of one
  ``scaler.sample`` call, measured here around the call, not inside the
  scaler), ``precompute_s`` (the offline work done when the scaler is built:
  TOPP-RA's optimization; ``None`` for the online scalers, whose construction
  is not timed), ``t_complete_over_toppra``, where and by how much the
  velocity bound was left (``velocity_bound_left_*`` and ``x_overshoot``, see
  :func:`velocity_bound_left`), the delay behind r along the way (``lag_max``,
  ``lag_at_r_end``, :func:`lag_figures`), the time the acceleration went beyond
  the symmetric bound ``min(|U^-|, U^+)`` (``beyond_symmetric_bound_s``), and for
  ``toppra`` / ``ruckig`` their own figures (``toppra_duration_s``, ``toppra_iterations``,
  ``toppra_torque_excess_rel``; ``ruckig_unreachable``, ``ruckig_behind``, ``ruckig_errors``);
* ``<experiment>_compare.rrd``: every scaler's run in one Rerun recording;
* ``compare_overlay.png``: x(t) of each scaler against r(t), xdot of each
  against its xdot_max(x), and the tracking error.

A scaler's options are those of the experiment's first noise-free run with that
scaler and no model mismatch, if it has one; otherwise its defaults.  A run
that raises is reported in the table and in summary.json (``error``) and the
command exits 1 after writing the outputs; a bad config or ``--scalers``
exits 2 (:class:`atls.config.ConfigError`), existing outputs without ``--force`` 1.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path
from typing import Sequence

import numpy as np

from atls import scalers
from atls.summary import experiment_header, json_safe, summary_row
from atls.tables import fmt, render
from atls.config import DEFAULT_CONFIG, ConfigError, Experiment, RunSpec, load_experiment
from atls.outputs import atomic_path, prepare_dir, write_json

__all__ = ["DEFAULT_SCALERS", "configure_parser", "command", "compare_experiment", "compare_specs",
           "velocity_bound_left", "lag_figures", "asymmetric_use", "format_compare_table", "TimedScaler",
           "VELOCITY_LEAVE_TOL", "output_names"]

DEFAULT_SCALERS = ("none", "atls", "atls_lookahead", "symmetric", "dahl_nielsen", "ruckig", "toppra")

VELOCITY_LEAVE_TOL = 0.01
"""The velocity bound counts as left where ``xdot > (1 + VELOCITY_LEAVE_TOL) xdot^+(x)``.

Below that, the excess is the bound's own motion between samples (about
``T xdot |d xdot^+ / dx|``, 1.7e-3 relative on the paper's experiment; see
tests/expected.toml)."""


# --- timing each sample call --------------------------------------------------------------


class TimedScaler:
    """A scaler that times its inner scaler's ``sample`` (``time.perf_counter_ns`` around the call)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.ns: list[int] = []

    def reset(self) -> None:
        self.ns.clear()
        self.inner.reset()

    def sample(self, k, t, q, qdot):
        t0 = time.perf_counter_ns()
        ps = self.inner.sample(k, t, q, qdot)
        self.ns.append(time.perf_counter_ns() - t0)
        return ps

    def stats_us(self) -> tuple[float | None, float | None]:
        if not self.ns:
            return None, None
        a = np.asarray(self.ns, dtype=float) * 1e-3
        return float(np.median(a)), float(np.percentile(a, 99))


# --- figures of a run that the metrics do not have ---------------------------------------


def velocity_bound_left(log, path, limits, tol: float = VELOCITY_LEAVE_TOL) -> dict:
    """Where and by how much ``xdot_k`` exceeded ``xdot^+(x_k)`` (15), for any scaler.

    The bound is recomputed from the path and the joint-velocity ``limits`` at
    each logged ``x_k`` (it is what the KBE logs, and it exists for scalers that
    compute no bounds too).  Only samples on the path (``x_k <= x_end``) count;
    a scaler that overshoots the end is reported by ``x_overshoot``.  Returns
    ``velocity_bound_left_s`` (time with ``xdot > (1 + tol) xdot^+``),
    ``..._first_t`` / ``..._first_x`` (where that first happened, ``None`` if
    never), and the largest excess ``..._worst_excess`` (absolute, path units/s),
    ``..._worst_rel`` (relative to the bound there), ``..._worst_t``, ``..._worst_x``.
    """
    from atls.bounds import velocity_bound
    from atls.metrics import COMPLETION_TOL

    n = log.length
    x, xdot, t = log.x, log.xdot, log.t
    g = np.zeros((3, path.n))
    vmax = np.empty(n)
    lo, hi = limits.qdot_min.tolist(), limits.qdot_max.tolist()
    for k in range(n):
        path.evaluate(float(x[k]), g)
        vmax[k] = velocity_bound(g[1].tolist(), lo, hi)
    on_path = x <= path.x_end + COMPLETION_TOL
    with np.errstate(invalid="ignore", divide="ignore"):
        excess = np.where(on_path & np.isfinite(vmax), xdot - vmax, -np.inf)
        rel = np.where(vmax > 0, excess / vmax, np.where(excess > 0, np.inf, -np.inf))
    left = rel > tol
    out = {"velocity_bound_left_s": float(np.count_nonzero(left) * log.T),
           "velocity_bound_left_first_t": None, "velocity_bound_left_first_x": None,
           "velocity_bound_left_worst_excess": 0.0, "velocity_bound_left_worst_rel": 0.0,
           "velocity_bound_left_worst_t": None, "velocity_bound_left_worst_x": None,
           "x_overshoot": float(max(np.max(x) - path.x_end, 0.0)) if n else 0.0}
    if left.any():
        k0 = int(np.argmax(left))
        out["velocity_bound_left_first_t"] = float(t[k0])
        out["velocity_bound_left_first_x"] = float(x[k0])
    if n and np.max(excess) > 0:
        kw = int(np.argmax(excess))
        out["velocity_bound_left_worst_excess"] = float(excess[kw])
        out["velocity_bound_left_worst_rel"] = float(rel[kw])
        out["velocity_bound_left_worst_t"] = float(t[kw])
        out["velocity_bound_left_worst_x"] = float(x[kw])
    return out


def lag_figures(log, timelaw) -> dict:
    """The delay of the path motion behind the nominal time-law, ``lag_k = t_k - r^{-1}(x_k)``.

    ``lag_max``: the largest lag while r runs (``t_k <= t_end``);
    ``lag_at_r_end``: the lag when r reaches its end (``None`` if the log is
    shorter).  A negative lag is a motion ahead of r.
    """
    from atls.scalers.dahl_nielsen import TimeLawInverse

    inv = TimeLawInverse(timelaw, log.T)
    t_end = timelaw.t_end
    lag_max, lag_end = None, None
    for tk, xk in zip(log.t.tolist(), log.x.tolist()):
        if tk > t_end + 0.5 * log.T:
            break
        lag = tk - inv(xk)[0]
        lag_max = lag if lag_max is None or lag > lag_max else lag_max
        lag_end = lag if abs(tk - t_end) <= 0.5 * log.T else lag_end
    return {"lag_max": lag_max, "lag_at_r_end": lag_end}


def asymmetric_use(log) -> dict:
    """``beyond_symmetric_bound_s``: time in which ``|xddot|`` exceeded the symmetric
    bound ``min(|U^-|, U^+)`` (where ``U^- < 0 < U^+``): what an asymmetric design can use."""
    u_min, u_max, u = log.u_min, log.u_max, log.xddot
    with np.errstate(invalid="ignore"):
        ok = (u_min < 0) & (u_max > 0)
        sym = np.minimum(-u_min, u_max)
        beyond = ok & (np.abs(u) > sym * (1 + 1e-9))
    return {"beyond_symmetric_bound_s": float(np.count_nonzero(beyond) * log.T)}


# --- the comparison ----------------------------------------------------------------------


def output_names(experiment: Experiment) -> list[str]:
    return ["summary.json", f"{experiment.name}_compare.rrd", "compare_overlay.png"]


def compare_specs(experiment: Experiment, names: Sequence[str]) -> list[RunSpec]:
    """One noise-free run per scaler, named after it, with the experiment's options for it if any."""
    specs = []
    for name in names:
        options: dict = {}
        for r in experiment.runs:
            if r.scaler == name and r.noise is None and r.mass_scale == 1.0 and r.friction_scale == 1.0:
                options = dict(r.options)
                break
        specs.append(RunSpec(name, name, options))
    return specs


def parse_scalers(text: str | None) -> list[str]:
    known = scalers.names()
    if text is None:
        return [n for n in DEFAULT_SCALERS if n in known]
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ConfigError("--scalers", "", "give at least one scaler name, e.g. --scalers atls,ruckig")
    for n in names:
        if n not in known:
            raise ConfigError("--scalers", "", f"unknown scaler {n!r}; known: {', '.join(known)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError("--scalers", "", f"scaler {dup[0]!r} is given more than once")
    return names


def _extra_metrics(result, timed: TimedScaler | None, prepared) -> dict:
    inner = timed.inner if timed is not None else None
    median, p99 = timed.stats_us() if timed is not None else (None, None)
    extra = {"compute_us_median": median, "compute_us_p99": p99,
             "precompute_s": getattr(inner, "precompute_s", None)}
    extra.update(velocity_bound_left(result.log, prepared.path, prepared.robot.limits))
    extra.update(lag_figures(result.log, prepared.timelaw))
    extra.update(asymmetric_use(result.log))
    profile = getattr(inner, "profile", None)
    if result.spec.scaler == "toppra" and profile is not None:
        extra["toppra_duration_s"] = profile.duration
        extra["toppra_iterations"] = profile.iterations
        extra["toppra_torque_excess_rel"] = profile.torque_excess_rel
    if result.spec.scaler == "ruckig":
        for attr in ("unreachable", "behind", "errors"):
            if hasattr(inner, attr):
                extra[f"ruckig_{attr}"] = int(getattr(inner, attr))
    return extra


def _error_row(spec: RunSpec, message: str) -> dict:
    from atls.summary import SUMMARY_FIELDS

    row = {"name": spec.name, "scaler": spec.scaler, "options": spec.options, "noise": None}
    for k in SUMMARY_FIELDS:
        row[k] = None
    row.update({"wall_s": None, "realtime_factor": None, "error": message})
    return row


def compare_experiment(experiment: Experiment, names: Sequence[str], out_root: Path, force: bool, *,
                       figures: bool = True, recording: bool = True, stream=None) -> dict:
    """Run ``names`` on ``experiment``, print the table, write the outputs; return the summary."""
    from atls.run import run, setup

    stream = stream or sys.stdout
    out_dir = Path(out_root) / experiment.name / "compare"
    prepare_dir(out_dir, output_names(experiment), force)
    prepared = setup(experiment)
    results, rows = [], []
    for spec in compare_specs(experiment, names):
        print(f"  running {experiment.name}/{spec.name} ...", file=stream, flush=True)
        built: list[TimedScaler] = []

        def timed(scaler):
            built.append(TimedScaler(scaler))
            return built[-1]

        try:
            result = run(experiment, spec, prepared, wrap=timed)
        except Exception as exc:  # one failing peer must not hide the others
            message = f"{type(exc).__name__}: {exc}"
            print(f"  {spec.name} failed: {message}", file=stream)
            traceback.print_exc(file=sys.stderr)
            rows.append(_error_row(spec, message))
            continue
        result.metrics.update(_extra_metrics(result, built[0] if built else None, prepared))
        results.append(result)
        rows.append(summary_row(result))
    best = next((r for r in rows if r["scaler"] == "toppra" and r.get("t_complete")), None)
    for r in rows:
        if "error" in r:
            continue
        ratio = None
        if best is not None and r.get("t_complete") is not None:
            ratio = r["t_complete"] / best["t_complete"]
        r["t_complete_over_toppra"] = ratio
    for res, r in zip(results, [r for r in rows if "error" not in r]):
        res.metrics["t_complete_over_toppra"] = r["t_complete_over_toppra"]
    print(format_compare_table(experiment.name, rows), file=stream)
    summary = {
        **experiment_header(experiment),
        "kind": "compare",
        "scalers": list(names),
        "reference": {"t_end": prepared.timelaw.t_end, "x_end": prepared.path.x_end},
        "velocity_leave_tol": VELOCITY_LEAVE_TOL,
        "runs": rows,
    }
    write_json(out_dir / "summary.json", json_safe(summary))
    written = [out_dir / "summary.json"]
    if recording and results:
        from atls.recording import record_experiment

        rrd = out_dir / f"{experiment.name}_compare.rrd"
        record_experiment(rrd, f"{experiment.name}_compare", results, prepared)
        written.append(rrd)
    if figures and results:
        written.append(overlay_figure(out_dir / "compare_overlay.png", results, prepared))
    print("  wrote " + ", ".join(str(p) for p in written), file=stream)
    return summary


# --- the table ---------------------------------------------------------------------------


def format_compare_table(experiment: str, rows: list[dict]) -> str:
    """The table ``atls compare`` prints: one line per scaler."""
    head = ("scaler", "e_max", "t_complete", "delay", "t/t_toppra", "tau sat [s]", "qdot sat [s]",
            "tau excess", "qdot_d excess", "xdot>xdot+ (rel)", "us/cycle")
    lines = []
    for r in rows:
        if "error" in r:
            lines.append((r["name"], "failed: " + r["error"][:60], *[""] * (len(head) - 2)))
            continue
        lines.append((
            r["name"], fmt(r["e_max"], ".4g"), fmt(r["t_complete"], ".3f"), fmt(r.get("delay"), ".3f"),
            fmt(r.get("t_complete_over_toppra"), ".3f"), fmt(r["torque_saturation_s"], ".3f"),
            fmt(r["velocity_saturation_s"], ".3f"), fmt(r.get("torque_excess"), ".3g"),
            fmt(r.get("velocity_ref_excess"), ".3g"), fmt(r.get("velocity_bound_left_worst_rel"), ".3g"),
            fmt(r.get("compute_us_median"), ".1f"),
        ))
    out = [render(f"{experiment}: compare", head, lines, left=1)]
    notes = [f"{r['name']}: precomputed in {r['precompute_s']:.3f} s" for r in rows
             if r.get("precompute_s") is not None]
    if notes:
        out.append("  " + "; ".join(notes) + " (not in us/cycle)")
    return "\n".join(out)


# --- the overlay figure ------------------------------------------------------------------


def overlay_figure(final: Path, results: Sequence, prepared) -> Path:
    """x(t) of every run against r(t); xdot against xdot_max; the tracking error."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from atls.bounds import velocity_bound

    fig = Figure(figsize=(10.5, 10.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    lim = prepared.robot.limits
    lo, hi = lim.qdot_min.tolist(), lim.qdot_max.tolist()
    g = np.zeros((3, prepared.path.n))
    top = 0.0
    first = results[0].log
    axes[0].plot(first.t, first.r, color="k", ls="--", lw=1.4, label="r(t) (nominal)")
    for i, res in enumerate(results):
        log, c = res.log, f"C{i % 10}"
        lw = max(2.6 - 0.3 * i, 0.9)  # earlier runs thicker: coinciding curves stay visible
        axes[0].plot(log.t, log.x, color=c, lw=lw, label=res.spec.name)
        axes[1].plot(log.t, log.xdot, color=c, lw=lw, label=f"ẋ {res.spec.name}")
        vmax = np.empty(log.length)
        for k in range(log.length):
            prepared.path.evaluate(float(log.x[k]), g)
            vmax[k] = velocity_bound(g[1].tolist(), lo, hi)
        axes[1].plot(log.t, vmax, color=c, lw=0.8, ls=":")
        e = np.linalg.norm(log.q_d - log.q, axis=1)
        axes[2].semilogy(log.t, np.maximum(e, 1e-12), color=c, lw=1.0, label=res.spec.name)
        if log.length:
            top = max(top, float(np.nanmax(log.xdot)))
    axes[1].plot([], [], color="0.3", ls=":", lw=0.8, label="ẋ⁺(x) of each (dotted)")
    axes[1].set_ylim(min(0.0, *(float(np.nanmin(r.log.xdot)) for r in results if r.log.length)) - 0.05,
                     1.3 * top + 0.05)
    axes[0].set_ylabel("x, r [path units]")
    axes[1].set_ylabel("ẋ [path units/s]")
    axes[2].set_ylabel("‖q_d − q‖")
    axes[2].set_xlabel("t [s]")
    axes[0].set_title(f"{prepared.experiment.name}: scalers compared", fontsize=11)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)
    fig.subplots_adjust(left=0.08, right=0.78, top=0.95, bottom=0.06, hspace=0.12)
    with atomic_path(final) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return Path(final)


# --- the command -------------------------------------------------------------------------


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                        help=f"experiment TOML file (default {DEFAULT_CONFIG.name})")
    parser.add_argument("--scalers", default=None, metavar="a,b,...",
                        help="comma-separated scalers (default: " + ",".join(DEFAULT_SCALERS) + ")")
    parser.add_argument("--out", default="runs", metavar="DIR",
                        help="output folder (default: runs); files go to DIR/<experiment>/compare/")
    parser.add_argument("--force", action="store_true", help="overwrite an earlier comparison's outputs")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG overlay")
    parser.add_argument("--no-recording", action="store_true", help="skip the Rerun recording")


def command(args) -> int:
    experiment = load_experiment(Path(args.config) if args.config else DEFAULT_CONFIG)
    names = parse_scalers(args.scalers)
    summary = compare_experiment(experiment, names, Path(args.out), args.force,
                                 figures=not args.no_figures, recording=not args.no_recording)
    return 1 if any("error" in r for r in summary["runs"]) else 0


if __name__ == "__main__":  # pragma: no cover
    from atls.cli import main

    sys.exit(main(["compare", *sys.argv[1:]]))
