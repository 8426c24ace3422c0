"""topp3: copp-py's offline third-order TOPP, played back.

On the Panda (``panda_spline``'s path, Franka's acceleration and jerk limits set by hand on the URDF's
limits) and on the 2R arm (acceleration and jerk limits of its own, friction in the model): the profile
is finite and no faster than TOPP-RA's second-order optimum, the re-linearisation converges, the
playback is exact at the nodes and continuous, and the played-back motion stays within its limits at
the 1 ms samples within the tolerances below, except where copp-py's representation crosses them
(the first and last moving segments, next to the stationary boundary intervals: see
``test_acceleration_crosses_only_next_to_the_stationary_intervals``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from atls import api, scalers
from atls.core.bounds import shrunk_torque_range
from atls.core.paths import joint_reference
from atls.scalers.topp3 import (DEFAULT_GRID_POINTS, Topp3Error, Topp3Profile, path_derivatives, segment_motion,
                                topp3_profile)
from atls.scalers.toppra import time_optimal_profile
from atls.sim.control import ComputedTorque
from atls.sim.robots import InverseDynamics

FRANKA_QDDOT = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
FRANKA_QDDDOT = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
ARM_QDDOT = np.array([20.0, 30.0])
ARM_QDDDOT = np.array([300.0, 500.0])

TOL = 0.01
"""What the played-back velocity, jerk and torque may exceed their limits by at the samples (measured:
at most 0.06 %, 0.09 %, 0.47 %); the acceleration too, away from the stationary intervals."""

JUNCTION_TOL = 0.25
"""What the acceleration may exceed its limit by on the first and last moving segment (measured on the
Panda: 19.8 %, by its node values the bound is met at both ends of the segment)."""


def _prepared(name: str, qddot: np.ndarray, qdddot: np.ndarray):
    p = api.prepare(api.load(name), build_scalers=False)
    limits = dataclasses.replace(p.robot.limits, qddot_max=qddot, qdddot_max=qdddot)
    p.robot = dataclasses.replace(p.robot, limits=limits)
    return p


@pytest.fixture(scope="module")
def panda():
    p = _prepared("panda_spline", FRANKA_QDDOT, FRANKA_QDDDOT)
    sc = p.scaler(api.run_spec("topp3", "topp3")).scaler
    return p, sc


@pytest.fixture(scope="module")
def arm():
    p = _prepared("planar_2r_spline", ARM_QDDOT, ARM_QDDDOT)
    sc = p.scaler(api.run_spec("topp3", "topp3")).scaler
    return p, sc


def _joint_motion(p, prof: Topp3Profile, T: float = 1e-3):
    """Samples' times, segment index, and the joint velocity, acceleration, jerk and torque there."""
    times = np.arange(0.0, prof.duration + T, T)
    m = np.array([prof.evaluate3(float(t)) for t in times])
    g, g3 = path_derivatives(p.path, m[:, 0])
    x1, x2, x3 = m[:, 1:2], m[:, 2:3], m[:, 3:4]
    qd = g[:, 1] * x1
    qdd = g[:, 2] * x1 ** 2 + g[:, 1] * x2
    qddd = g3 * x1 ** 3 + 3.0 * g[:, 2] * x1 * x2 + g[:, 1] * x3
    dyn = InverseDynamics(p.robot)
    tau = np.array([dyn.tau(g[i, 0], qd[i], qdd[i]) for i in range(len(times))])
    seg = np.searchsorted(prof.t, times, side="right") - 1
    return times, seg, qd, qdd, qddd, tau


def test_registered_with_its_options():
    assert "topp3" in scalers.names()
    assert {o.name for o in scalers.options_of("topp3")} == {"torque_margin", "grid_points"}
    assert scalers.effective("topp3") == {"torque_margin": 0.0, "grid_points": DEFAULT_GRID_POINTS}


