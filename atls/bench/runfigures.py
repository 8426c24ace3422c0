"""What a benchmark row carries of a noise-free run beyond its metrics, computed where the run ran.

:func:`run_figures` is the ``figures`` function of the benchmark's sweep jobs
(:class:`atls.sweep.worker.Job`): the worker calls it with the run, its timed scaler
and the prepared experiment, and adds its columns to the run's row.  They are the
figures of :class:`atls.experiment.compare.PeerFigures` (compute time per cycle, where and by
how much ``xdot^+`` was left, the delay behind r) and where and by how much the torque
command (8) went beyond its bound (6) relative to that bound (:func:`torque_crossing`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from atls.bench.rules import TORQUE_CROSS_TOL
from atls.experiment.compare import peer_figures

__all__ = ["run_figures", "torque_crossing", "TORQUE_COLUMNS"]

TORQUE_COLUMNS = ("torque_cross_s", "torque_cross_first_t", "torque_cross_first_x", "torque_excess_rel",
                  "torque_excess_rel_joint", "torque_excess_rel_t", "torque_excess_rel_x")


def torque_crossing(log, limits, joint_names, tol: float = TORQUE_CROSS_TOL) -> dict[str, Any]:
    """Where the unsaturated command (8) exceeded its bound (6) by more than ``tol`` of the bound:
    the time it did [s], the first instant and path position, and the largest excess relative to the
    bound with its joint, instant and position (0 and ``None`` where it never exceeded)."""
    tau = log.tau_cmd
    hi, lo = np.asarray(limits.tau_max, float), np.asarray(limits.tau_min, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.maximum((tau - hi) / np.abs(hi), (lo - tau) / np.abs(lo))
    rel = np.where(np.isfinite(rel), rel, np.where(np.isnan(rel), -np.inf, rel))
    out: dict[str, Any] = dict.fromkeys(TORQUE_COLUMNS)
    out.update(torque_cross_s=0.0, torque_excess_rel=0.0)
    if not rel.size:
        return out
    crossed = (rel > tol).any(axis=1)
    out["torque_cross_s"] = float(np.count_nonzero(crossed) * log.T)
    if crossed.any():
        k0 = int(np.argmax(crossed))
        out["torque_cross_first_t"], out["torque_cross_first_x"] = float(log.t[k0]), float(log.x[k0])
    k, j = np.unravel_index(int(np.argmax(rel)), rel.shape)
    if rel[k, j] > 0:
        out.update(torque_excess_rel=float(rel[k, j]), torque_excess_rel_joint=str(joint_names[j]),
                   torque_excess_rel_t=float(log.t[k]), torque_excess_rel_x=float(log.x[k]))
    return out


def run_figures(result, timed, prepared) -> dict[str, Any]:
    """The peer figures of ``result`` (:func:`atls.experiment.compare.peer_figures`; the ratio to TOPP-RA is the
    leaderboard's, across runs) and its torque crossing (:func:`torque_crossing`)."""
    figs = peer_figures(result, timed, prepared).as_dict()
    figs.pop("t_complete_over_toppra", None)
    figs.update(torque_crossing(result.log, prepared.robot.limits, prepared.robot.joint_names))
    return figs
