"""Figures of merit of one run, from its log: e_max, completion time, saturations, bound checks,
and the interface check: what a real arm's controller would reject.

Units: joint quantities are in the robot's joint units (m for slides, rad for
hinges; N or N m for torques), path quantities in path units (rad for the
paper's ellipse), times in s.

The interface check (:func:`interface_figures`) compares each sample's sent torque rate
``(tau_k - tau_{k-1}) / T`` (the applied torque, gravity included: stricter than Franka's own
check, whose commanded torque leaves gravity out), reference joint jerk
``(qddot_d,k - qddot_d,k-1) / T`` (both from the second sample on) and reference joint acceleration
``qddot_d,k`` with the robot's interface limits (:meth:`atls.core.dynamics.Limits.interface`),
where it declares them: a sample is rejected where some joint is beyond its limit times
``1 + INTERFACE_TOL``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from atls.core.dynamics import Limits
from atls.sim.log import VECTORS, Log

__all__ = ["RunMetrics", "compute_metrics", "interface_figures", "COMPLETION_TOL", "TORQUE_TOL", "INTERFACE_TOL"]

COMPLETION_TOL = 1e-6
"""x counts as at the end of the path within this distance (path units)."""

TORQUE_TOL = 1e-9
"""Relative tolerance on a torque bound: a command at the bound to rounding is not beyond it."""

INTERFACE_TOL = 0.01
"""A sample counts as rejected by a real controller where a rate or acceleration exceeds its
interface limit by more than 1 % of it: the published limits are rounded (libfranka checks its
own less ``kLimitEps`` = 1e-3, under 0.014 % of any of them) and the finite difference over one
sample is an estimate of what the controller differentiates."""


@dataclass(frozen=True)
class RunMetrics:
    """The figures of one run (:func:`atls.api.run` gives them as ``result.metrics``), each field
    documented with its unit below.

    Units are SI: joint units are rad for a hinge and m for a slide, torques N m (or N), times s;
    path units are those of the path coordinate x (rad for the paper's ellipse, 1 for a spline
    on ``[0, 1]``).  The error figures (``e_max``, ``e_max_measured``) are norms over the joints;
    the ``*_s`` figures are durations [s] summed over the samples where the condition held.  A
    figure is ``None`` where it does not exist (``t_complete`` and ``delay`` of a path never
    completed, ``first_infeasible_t`` when the bounds never crossed).  ``as_dict()`` is what
    ``summary.json`` holds for the run.
    """

    e_max: float
    """``max_k ||q_d - q||`` with the true q [joint units]."""
    e_max_measured: float
    """The same against the measured q (noise included) [joint units]."""
    t_complete: float | None
    """First sample time with ``x >= x_end - COMPLETION_TOL`` [s]."""
    delay: float | None
    """``t_complete`` minus the time at which r reaches its end [s]."""
    torque_saturation_s: float
    """Time in which some unsaturated command (8) was beyond its bound (6) [s]."""
    velocity_saturation_s: float
    """Physics time in which some joint velocity was clipped (7) [s]."""
    torque_excess: float
    """Largest excess of the unsaturated command (8) over its bound [N or N m]."""
    velocity_ref_excess: float
    """Largest excess of ``qdot_d = Gamma' xdot`` over its bound (7) [joint units/s]."""
    accel_bound_violation: float
    """Largest ``xddot - U^+`` or ``U^- - xddot`` where ``U^- <= U^+`` [path units/s^2]."""
    velocity_bound_excess: float
    """Largest ``xdot_k - xdot^+(x_k)`` (the bound moves with x between samples) [path units/s]."""
    velocity_bound_excess_rel: float
    """The same relative to the bound."""
    infeasible_s: float
    """Time with ``U^+ < U^-`` (no feasible acceleration) [s]."""
    first_infeasible_t: float | None
    """When that first happened [s]."""
    longest_infeasible_s: float
    """Its longest stretch [s]."""
    infeasible_fallback: str | None
    """The filter's answer there (``"midpoint"``), ``None`` when it never happened."""
    zero_excluded_s: float
    """Time whose feasible range excludes zero acceleration (gravity, friction) [s]."""
    velocity_bound_inf_s: float
    """Time with ``xdot^+ = inf`` (every ``Gamma'_i = 0``) [s]."""
    x_overshoot: float
    """How far x went past ``x_end`` [path units]."""
    xdot_min: float
    """The lowest path velocity [path units/s]."""
    reverse_s: float
    """Time with the path run backwards (``xdot < 0``) [s]."""
    applied_torque_excess: float
    """Largest excess of the applied torque over (6) (0 with torque saturation on) [N or N m]."""
    finite: bool
    """Every logged signal finite."""
    samples: int
    """Control samples logged."""
    dropouts: int = 0
    """Measurements replaced by the last finite one (NaN or inf from the sensor)."""
    torque_held_samples: int = 0
    """Samples whose non-finite torque command was replaced by the previous torque."""
    velocity_clip_max: float = 0.0
    """Largest amount a joint velocity was clipped by (7) [joint units/s]."""
    tau_rate_peak: float = 0.0
    """Largest ``|tau_k - tau_{k-1}| / T`` of the applied torque over joints and samples [N m/s, or N/s]."""
    jerk_peak: float = 0.0
    """Largest ``|qddot_d,k - qddot_d,k-1| / T`` of the reference [joint units/s^3]."""
    tau_rate_max_ratio: float | None = None
    """Largest torque rate over its interface limit ``tau_rate_max`` (over joints and samples) [1];
    ``None`` where the robot declares no such limit."""
    tau_rate_rejected: int = 0
    """Samples with some joint's torque rate beyond ``(1 + INTERFACE_TOL) tau_rate_max``."""
    jerk_max_ratio: float | None = None
    """Largest reference jerk over its interface limit ``qdddot_max`` [1]; ``None``: not declared."""
    jerk_rejected: int = 0
    """Samples with some joint's reference jerk beyond ``(1 + INTERFACE_TOL) qdddot_max``."""
    accel_max_ratio: float | None = None
    """Largest ``|qddot_d|`` over its interface limit ``qddot_max`` [1]; ``None``: not declared."""
    accel_rejected: int = 0
    """Samples with some joint's ``|qddot_d|`` beyond ``(1 + INTERFACE_TOL) qddot_max``."""
    interface_rejected: int = 0
    """Samples a real controller would reject: any of the three beyond its limit (each sample once)."""

    def as_dict(self) -> dict:
        """The figures by field name (what ``summary.json`` holds)."""
        return dataclasses.asdict(self)

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        """The names of the figures, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))


def _max_or_zero(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(max(a.max(), 0.0)) if a.size else 0.0


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest stretch of consecutive True values."""
    if not flags.any():
        return 0
    padded = np.concatenate(([0], flags.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[0::2]))