@pytest.mark.parametrize("k", [-4.0e4, -3.0, 0.0, 1e-9, 5.0, 2.5e4])
def test_segment_motion_is_the_representation(k):
    """On a segment, sdot^2 = A(sigma) = A_i + 2 B_i sigma + k sigma^2 and sddot = B_i + k sigma
    (copp-py's quadratic A and linear B), and the motion's derivatives are consistent."""
    v0, b0 = 0.6, 40.0
    h = 1e-7
    for tau in (0.0, 1e-4, 1e-3, 3e-3):
        sigma, sdot, sddot, sdddot = segment_motion(v0, b0, k, tau)
        assert sdot ** 2 == pytest.approx(v0 ** 2 + 2 * b0 * sigma + k * sigma ** 2, rel=1e-12, abs=1e-15)
        assert sddot == pytest.approx(b0 + k * sigma, rel=1e-12)
        assert sdddot == pytest.approx(k * sdot, rel=1e-12, abs=1e-300)
        if tau > 0.0:
            up, down = segment_motion(v0, b0, k, tau + h), segment_motion(v0, b0, k, tau - h)
            assert (up[0] - down[0]) / (2 * h) == pytest.approx(sdot, rel=1e-7)
            assert (up[1] - down[1]) / (2 * h) == pytest.approx(sddot, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("case", ["panda", "arm"])
def test_optimum_is_finite_converged_and_no_faster_than_toppra(case, request):
    p, sc = request.getfixturevalue(case)
    prof = sc.profile
    assert math.isfinite(prof.duration) and prof.duration > 0
    assert prof.converged and 2 <= prof.iterations == len(prof.durations) <= 20
    assert abs(prof.durations[-1] - prof.durations[-2]) < 1e-3 * prof.durations[-1]
    toppra = time_optimal_profile(p.path, InverseDynamics(p.robot), p.robot.limits)
    assert prof.duration >= toppra.duration
    assert sc.precompute_s > 0 and prof.precompute_s == sc.precompute_s
    assert sc.figures()["topp3_duration_s"] == prof.duration
    assert sc.iterations == prof.iterations


@pytest.mark.parametrize("case", ["panda", "arm"])
def test_playback_is_exact_at_the_nodes_and_continuous(case, request):
    p, sc = request.getfixturevalue(case)
    prof = sc.profile
    for t, s, a, b in zip(prof.t[1:-1], prof.ss[1:-1], prof.a[1:-1], prof.b[1:-1]):
        before, after = prof.evaluate3(float(t) - 1e-10), prof.evaluate3(float(t) + 1e-10)
        for got in (before, after):
            assert got[0] == pytest.approx(s, abs=1e-8)
            assert got[1] == pytest.approx(math.sqrt(a), abs=1e-6)
            assert got[2] == pytest.approx(b, rel=1e-5, abs=1e-4)
    assert prof.evaluate3(0.0)[:3] == (prof.x_start, 0.0, 0.0)
    assert prof.evaluate3(prof.duration) == (prof.x_end, 0.0, 0.0, 0.0)
    assert prof.evaluate(prof.duration + 1.0) == (prof.x_end, 0.0, 0.0)
    times = np.linspace(0.0, prof.duration, 5000)
    x = np.array([prof.evaluate(float(t))[0] for t in times])
    assert np.all(np.diff(x) >= -1e-12)


@pytest.mark.parametrize("case", ["panda", "arm"])
def test_played_back_motion_respects_the_limits_at_the_samples(case, request):
    p, sc = request.getfixturevalue(case)
    lim = p.robot.limits
    times, seg, qd, qdd, qddd, tau = _joint_motion(p, sc.profile)
    vel = np.maximum(qd / lim.qdot_max, qd / lim.qdot_min).max()
    jerk = (np.abs(qddd) / lim.qdddot_max).max()
    torque = np.maximum(tau / lim.tau_max, tau / lim.tau_min).max()
    acc = (np.abs(qdd) / lim.qddot_max).max(axis=1)
    junction = np.isin(seg, [1, len(sc.profile.ss) - 3])
    assert vel <= 1 + TOL and jerk <= 1 + TOL and torque <= 1 + TOL
    assert acc[~junction].max() <= 1 + TOL
    assert acc.max() <= 1 + JUNCTION_TOL
    # the ratios the scaler reports are these
    assert sc.velocity_ratio == pytest.approx(vel, rel=1e-9)
    assert sc.jerk_ratio == pytest.approx(jerk, rel=1e-9)
    assert sc.torque_ratio == pytest.approx(torque, rel=1e-9)
    assert sc.acceleration_ratio == pytest.approx(acc.max(), rel=1e-9)


def test_acceleration_crosses_only_next_to_the_stationary_intervals(panda):
    """copp-py's start (and end) from rest is a stationary interval of constant jerk; on the next
    segment B falls from that interval's end value to what the acceleration bound allows, so A,
    quadratic in s, bulges above its chord and the acceleration crosses the bound between the nodes
    that meet it.  A finer grid does not help (the picture scales with the segment)."""
    p, sc = panda
    times, seg, qd, qdd, qddd, tau = _joint_motion(p, sc.profile)
    over = (np.abs(qdd) / p.robot.limits.qddot_max).max(axis=1) > 1 + TOL
    assert over.any() and set(seg[over].tolist()) <= {1, len(sc.profile.ss) - 3}


def test_samples_carry_the_kbe_terms_of_eq8(arm):
    p, sc = arm
    e = p.experiment
    dyn = InverseDynamics(p.robot)
    ctl = ComputedTorque(dyn, p.robot.limits, np.array(e.kp), np.array(e.kv))
    rng = np.random.default_rng(3)
    g, ref = np.zeros((3, 2)), np.zeros((3, 2))
    sc.reset()
    for k in range(0, 2000, 37):
        q, qdot = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)
        ps = sc.sample(k, k * 1e-3, q, qdot)
        assert (ps.x, ps.xdot, ps.xddot) == sc.profile.evaluate(k * 1e-3)
        joint_reference(p.path, ps.x, ps.xdot, ps.xddot, g, ref)
        np.testing.assert_allclose(ctl.command_from_terms(ps.terms.b1, ps.terms.b2, ps.xddot),
                                   ctl.command(ref, q, qdot), rtol=1e-12, atol=1e-10)


