"""The leaderboard: per experiment and scaler the figures of the table's runs, judged and ranked.

``build_leaderboard(plan, rows, infos)`` reads only the suite's table rows (one per
run) and what is known of each experiment (:class:`ExperimentInfo`: units, the path's
size, the reproduction check of the figures' re-runs).  Each entry holds the
noise-free run's figures, e_max over the noisy seeds (median and worst, against the
true and the measured q), the verdict and rank of :mod:`atls.bench.rules`, and the
failures in words (:mod:`atls.bench.failures`).  :class:`Leaderboard` gives them as
a pandas DataFrame (:meth:`Leaderboard.frame`), the suite's ranking
(:meth:`Leaderboard.ranking_frame`) and the JSON document ``leaderboard.json``.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

from atls.bench import rules
from atls.bench.failures import explain
from atls.experiment.summary import json_safe
from atls.sweep.worker import JOB_KEY

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["ExperimentInfo", "Leaderboard", "build_leaderboard", "COLUMNS", "best_values", "best_pool", "contends"]


@dataclass
class ExperimentInfo:
    """What the leaderboard and the report know of one experiment besides its rows."""

    name: str
    description: str
    config: str
    config_hash: str
    units: dict[str, str]
    """``q``, ``qdot``, ``tau``, ``x``: the robot's joint units and the path parameter's."""
    path_size: float
    noise: str | None
    """The noisy runs' noise, in words (``None``: the experiment has none)."""
    duration: float
    r_t_end: float
    rrd: str | None = None
    reproduced: bool | None = None
    """Whether the figures' re-runs gave the table's figures exactly (``None``: not re-run)."""
    mismatches: list[str] = field(default_factory=list)
    interface_source: str | None = None
    """Where the robot's interface limits come from (``None``: it declares none)."""

    @property
    def threshold(self) -> float:
        """e_max above which the path counts as lost (:data:`atls.bench.rules.PATH_LOST_FRACTION`)."""
        return rules.PATH_LOST_FRACTION * self.path_size

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "config": self.config,
                "config_hash": self.config_hash, "units": dict(self.units), "path_size": self.path_size,
                "path_lost_threshold": self.threshold, "noise": self.noise, "duration": self.duration,
                "r_t_end": self.r_t_end, "recording": self.rrd, "reproduced": self.reproduced,
                "mismatches": list(self.mismatches), "interface_source": self.interface_source}


COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("e_max", "q", "e_max of the noise-free run, against the true q"),
    ("e_max_median", "q", "median e_max over the noisy seeds (true q; none where the experiment has no noise)"),
    ("e_max_worst", "q", "worst e_max over the noisy seeds (true q)"),
    ("e_max_measured_median", "q", "median e_max over the noisy seeds against the measured q"),
    ("e_max_measured_worst", "q", "worst e_max over the noisy seeds against the measured q"),
    ("t_complete", "s", "completion time of the noise-free run"),
    ("t_over_toppra", "1", "completion time over TOPP-RA's"),
    ("delay", "s", "completion time minus the end of r"),
    ("torque_saturation_s", "s", "time with the torque command (8) beyond its bound (6)"),
    ("velocity_saturation_s", "s", "time with a joint velocity clipped by (7)"),
    ("torque_excess", "tau", "largest excess of the torque command (8) over its bound"),
    ("torque_excess_rel", "1", "the same relative to the bound"),
    ("velocity_ref_excess", "qdot", "largest excess of the reference joint velocity over (7)"),
    ("velocity_bound_left_worst_rel", "1", "largest excess of xdot over xdot+(x), relative"),
    ("tau_rate_max_ratio", "1", "largest rate of the applied torque over the robot's interface limit"),
    ("jerk_max_ratio", "1", "largest reference joint jerk over the robot's interface limit"),
    ("interface_rejected", "", "samples a real controller would reject (torque rate, jerk or acceleration "
                               "beyond its interface limit)"),
    ("compute_us_median", "us", "median compute time of one sample() call"),
    ("failed_runs", "", "runs of this scaler that failed (noise-free and noisy)"),
)
"""The leaderboard's figures: name, unit (``q``/``qdot``/``tau``: the robot's joint units), meaning;
smaller is better for each."""