def _rates(a: np.ndarray, T: float) -> np.ndarray:
    """``(a_k - a_{k-1}) / T`` for k >= 1, with a zero row for k = 0 (no difference there)."""
    out = np.zeros_like(a)
    if len(a) > 1:
        out[1:] = np.diff(a, axis=0) / T
    return out


def _against(values: np.ndarray, limit: np.ndarray | None) -> tuple[float | None, np.ndarray]:
    """The largest ``|value| / limit`` over joints and samples (``None`` without a limit) and, per
    sample, whether some joint is beyond ``(1 + INTERFACE_TOL) limit``; NaN counts as neither."""
    if limit is None:
        return None, np.zeros(len(values), dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.abs(values) / np.asarray(limit, dtype=float)
    rejected = (ratio > 1.0 + INTERFACE_TOL).any(axis=1) if ratio.size else np.zeros(len(values), dtype=bool)
    return _max_or_zero(ratio), rejected


def interface_figures(log: Log, limits: Limits) -> dict:
    """The interface check of :class:`RunMetrics` (see the module text): peaks, ratios and rejected
    samples of the torque rate, the reference jerk and the reference acceleration."""
    tau_rate, jerk = _rates(log.tau, log.T), _rates(log.qddot_d, log.T)
    figures: dict = {"tau_rate_peak": _max_or_zero(np.abs(tau_rate)), "jerk_peak": _max_or_zero(np.abs(jerk))}
    any_rejected = np.zeros(log.length, dtype=bool)
    for name, values, limit in (("tau_rate", tau_rate, limits.tau_rate_max), ("jerk", jerk, limits.qdddot_max),
                                ("accel", log.qddot_d, limits.qddot_max)):
        ratio, rejected = _against(values, limit)
        figures[f"{name}_max_ratio"], figures[f"{name}_rejected"] = ratio, int(np.count_nonzero(rejected))
        any_rejected |= rejected
    figures["interface_rejected"] = int(np.count_nonzero(any_rejected))
    return figures


def _bound_figures(log: Log) -> dict:
    """Acceleration and velocity bound checks, and the degenerate ranges met."""
    T = log.T
    u_min, u_max, v_max = log.u_min, log.u_max, log.v_max
    with np.errstate(invalid="ignore", divide="ignore"):
        feasible = u_min <= u_max
        acc_viol = np.where(feasible, np.maximum(log.xddot - u_max, u_min - log.xddot), np.nan)
        vel_excess = log.xdot - v_max
        rel_excess = np.where(v_max > 0, vel_excess / v_max, np.nan)
        zero_excluded = feasible & ((u_max <= 0) | (u_min >= 0))
    infeasible = log.infeasible
    return {
        "accel_bound_violation": _max_or_zero(acc_viol),
        "velocity_bound_excess": _max_or_zero(vel_excess),
        "velocity_bound_excess_rel": _max_or_zero(rel_excess),
        "infeasible_s": float(np.count_nonzero(infeasible) * T),
        "first_infeasible_t": float(log.t[np.argmax(infeasible)]) if infeasible.any() else None,
        "longest_infeasible_s": float(_longest_run(infeasible) * T),
        "infeasible_fallback": "midpoint" if infeasible.any() else None,
        "zero_excluded_s": float(np.count_nonzero(zero_excluded) * T),
        "velocity_bound_inf_s": float(np.count_nonzero(np.isposinf(v_max)) * T),
    }


def compute_metrics(log: Log, limits: Limits, x_end: float, r_t_end: float, *, dropouts: int = 0,
                    torque_held_samples: int = 0, velocity_clip_max: float = 0.0) -> RunMetrics:
    """The figures of :class:`RunMetrics` from a run's log (see each field for its definition)."""
    T = log.T
    e = np.linalg.norm(log.q_d - log.q, axis=1)
    e_meas = np.linalg.norm(log.q_d - log.q_meas, axis=1)
    done = np.nonzero(log.x >= x_end - COMPLETION_TOL)[0]
    t_complete = float(log.t[done[0]]) if done.size else None
    tau_cmd, qdot_d = log.tau_cmd, log.qdot_d
    over = np.maximum(tau_cmd - limits.tau_max, limits.tau_min - tau_cmd)
    beyond = over > TORQUE_TOL * np.maximum(limits.tau_max, -limits.tau_min)
    v_over = np.maximum(qdot_d - limits.qdot_max, limits.qdot_min - qdot_d)
    applied_over = np.maximum(log.tau - limits.tau_max, limits.tau_min - log.tau)
    n = log.length
    return RunMetrics(
        e_max=float(e.max()) if n else 0.0,
        e_max_measured=float(e_meas.max()) if n else 0.0,
        t_complete=t_complete,
        delay=None if t_complete is None else t_complete - r_t_end,
        torque_saturation_s=float(np.count_nonzero(beyond.any(axis=1)) * T),
        velocity_saturation_s=float(np.sum(log.vel_clipped) * log.h),
        torque_excess=_max_or_zero(over),
        velocity_ref_excess=_max_or_zero(v_over),
        x_overshoot=float(max(np.max(log.x) - x_end, 0.0)) if n else 0.0,
        xdot_min=float(np.min(log.xdot)) if n else 0.0,
        reverse_s=float(np.count_nonzero(log.xdot < -COMPLETION_TOL) * T),
        applied_torque_excess=_max_or_zero(applied_over),
        finite=bool(np.all(np.isfinite(log.signals()[:, :6]))
                    and all(np.all(np.isfinite(getattr(log, name))) for name in VECTORS)),
        samples=int(n),
        dropouts=dropouts,
        torque_held_samples=torque_held_samples,
        velocity_clip_max=velocity_clip_max,
        **_bound_figures(log),
        **interface_figures(log, limits),
    )
