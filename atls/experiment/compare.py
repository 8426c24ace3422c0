"""Scalers side by side: every scaler on one experiment, through the same controller and plant.

``compare(prepared, names) -> Comparison`` runs each scaler once without noise
(with the experiment's options for it, if a noise-free run without model
mismatch uses it) and measures, besides the run's metrics
(:class:`atls.experiment.metrics.RunMetrics`), the figures of :class:`PeerFigures`: the
compute time of one ``scaler.sample`` call (measured around the call, not inside
the scaler), the offline work done when the scaler is built (``precompute_s``),
where and by how much the velocity bound (15) was left, the delay behind r, the
time the acceleration went beyond the symmetric bound, and the completion time
over TOPP-RA's; the table adds the metrics' interface check (the largest torque rate and reference
jerk over the robot's interface limits, the samples a real controller would reject).  A scaler may
report figures of its own (``figures()``, e.g.
TOPP-RA's optimal duration); they are added to its row.  A scaler that raises
(when built or while running) is an entry with its error; the others still run.

``atls compare`` (:mod:`atls.cli`) prints the table and writes, into
``DIR/<experiment>/compare/``: ``summary.json`` (the schema of ``atls run``, one
run per scaler, named after it), ``<experiment>_compare.rrd`` (every scaler's
run in one recording) and ``compare_overlay.png`` (:mod:`atls.outputs.overlay`).
"""

from __future__ import annotations

import dataclasses
import re
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from atls import scalers
from atls.core.bounds import velocity_bound_along
from atls.core.errors import UsageError
from atls.core.timelaws import TimeLawInverse
from atls.experiment import interrupts
from atls.experiment.metrics import COMPLETION_TOL, INTERFACE_TOL
from atls.experiment.prepare import Prepared
from atls.experiment.run import RunResult, check_samples, failure_text, run, run_warnings
from atls.experiment.spec import RunSpec
from atls.experiment.summary import error_row, summary_row
from atls.experiment.tables import fmt, render

__all__ = ["DEFAULT_SCALERS", "VELOCITY_LEAVE_TOL", "PeerFigures", "Entry", "Comparison", "compare", "timed_run",
           "compare_specs", "own_options", "parse_scalers", "check_scalers", "velocity_bound_left", "lag_figures",
           "asymmetric_use", "format_compare_table", "interface_cells", "INTERFACE_LEGEND", "TimedScaler",
           "warnings_of"]

DEFAULT_SCALERS = ("none", "atls", "atls_lookahead", "symmetric", "dahl_nielsen", "ruckig", "toppra")

VELOCITY_LEAVE_TOL = 0.01
"""The velocity bound counts as left where ``xdot > (1 + VELOCITY_LEAVE_TOL) xdot^+(x)``.

Below that, the excess is the bound's own motion between samples (about
``T xdot |d xdot^+ / dx|``, 1.7e-3 relative on the paper's experiment; see
tests/expected.toml)."""


class TimedScaler:
    """A scaler that times its inner scaler's ``sample`` (``time.perf_counter_ns`` around the call)."""

    def __init__(self, inner: scalers.Scaler) -> None:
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


@dataclass(frozen=True)
class PeerFigures:
    """What ``atls compare`` measures of a run beyond its metrics (units: s, path units)."""

    compute_us_median: float | None
    """Median wall-clock time of one ``sample`` call [us]."""
    compute_us_p99: float | None
    """Its 99th percentile [us]."""
    precompute_s: float | None
    """Offline work when the scaler is built (TOPP-RA, the look-ahead) [s]; ``None`` for online scalers."""
    velocity_bound_left_s: float
    """Time with ``xdot > (1 + VELOCITY_LEAVE_TOL) xdot^+(x)`` on the path [s]."""
    velocity_bound_left_first_t: float | None
    velocity_bound_left_first_x: float | None
    velocity_bound_left_worst_excess: float
    """Largest ``xdot - xdot^+(x)`` [path units/s]."""
    velocity_bound_left_worst_rel: float
    """The same relative to the bound there."""
    velocity_bound_left_worst_t: float | None
    velocity_bound_left_worst_x: float | None
    lag_max: float | None
    """Largest delay behind r while r runs, ``t - r^{-1}(x)`` [s]."""
    lag_at_r_end: float | None
    """The delay when r reaches its end [s]."""
    beyond_symmetric_bound_s: float
    """Time with ``|xddot| > min(|U^-|, U^+)``: what an asymmetric design uses [s]."""
    t_complete_over_toppra: float | None = None
    """Completion time over TOPP-RA's (the offline optimum), where both completed."""
    own: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The scaler's own figures (``figures()``)."""

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        own = d.pop("own")
        return {**d, **own}


