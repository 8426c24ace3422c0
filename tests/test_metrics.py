"""compute_metrics on a hand-built log whose figures are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atls.sim.log import Log
from atls.experiment.metrics import COMPLETION_TOL, compute_metrics
from atls.core.dynamics import Limits

T, H = 1e-3, 1e-4
INF, NAN = math.inf, math.nan

LIMITS = Limits(
    tau_min=np.array([-15.0, -10.0]),
    tau_max=np.array([15.0, 15.0]),
    qdot_min=np.array([-0.65, -0.65]),
    qdot_max=np.array([0.65, 0.65]),
)


def _log(**override) -> Log:
    """Five written rows out of six; the sixth stays NaN and must be ignored."""
    log = Log(6, 2, T, H)
    rows = {
        "t": [0.0, 1e-3, 2e-3, 3e-3, 4e-3],
        "r": [0.0, 1.0, 2.0, 3.0, 3.0],
        "rdot": [1.0, 1.0, 1.0, 0.0, 0.0],
        "x": [0.0, 1.0, 3.0 - 2 * COMPLETION_TOL, 3.0 - 0.5 * COMPLETION_TOL, 3.1],
        "xdot": [0.5, 0.9, 0.0, 1.2, 0.1],
        "xddot": [0.0, 2.0, 0.0, -1.0, 0.0],
        "u_min": [-1.0, -1.0, 1.0, -1.0, -2.0],
        "u_max": [1.0, 1.5, -1.0, 1.0, 2.0],
        "v_min": [0.0] * 5,
        "v_max": [1.0, 1.0, 1.0, 1.0, INF],
    }
    vectors = {
        "q": np.zeros((5, 2)),
        "qdot": np.zeros((5, 2)),
        "q_meas": np.array([[0.0, 0.0]] * 4 + [[0.6, 0.8]]),
        "qdot_meas": np.zeros((5, 2)),
        "q_d": np.array([[0.0, 0.0], [0.3, 0.4], [0.1, 0.0], [0.0, 0.2], [0.0, 0.0]]),
        "qdot_d": np.array([[0.7, 0.0], [0.0, -0.6], [0.0, 0.0], [0.0, 0.0], [0.0, 0.65]]),
        "qddot_d": np.zeros((5, 2)),
        # row 1 at the bound, row 2 beyond it by rounding only, rows 3 and 4 beyond
        "tau_cmd": np.array([[0.0, 0.0], [15.0, 0.0], [15.0 + 1e-12, 0.0], [16.0, -10.5], [0.0, -12.0]]),
        "tau": np.array([[15.5, 0.0], [15.0, 0.0], [15.0, 0.0], [15.0, -10.0], [0.0, -10.0]]),
    }
    for k, v in override.items():
        if k in rows:
            rows[k] = v
        else:
            vectors[k] = np.asarray(v, dtype=float)
    for name, values in {**rows, **vectors}.items():
        log.table[:5, log.column(name)] = values
    log.clipped_steps[:5] = [0, 3, 0, 10, 0]
    log.clipped_steps[5] = 99  # beyond length: ignored
    log.table[:5, log.column("infeasible")] = [0.0, 0.0, 1.0, 0.0, 0.0]
    log.length = 5
    return log


def test_known_figures():
    m = compute_metrics(_log(), LIMITS, x_end=3.0, r_t_end=1e-3)
    assert m.samples == 5
    assert m.e_max == pytest.approx(0.5, rel=1e-15)  # row 1: ||(0.3, 0.4)||
    assert m.e_max_measured == pytest.approx(1.0, rel=1e-15)  # row 4: ||(0.6, 0.8)|| against q_meas
    assert m.t_complete == 3e-3  # first x within COMPLETION_TOL of x_end (row 2 is 2 tol short)
    assert m.delay == pytest.approx(2e-3)
    # rows 3 and 4 beyond a torque bound; row 1 at it and row 2 beyond it by 1e-12 do not count
    assert m.torque_saturation_s == pytest.approx(2 * T)
    assert m.torque_excess == pytest.approx(2.0)  # row 4: -12 against -10
    assert m.applied_torque_excess == pytest.approx(0.5)  # row 0: 15.5 applied
    assert m.velocity_saturation_s == pytest.approx(13 * H)
    assert m.velocity_ref_excess == pytest.approx(0.05)
    assert m.accel_bound_violation == pytest.approx(0.5)  # row 1: 2.0 against 1.5; row 2 infeasible
    assert m.velocity_bound_excess == pytest.approx(0.2)  # row 3: 1.2 against 1.0
    assert m.velocity_bound_excess_rel == pytest.approx(0.2)
    assert m.infeasible_s == pytest.approx(T)
    assert m.first_infeasible_t == 2e-3
    assert m.finite is True
    assert m.infeasible_fallback == "midpoint"
    assert m.longest_infeasible_s == pytest.approx(T)
    for k, v in m.as_dict().items():
        assert v is None or isinstance(v, (bool, int, float, str)), k


def test_not_completed():
    m = compute_metrics(_log(x=[0.0, 1.0, 2.0, 2.5, 3.0 - 2 * COMPLETION_TOL]), LIMITS, x_end=3.0, r_t_end=1e-3)
    assert m.t_complete is None
    assert m.delay is None


def test_within_bounds_gives_zeros():
    log = _log(
        tau_cmd=np.zeros((5, 2)), tau=np.zeros((5, 2)), qdot_d=np.zeros((5, 2)),
        xddot=[0.0] * 5, xdot=[0.0] * 5,
    )
    log.clipped_steps[:] = 0
    log.table[:, log.column("infeasible")] = 0.0
    m = compute_metrics(log, LIMITS, x_end=3.0, r_t_end=0.0)
    for k in ("torque_saturation_s", "torque_excess", "applied_torque_excess", "velocity_saturation_s",
              "velocity_ref_excess", "accel_bound_violation", "velocity_bound_excess", "infeasible_s"):
        assert getattr(m, k) == 0.0, k
    assert m.first_infeasible_t is None


def test_scaler_without_bounds():
    """The no-filter scaler logs NaN bounds: the bound figures are 0, not NaN."""
    log = _log(u_min=[NAN] * 5, u_max=[NAN] * 5, v_min=[NAN] * 5, v_max=[NAN] * 5)
    log.table[:, log.column("infeasible")] = 0.0
    m = compute_metrics(log, LIMITS, x_end=3.0, r_t_end=1e-3)
    assert m.accel_bound_violation == 0.0
    assert m.velocity_bound_excess == 0.0
    assert m.velocity_bound_excess_rel == 0.0
    assert m.finite is True
    assert m.e_max == pytest.approx(0.5)


def test_non_finite_signals_flagged():
    q = np.zeros((5, 2))
    q[3, 1] = NAN
    m = compute_metrics(_log(q=q), LIMITS, x_end=3.0, r_t_end=1e-3)
    assert m.finite is False
    m = compute_metrics(_log(xdot=[0.0, INF, 0.0, 0.0, 0.0]), LIMITS, x_end=3.0, r_t_end=1e-3)
    assert m.finite is False


def test_log_attributes_cut_to_length():
    log = _log()
    assert log.x.shape == (5,)
    assert log.q_d.shape == (5, 2)
    assert log.vel_clipped.tolist() == [0, 3, 0, 10, 0]
    assert log.infeasible.tolist() == [False, False, True, False, False]
    with pytest.raises(AttributeError):
        log.not_a_signal