_NOMINAL = ("e_max", "e_max_measured", "t_complete", "delay", "torque_saturation_s", "velocity_saturation_s",
            "torque_excess", "torque_excess_rel", "velocity_ref_excess", "velocity_bound_left_s",
            "velocity_bound_left_worst_rel", "compute_us_median", "compute_us_p99", "precompute_s", "torque_cross_s",
            "infeasible_s", "lag_at_r_end", "tau_rate_peak", "jerk_peak", "tau_rate_max_ratio", "tau_rate_rejected",
            "jerk_max_ratio", "jerk_rejected", "accel_max_ratio", "accel_rejected", "interface_rejected")


def _over_seeds(values: list[float]) -> tuple[float | None, float | None]:
    return (statistics.median(values), max(values)) if values else (None, None)


def _entry(experiment: str, scaler: str, nominal: dict | None, noisy: list[dict],
           info: ExperimentInfo) -> dict[str, Any]:
    e: dict[str, Any] = {"experiment": experiment, "scaler": scaler}
    e.update({k: rules.num(nominal.get(k)) if nominal else None for k in _NOMINAL})
    ok = [r for r in noisy if r.get("status") == "ok"]
    for k in ("e_max", "e_max_measured"):  # no noise in the experiment: no figures over seeds
        vals = [v for v in (rules.num(r.get(k)) for r in ok) if v is not None]
        e[f"{k}_median"], e[f"{k}_worst"] = _over_seeds(vals)
    e["runs"] = (1 if nominal else 0) + len(noisy)
    e["noisy_runs"] = len(noisy)
    e["failed_runs"] = sum(1 for r in [nominal, *noisy] if r is not None and r.get("status") != "ok")
    e.update(rules.judge(nominal, info.threshold))
    e["failures"] = explain(e, nominal, noisy, info)
    e.update(q_unit=info.units["q"], qdot_unit=info.units["qdot"], tau_unit=info.units["tau"],
             path_lost_threshold=info.threshold)
    return e


def _rank_experiment(entries: list[dict[str, Any]]) -> None:
    """Set ``t_over_toppra`` and ``rank`` of one experiment's entries."""
    ref = next((e for e in entries if e["scaler"] == "toppra" and e["tier"] < rules.FAILED and e["t_complete"]), None)
    for e in entries:
        t = e["t_complete"]
        e["t_over_toppra"] = t / ref["t_complete"] if ref is not None and t is not None else None
    for e, rank in zip(entries, rules.competition_ranks([rules.rank_key(e) for e in entries])):
        e["rank"] = rank