def velocity_bound_left(log, path, limits, tol: float = VELOCITY_LEAVE_TOL) -> dict[str, Any]:
    """Where and by how much ``xdot_k`` exceeded ``xdot^+(x_k)`` (15), for any scaler.

    The bound is recomputed from the path and the joint-velocity ``limits`` at each
    logged ``x_k`` (it exists for scalers that compute no bounds too).  Only samples on
    the path (``x_k <= x_end``) count; overshooting the end is the metric ``x_overshoot``.
    """
    n = log.length
    x, xdot, t = log.x, log.xdot, log.t
    vmax = velocity_bound_along(path, limits, x)
    on_path = x <= path.x_end + COMPLETION_TOL
    with np.errstate(invalid="ignore", divide="ignore"):
        excess = np.where(on_path & np.isfinite(vmax), xdot - vmax, -np.inf)
        rel = np.where(vmax > 0, excess / vmax, np.where(excess > 0, np.inf, -np.inf))
    left = rel > tol
    out: dict[str, Any] = {"velocity_bound_left_s": float(np.count_nonzero(left) * log.T),
                           "velocity_bound_left_first_t": None, "velocity_bound_left_first_x": None,
                           "velocity_bound_left_worst_excess": 0.0, "velocity_bound_left_worst_rel": 0.0,
                           "velocity_bound_left_worst_t": None, "velocity_bound_left_worst_x": None}
    if left.any():
        k0 = int(np.argmax(left))
        out["velocity_bound_left_first_t"], out["velocity_bound_left_first_x"] = float(t[k0]), float(x[k0])
    if n and np.max(excess) > 0:
        kw = int(np.argmax(excess))
        out.update(velocity_bound_left_worst_excess=float(excess[kw]), velocity_bound_left_worst_rel=float(rel[kw]),
                   velocity_bound_left_worst_t=float(t[kw]), velocity_bound_left_worst_x=float(x[kw]))
    return out


def lag_figures(log, timelaw) -> dict[str, Any]:
    """The delay of the path motion behind the nominal time-law, ``lag_k = t_k - r^{-1}(x_k)``:
    ``lag_max`` while r runs, ``lag_at_r_end`` when r reaches its end (a negative lag: ahead of r)."""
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


def asymmetric_use(log) -> dict[str, Any]:
    """``beyond_symmetric_bound_s``: time in which ``|xddot|`` exceeded the symmetric
    bound ``min(|U^-|, U^+)`` (where ``U^- < 0 < U^+``)."""
    u_min, u_max, u = log.u_min, log.u_max, log.xddot
    with np.errstate(invalid="ignore"):
        ok = (u_min < 0) & (u_max > 0)
        beyond = ok & (np.abs(u) > np.minimum(-u_min, u_max) * (1 + 1e-9))
    return {"beyond_symmetric_bound_s": float(np.count_nonzero(beyond) * log.T)}


def peer_figures(result: RunResult, timed: TimedScaler, prepared: Prepared) -> PeerFigures:
    median, p99 = timed.stats_us()
    inner = timed.inner
    own = inner.figures() if callable(getattr(inner, "figures", None)) else {}
    return PeerFigures(
        compute_us_median=median, compute_us_p99=p99, precompute_s=getattr(inner, "precompute_s", None),
        **velocity_bound_left(result.log, prepared.path, prepared.robot.limits),
        **lag_figures(result.log, prepared.timelaw), **asymmetric_use(result.log), own=dict(own),
    )