def test_without_interface_limits_it_is_second_order_and_says_so():
    """No acceleration or jerk limit declared: their ratios are NaN; the friction of the model (the
    2R arm's) enters the torque rows by the iteration."""
    p = api.prepare(api.load("planar_2r_spline"), build_scalers=False)
    dyn = InverseDynamics(p.robot)
    prof = topp3_profile(p.path, dyn, p.robot.limits, grid_points=201)
    assert math.isnan(prof.acceleration_ratio) and math.isnan(prof.jerk_ratio)
    assert prof.duration >= time_optimal_profile(p.path, dyn, p.robot.limits, grid_points=201).duration


def test_infeasible_limits_are_a_clear_error():
    p = api.prepare(api.load("planar_2r_spline"), build_scalers=False)
    weak = dataclasses.replace(p.robot.limits, tau_min=np.array([-5.0, -25.0]), tau_max=np.array([5.0, 25.0]))
    with pytest.raises(Topp3Error, match=r"^topp3: .*not feasible at rest under these limits"):
        topp3_profile(p.path, InverseDynamics(p.robot), weak, grid_points=101)
    p.robot = dataclasses.replace(p.robot, limits=weak)
    with pytest.raises(Topp3Error) as info:
        p.scaler(api.run_spec("topp3", "topp3"))
    assert "scaler 'topp3'" in "".join(getattr(info.value, "__notes__", []))


def test_torque_margin_shrinks_the_range_it_is_computed_under(arm):
    p, _ = arm
    dyn = InverseDynamics(p.robot)
    prof = topp3_profile(p.path, dyn, p.robot.limits, torque_margin=0.2)
    lo, hi = shrunk_torque_range(p.robot.limits, 0.2)
    *_, tau = _joint_motion(p, prof)
    assert np.maximum(tau / hi, tau / lo).max() == pytest.approx(prof.torque_ratio, rel=1e-9)
    assert prof.torque_ratio <= 1 + TOL


@pytest.mark.slow
def test_default_grid_is_within_half_a_percent_of_twice_the_grid(panda):
    p, sc = panda
    fine = topp3_profile(p.path, InverseDynamics(p.robot), p.robot.limits, grid_points=2 * DEFAULT_GRID_POINTS - 1)
    assert abs(sc.profile.duration - fine.duration) < 5e-3 * fine.duration


@pytest.mark.slow
@pytest.mark.parametrize("case", ["panda", "arm"])
def test_run_through_the_plant_completes(case, request):
    p, sc = request.getfixturevalue(case)
    result = api.run(p, api.run_spec("topp3", "topp3"))
    m = result.metrics
    assert m.finite and m.t_complete is not None
    assert m.t_complete <= sc.profile.duration + 2 * p.experiment.sample_time