def best_pool(entries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The entries of one experiment whose values compete for the best: those that held the path
    (all that ran, where none did)."""
    return [e for e in entries if e["tier"] < rules.LOST] or [e for e in entries if e["tier"] < rules.FAILED]


def contends(entry: dict[str, Any], name: str) -> bool:
    """Whether ``entry``'s value of column ``name`` competes: TOPP-RA's own ratio to itself does not."""
    return not (name == "t_over_toppra" and entry["scaler"] == "toppra")


def best_values(entries: Sequence[dict[str, Any]]) -> dict[str, float]:
    """The best (smallest) value of each of :data:`COLUMNS` among the :func:`best_pool` of ``entries``
    (one experiment's), where it :func:`contends`."""
    best = {}
    held = best_pool(entries)
    for name, _, _ in COLUMNS:
        vals = [rules.num(e.get(name)) for e in held if contends(e, name)]
        vals = [v for v in vals if v is not None]
        if vals:
            best[name] = min(vals)
    return best


@dataclass
class Leaderboard:
    """The benchmark's result: entries per (experiment, scaler), the suite's ranking, the rule."""

    suite: str
    description: str
    scalers: list[str]
    experiments: list[ExperimentInfo]
    entries: list[dict[str, Any]]
    ranking: list[dict[str, Any]]
    header: dict[str, Any] = field(default_factory=dict)
    out_dir: Path | None = None
    files: list[Path] = field(default_factory=list)

    @property
    def failed_runs(self) -> int:
        return sum(e["failed_runs"] for e in self.entries)

    def experiment(self, name: str) -> list[dict[str, Any]]:
        """The entries of experiment ``name``, by rank."""
        return sorted((e for e in self.entries if e["experiment"] == name), key=lambda e: (e["rank"],
                      self.scalers.index(e["scaler"])))

    def frame(self) -> "pd.DataFrame":
        """The entries as a pandas DataFrame, one row per (experiment, scaler), by experiment and rank."""
        import pandas as pd  # deferred: pandas is heavy to import and only some calls need it

        return pd.DataFrame(self.rows())

    def rows(self) -> list[dict[str, Any]]:
        """The entries as flat rows (one per experiment and scaler, by experiment and rank; the
        failures joined by "; "): the rows of :meth:`frame` and of ``leaderboard.parquet``."""
        return [dict(e, failures="; ".join(e["failures"])) for x in self.experiments for e in self.experiment(x.name)]

    def ranking_frame(self) -> "pd.DataFrame":
        """The suite's ranking as a pandas DataFrame (rank, scaler, mean rank, clean, rank per experiment)."""
        import pandas as pd  # deferred: pandas is heavy to import and only some calls need it

        return pd.DataFrame([{"rank": r["rank"], "scaler": r["scaler"], "mean_rank": r["mean_rank"],
                              "clean": r["clean"], **{f"rank_{x}": v for x, v in r["ranks"].items()}}
                             for r in self.ranking])

    def as_json(self) -> dict[str, Any]:
        """The document ``leaderboard.json``."""
        return json_safe({
            **self.header, "suite": self.suite, "description": self.description, "scalers": self.scalers,
            "rule": rules.RULE, "path_lost": rules.PATH_LOST_RULE,
            "interface": rules.INTERFACE_RULE,
            "tolerances": {"torque_cross_rel": rules.TORQUE_CROSS_TOL, "velocity_leave_rel": rules.VELOCITY_LEAVE_TOL,
                           "interface_rel": rules.INTERFACE_TOL, "path_lost_fraction": rules.PATH_LOST_FRACTION},
            "columns": [{"name": n, "unit": u, "meaning": m} for n, u, m in COLUMNS],
            "ranking": self.ranking,
            "experiments": [{**x.as_dict(), "entries": self.experiment(x.name)} for x in self.experiments],
        })


def build_leaderboard(plan, rows: dict[str, dict], infos: dict[str, ExperimentInfo],
                      header: dict[str, Any] | None = None) -> Leaderboard:
    """The leaderboard of ``plan``'s points from the table ``rows`` (by run id)."""
    suite = plan.suite
    entries = []
    for x in suite.experiments:
        mine = [rows.get(p["run_id"]) for p in plan.points if p[JOB_KEY] == x.name]
        mine = [r for r in mine if r is not None]
        exp_entries = []
        for s in suite.scalers:
            nominal = next((r for r in mine if r["scaler"] == s and r["seed"] is None), None)
            noisy = [r for r in mine if r["scaler"] == s and r["seed"] is not None]
            exp_entries.append(_entry(x.name, s, nominal, noisy, infos[x.name]))
        _rank_experiment(exp_entries)
        entries += exp_entries
    names = [x.name for x in suite.experiments]
    ranking = rules.rank_suite(entries, list(suite.scalers), names)
    return Leaderboard(suite.name, suite.description, list(suite.scalers), [infos[n] for n in names], entries,
                       ranking, dict(header or {}))