@dataclass
class Entry:
    """One scaler of a comparison: its run and figures, or the error that stopped it."""

    spec: RunSpec
    result: RunResult | None = None
    figures: PeerFigures | None = None
    error: str | None = None

    def row(self) -> dict[str, Any]:
        """Its row of summary.json."""
        if self.result is None:
            return error_row(self.spec, self.error or "failed")
        return summary_row(self.result, self.figures.as_dict() if self.figures else None)


@dataclass
class Comparison:
    """Scalers compared on one experiment: the Prepared they ran on and one entry per scaler, in
    order (its RunResult, or why it failed)."""

    prepared: Prepared
    entries: list[Entry]

    @property
    def results(self) -> list[RunResult]:
        """The results of the scalers that finished, in order."""
        return [e.result for e in self.entries if e.result is not None]

    @property
    def failed(self) -> list[Entry]:
        """The entries of the scalers that did not finish."""
        return [e for e in self.entries if e.result is None]

    def rows(self) -> list[dict[str, Any]]:
        """One dict per scaler: its name, metrics (SI units) and cost, as ``atls compare`` tabulates."""
        return [e.row() for e in self.entries]

    def frame(self):
        """The rows as a pandas DataFrame indexed by the run's name."""
        import pandas as pd  # deferred: pandas is heavy to import and only some calls need it

        return pd.DataFrame(self.rows()).set_index("name")


def run_name(scaler: str) -> str:
    """A run named after its scaler (a ``module:attribute`` reference made a portable name)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", scaler).lstrip("._-") or "scaler"


def own_options(experiment, name: str) -> dict | None:
    """The options the experiment gives scaler ``name`` in its first noise-free run on the true
    model, or ``None`` where it has no such run."""
    for r in experiment.runs:
        if r.scaler == name and r.noise is None and r.mass_scale == 1.0 and r.friction_scale == 1.0:
            return dict(r.options)
    return None


def compare_specs(experiment, names: Sequence[str]) -> list[RunSpec]:
    """One noise-free run per scaler, named after it, with the experiment's options for it if any."""
    return [RunSpec(run_name(name), name, scalers.effective(name, own_options(experiment, name) or {}))
            for name in names]


def parse_scalers(text: str | None, command: str = "atls compare", option: str = "--scalers") -> list[str]:
    """``--scalers a,b,...`` of ``command`` checked (every name resolves, none twice); default: the
    built-in peers."""
    if text is None:
        return [n for n in DEFAULT_SCALERS if scalers.REGISTRY.known(n)]
    return check_scalers([n.strip() for n in text.split(",") if n.strip()], command, option)


def check_scalers(names: Sequence[str], command: str, option: str) -> list[str]:
    """``names`` checked: at least one, each resolves, none twice (a :class:`UsageError` naming
    ``command`` and ``option`` otherwise)."""
    names = list(names)
    if not names:
        raise UsageError(command, option, "give at least one scaler name, e.g. atls,ruckig")
    for n in names:
        try:
            scalers.REGISTRY.resolve(n)
        except scalers.UnknownName as exc:
            raise UsageError(command, option, str(exc)) from None
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise UsageError(command, option, f"scaler {dup[0]!r} is given more than once")
    return names


def timed_run(prepared: Prepared, spec: RunSpec) -> tuple[RunResult, TimedScaler]:
    """One run with its scaler timed: the result and the :class:`TimedScaler` that wrapped it."""
    timed: list[TimedScaler] = []

    def wrap(scaler):
        timed.append(TimedScaler(scaler))
        return timed[-1]

    result = run(prepared, spec, wrap=wrap)
    return result, timed[0]


