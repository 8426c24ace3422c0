"""Figures of merit of one run, from its log: e_max, completion time, saturations, bound checks."""

from __future__ import annotations

import numpy as np

from atls.log import Log
from atls.robots import Limits

__all__ = ["compute_metrics", "COMPLETION_TOL"]

COMPLETION_TOL = 1e-6
"""x counts as at the end of the path within this distance (path units)."""

TORQUE_TOL = 1e-9
"""Relative tolerance on a torque bound: a command at the bound to rounding is not beyond it."""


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


def compute_metrics(log: Log, limits: Limits, x_end: float, r_t_end: float) -> dict:
    """All figures as plain floats (JSON-ready); ``None`` where a figure does not exist.

    * ``e_max``: ``max_k ||q_d - q||`` with the true q; ``e_max_measured`` with the measured q.
    * ``t_complete``: first sample time with ``x >= x_end - COMPLETION_TOL``.
    * ``delay``: ``t_complete`` minus the time at which r reaches the end.
    * ``torque_saturation_s``: time in which some unsaturated command (8) left its bound (6).
    * ``velocity_saturation_s``: physics time in which some joint velocity was clipped (7).
    * ``torque_excess``: largest excess of the unsaturated command over its bound.
    * ``velocity_ref_excess``: largest excess of ``qdot_d = Gamma' xdot`` over its bound.
    * ``accel_bound_violation``: largest ``xddot - U^+`` or ``U^- - xddot`` where ``U^- <= U^+``.
    * ``velocity_bound_excess``: largest ``xdot_k - xdot^+(x_k)`` (the bound moves with x).
    * ``infeasible_s``, ``first_infeasible_t``, ``longest_infeasible_s``: samples with
      ``U^+ < U^-`` (no feasible acceleration), and ``infeasible_fallback``, the
      filter's answer there (the midpoint of the two bounds).
    * ``zero_excluded_s``: samples whose (feasible) range excludes zero acceleration
      (``U^+ <= 0`` or ``U^- >= 0``: gravity or friction the arm must be accelerated against).
    * ``velocity_bound_inf_s``: samples with ``xdot^+ = inf`` (every ``Gamma'_i = 0``).
    * ``x_overshoot``: how far x went past ``x_end``; ``xdot_min`` and ``reverse_s``: the
      lowest path velocity and the time with the path run backwards (``xdot < 0``: where
      an acceleration range excluding zero forces it, the acceleration bound wins).
    """
    T = log.T
    t = log.t
    q, q_d, q_meas = log.q, log.q_d, log.q_meas
    e = np.linalg.norm(q_d - q, axis=1)
    e_meas = np.linalg.norm(q_d - q_meas, axis=1)
    done = np.nonzero(log.x >= x_end - COMPLETION_TOL)[0]
    t_complete = float(t[done[0]]) if done.size else None
    tau_cmd, qdot_d = log.tau_cmd, log.qdot_d
    over = np.maximum(tau_cmd - limits.tau_max, limits.tau_min - tau_cmd)
    beyond = over > TORQUE_TOL * np.maximum(limits.tau_max, -limits.tau_min)
    v_over = np.maximum(qdot_d - limits.qdot_max, limits.qdot_min - qdot_d)
    u_min, u_max, v_max = log.u_min, log.u_max, log.v_max
    with np.errstate(invalid="ignore", divide="ignore"):
        feasible = u_min <= u_max
        acc_viol = np.where(feasible, np.maximum(log.xddot - u_max, u_min - log.xddot), np.nan)
        vel_excess = log.xdot - v_max
        rel_excess = np.where(v_max > 0, vel_excess / v_max, np.nan)
    infeasible = log.infeasible
    first_inf = float(t[np.argmax(infeasible)]) if infeasible.any() else None
    with np.errstate(invalid="ignore"):
        zero_excluded = feasible & ((u_max <= 0) | (u_min >= 0))
    longest = _longest_run(infeasible)
    return {
        "e_max": float(e.max()),
        "e_max_measured": float(e_meas.max()),
        "t_complete": t_complete,
        "delay": None if t_complete is None else t_complete - r_t_end,
        "torque_saturation_s": float(np.count_nonzero(beyond.any(axis=1)) * T),
        "velocity_saturation_s": float(np.sum(log.vel_clipped) * log.h),
        "torque_excess": _max_or_zero(over),
        "velocity_ref_excess": _max_or_zero(v_over),
        "accel_bound_violation": _max_or_zero(acc_viol),
        "velocity_bound_excess": _max_or_zero(vel_excess),
        "velocity_bound_excess_rel": _max_or_zero(rel_excess),
        "infeasible_s": float(np.count_nonzero(infeasible) * T),
        "first_infeasible_t": first_inf,
        "longest_infeasible_s": float(longest * T),
        "infeasible_fallback": "midpoint" if infeasible.any() else None,
        "zero_excluded_s": float(np.count_nonzero(zero_excluded) * T),
        "velocity_bound_inf_s": float(np.count_nonzero(np.isposinf(v_max)) * T),
        "x_overshoot": float(max(np.max(log.x) - x_end, 0.0)) if log.length else 0.0,
        "xdot_min": float(np.min(log.xdot)) if log.length else 0.0,
        "reverse_s": float(np.count_nonzero(log.xdot < -COMPLETION_TOL) * T),
        "applied_torque_excess": _max_or_zero(
            np.maximum(log.tau - limits.tau_max, limits.tau_min - log.tau)
        ),
        "finite": bool(np.all(np.isfinite(log.scalars[: log.length, :6]))
                       and all(np.all(np.isfinite(log.vectors[n][: log.length])) for n in log.vectors)),
        "samples": int(log.length),
    }