def _one(prepared: Prepared, spec: RunSpec) -> Entry:
    try:
        result, timed = timed_run(prepared, spec)
        check_samples(result, timed)
    except Exception as exc:  # one failing peer must not hide the others (a scaler's SystemExit included)
        interrupts.check()  # an interrupt the scaler turned into another exception still stops it all
        if scalers.failure_of(exc) is None:  # a scaler's failure says where it raised: no traceback
            traceback.print_exc(file=sys.stderr)
        return Entry(spec, error=failure_text(exc))
    return Entry(spec, result, peer_figures(result, timed, prepared))


def compare(prepared: Prepared, names: Sequence[str] = DEFAULT_SCALERS, *,
            progress: Callable[[RunSpec], None] | None = None) -> Comparison:
    """Run each scaler of ``names`` on ``prepared`` (see the module text); writes nothing."""
    specs = compare_specs(prepared.experiment, names)
    prepared = prepared.variant(prepared.experiment.replace(runs=tuple(specs)))
    entries = []
    for spec in specs:
        if progress is not None:
            progress(spec)
        entries.append(_one(prepared, spec))
    best = next((e for e in entries if e.spec.scaler == "toppra" and e.result and e.result.metrics.t_complete), None)
    for e in entries:
        if e.figures is not None and best is not None and e.result.metrics.t_complete is not None:
            ratio = e.result.metrics.t_complete / best.result.metrics.t_complete
            e.figures = dataclasses.replace(e.figures, t_complete_over_toppra=ratio)
    return Comparison(prepared, entries)


def warnings_of(comparison: "Comparison") -> list:
    """What ``atls compare`` warns of after its runs (:func:`atls.experiment.run.run_warnings`), each scaler's
    speed judged on the median of all its timed ``sample`` calls."""
    return [w for e in comparison.entries if e.result is not None
            for w in run_warnings(e.result, comparison.prepared,
                                  e.figures.compute_us_median if e.figures is not None else None)]


def interface_cells(row: dict) -> tuple[str, str, str]:
    """The interface check of a row as cells: the torque-rate and jerk ratios to their limits and the
    samples rejected (``-`` where the robot declares none of the limits)."""
    declared = any(row.get(k) is not None for k in ("tau_rate_max_ratio", "jerk_max_ratio", "accel_max_ratio"))
    return (fmt(row.get("tau_rate_max_ratio"), ".3g"), fmt(row.get("jerk_max_ratio"), ".3g"),
            fmt(row.get("interface_rejected"), ".0f") if declared else "-")


INTERFACE_LEGEND = ("tau rate/lim, jerk/lim: largest rate of the applied torque (gravity included) and of the "
                    "reference acceleration over the robot's interface limit (-: none declared); rejected: samples "
                    "a real controller would reject (a torque rate, jerk or acceleration beyond its limit by more "
                    f"than {INTERFACE_TOL:.0%})")


def format_compare_table(experiment: str, rows: list[dict], units=None) -> str:
    """The table ``atls compare`` prints: one line per scaler, in the robot's ``units`` (atls.experiment.units)."""
    q, qdot, tau = (units.q, units.qdot, units.tau) if units is not None else ("q", "q/s", "tau")
    head = ("scaler", f"e_max [{q}]", "t_complete [s]", "delay [s]", "t/t_toppra", "tau sat [s]",
            "qdot sat [s]", f"tau excess [{tau}]", f"qdot_d excess [{qdot}]", "xdot>xdot+ (rel)", "tau rate/lim",
            "jerk/lim", "rejected", "us/cycle")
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
            *interface_cells(r), fmt(r.get("compute_us_median"), ".1f"),
        ))
    out = [render(f"{experiment}: compare", head, lines, left=1),
           "  tau excess / qdot_d excess: largest excess of the unsaturated torque command (8) over (6) / of "
           "the reference joint velocity over (7); xdot>xdot+: largest excess of xdot over xdot+(x), relative; "
           "us/cycle: median time of one sample() call", "  " + INTERFACE_LEGEND]
    notes = [f"{r['name']}: precomputed in {r['precompute_s']:.3f} s" for r in rows
             if r.get("precompute_s") is not None]
    if notes:
        out.append("  " + "; ".join(notes) + " (not in us/cycle)")
    return "\n".join(out)
