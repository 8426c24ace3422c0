"""ruckig_jerk: one finite-jerk Ruckig update per cycle under the third-order KBE's bounds.

The clipping rules one by one; then the scaler with an ideal plant (the measured state is the path
state) on the 2R arm with acceleration and jerk limits and on the Panda with Franka's acceleration, jerk
and torque-rate limits (set by hand): every sample's jerk lies in its cycle's jerk range within 1 %,
except the counted cycles where the jerk limit gave way; and the runs through the MuJoCo plant complete.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from atls import api, scalers
from atls.core.paths import joint_reference
from atls.scalers.ruckig_jerk import (JerkHold, jerk_step, ruckig_target, step_jerk, symmetric_jerk,
                                      velocity_safe)
from atls.sim.control import ComputedTorque
from atls.sim.robots import InverseDynamics

FRANKA_QDDOT = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
FRANKA_QDDDOT = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
ARM_QDDOT = np.array([20.0, 30.0])
ARM_QDDDOT = np.array([300.0, 500.0])
T = 1e-3


def _prepared(name: str, **interface):
    p = api.prepare(api.load(name), build_scalers=False)
    p.robot = dataclasses.replace(p.robot, limits=dataclasses.replace(p.robot.limits, **interface))
    return p


@pytest.fixture(scope="module")
def arm():
    return _prepared("planar_2r_spline", qddot_max=ARM_QDDOT, qdddot_max=ARM_QDDDOT)


@pytest.fixture(scope="module")
def panda():
    """The Panda with Franka's acceleration, jerk and torque-rate limits."""
    return _prepared("panda_spline", qddot_max=FRANKA_QDDOT, qdddot_max=FRANKA_QDDDOT,
                     tau_rate_max=np.full(7, 1000.0))


def _ideal(p, n: int):
    """The scaler run for ``n`` samples with the measured state on the path: the samples, each cycle's
    jerk range and whether the jerk limit gave way in it."""
    sc = p.scaler(api.run_spec("ruckig_jerk", "ruckig_jerk")).scaler
    g = np.zeros((3, p.path.n))
    samples, ranges, gave = [], [], []
    sc.reset()
    for k in range(n):
        p.path.evaluate(sc.x, g)
        before = sc.gave_way
        samples.append(sc.sample(k, k * T, g[0].copy(), g[1] * sc.xdot))
        ranges.append(sc.jerk_range)
        gave.append(sc.gave_way > before)
    samples.append(sc.sample(n, n * T, g[0].copy(), g[1] * sc.xdot))
    return sc, samples, np.array(ranges), np.array(gave)


# --- the rules --------------------------------------------------------------------------------


def test_registered():
    assert "ruckig_jerk" in scalers.names()
    assert scalers.effective("ruckig_jerk") == {"torque_margin": 0.0}


def test_target_velocity_is_clipped_and_its_acceleration_follows_the_reference_only_inside():
    # inside the velocity range: the reference's acceleration, clipped into [U^-, U^+]
    assert ruckig_target(0.5, 1.0, 3.0, -2.0, 4.0, 0.0, 2.0) == (0.5, 1.0, 3.0)
    assert ruckig_target(0.5, 1.0, 9.0, -2.0, 4.0, 0.0, 2.0) == (0.5, 1.0, 4.0)
    assert ruckig_target(0.5, 1.0, -9.0, -2.0, 4.0, 0.0, 2.0) == (0.5, 1.0, -2.0)
    # velocity clipped to the bound: a target on the bound at rest in acceleration
    assert ruckig_target(0.5, 3.0, 3.0, -2.0, 4.0, 0.0, 2.0) == (0.5, 2.0, 0.0)
    assert ruckig_target(0.5, -1.0, -3.0, -2.0, 4.0, 0.0, 2.0) == (0.5, 0.0, 0.0)


def test_symmetric_jerk_is_the_smaller_magnitude():
    assert symmetric_jerk(-300.0, 500.0) == 300.0
    assert symmetric_jerk(-math.inf, 20.0) == 20.0
    assert symmetric_jerk(-math.inf, math.inf) == math.inf
    assert symmetric_jerk(10.0, 500.0) <= 0.0  # excludes zero: no Ruckig call
    assert symmetric_jerk(10.0, -5.0) <= 0.0  # empty


def test_step_jerk_stays_in_the_range_unless_it_points_away():
    assert step_jerk(1.0, 0.0, -300.0, 500.0, T) == 500.0  # wants 1000, clipped
    assert step_jerk(-1.0, 0.0, -300.0, 500.0, T) == -300.0
    assert step_jerk(0.1, 0.0, -300.0, 500.0, T) == pytest.approx(100.0)
    assert step_jerk(0.0, 0.0, 200.0, 500.0, T) == 200.0  # excludes zero, toward the target: obeyed
    assert step_jerk(1.0, 0.0, 200.0, 500.0, T) == 500.0
    # the range points away from the target: the jerk limit gives way, at the pace it names
    assert step_jerk(-1.0, 0.0, 200.0, 500.0, T) == -500.0
    assert step_jerk(1.0, 0.0, -500.0, -200.0, T) == 500.0
    assert step_jerk(-0.1, 0.0, 700.0, 300.0, T) == pytest.approx(-100.0)  # empty: [-700, 700]


def test_velocity_safe_leaves_room_to_stop_at_the_bounds():
    j = 200.0
    assert velocity_safe(50.0, 1.0, 0.0, 1.25, j, j, T) == pytest.approx(math.sqrt(2 * j * 0.25))
    assert velocity_safe(-50.0, 1.0, 0.0, 1.25, j, j, T) == pytest.approx(-math.sqrt(2 * j * 1.0))
    assert velocity_safe(3.0, 1.0, 0.0, 1.25, j, j, T) == 3.0
    # beyond the bound: the acceleration that brings it back the same way
    assert velocity_safe(5.0, 1.5, 0.0, 1.25, j, j, T) == pytest.approx(-math.sqrt(2 * j * 0.25))
    # infinite jerk: the one-step clip of midpoint_input; infinite bound: no clip
    assert velocity_safe(1e6, 1.0, 0.0, 1.25, math.inf, math.inf, T) == pytest.approx(0.25 / T)
    assert velocity_safe(1e6, 1.0, 0.0, math.inf, j, j, T) == 1e6
    # the jerk of each side: lowering uses jerk_down, raising jerk_up
    assert velocity_safe(50.0, 1.0, 0.0, 1.25, 8.0, 1e9, T) == pytest.approx(2.0)


def test_jerk_step_integrates_the_jerk_exactly_and_does_not_go_back():
    x, v, a = jerk_step(1.0, 0.5, 2.0, 600.0, 0.01)
    assert x == pytest.approx(1.0 + 0.5 * 0.01 + 2.0 * 1e-4 / 2 + 600.0 * 1e-6 / 6, rel=1e-15)
    assert v == pytest.approx(0.5 + 2.0 * 0.01 + 600.0 * 1e-4 / 2, rel=1e-15)
    assert a == pytest.approx(2.0 + 6.0, rel=1e-15)
    x, v, a = jerk_step(1.0, 1e-4, -5.0, -100.0, T)
    assert v == 0.0 and x >= 1.0 and a == pytest.approx(-5.1)


def test_jerk_hold_keeps_the_last_value_on_nan():
    h = JerkHold()
    assert h(math.nan, math.nan) == (-math.inf, math.inf)
    assert h(-3.0, 4.0) == (-3.0, 4.0)
    assert h(math.nan, 5.0) == (-3.0, 5.0)
    h.reset()
    assert h(math.nan, math.nan) == (-math.inf, math.inf)


# --- the scaler, ideal plant ------------------------------------------------------------------


@pytest.mark.parametrize("case", ["arm", "panda"])
def test_samples_keep_their_cycle_jerk_range(case, request):
    p = request.getfixturevalue(case)
    n = int(round(p.experiment.duration / T))
    sc, samples, ranges, gave = _ideal(p, n)
    xddot = np.array([s.xddot for s in samples])
    jerk = np.diff(xddot) / T
    lo, hi = ranges[:, 0], ranges[:, 1]
    slack = 0.01 * np.maximum(np.abs(lo), np.abs(hi))
    inside = (jerk >= lo - slack) & (jerk <= hi + slack)
    assert np.all(inside | gave), np.nonzero(~(inside | gave))[0][:10]
    assert gave.sum() == sc.gave_way <= 0.02 * n
    x = np.array([s.x for s in samples])
    assert np.all(np.diff(x) >= 0.0) and np.all(np.array([s.xdot for s in samples]) >= 0.0)
    assert x[-1] >= p.path.x_end - 1e-6  # it gets there


def test_without_interface_limits_it_is_acceleration_limited():
    p = api.prepare(api.load("planar_2r_spline"), build_scalers=False)
    sc, samples, ranges, gave = _ideal(p, 3000)
    assert np.all(np.isinf(ranges)) and not gave.any()
    assert samples[-1].x >= p.path.x_end - 1e-6


def test_samples_carry_the_kbe_terms_of_eq8(arm):
    e = arm.experiment
    sc = arm.scaler(api.run_spec("ruckig_jerk", "ruckig_jerk")).scaler
    ctl = ComputedTorque(InverseDynamics(arm.robot), arm.robot.limits, np.array(e.kp), np.array(e.kv))
    rng = np.random.default_rng(5)
    g, ref = np.zeros((3, 2)), np.zeros((3, 2))
    sc.reset()
    for k in range(400):
        q, qdot = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)
        ps = sc.sample(k, k * T, q, qdot)
        joint_reference(arm.path, ps.x, ps.xdot, ps.xddot, g, ref)
        np.testing.assert_allclose(ctl.command_from_terms(ps.terms.b1, ps.terms.b2, ps.xddot),
                                   ctl.command(ref, q, qdot), rtol=1e-12, atol=1e-10)


def test_the_declared_limits_are_its_constraints(panda):
    """The Panda's Franka limits: acceleration, jerk and torque rate on top of the KBE's."""
    sc = panda.scaler(api.run_spec("ruckig_jerk", "ruckig_jerk")).scaler
    assert sc.kbe3.kinds() == ("joint_torque", "joint_velocity", "joint_acceleration", "joint_jerk", "torque_rate")
    arm = api.prepare(api.load("planar_2r_spline"), build_scalers=False)
    assert arm.scaler(api.run_spec("ruckig_jerk", "ruckig_jerk")).scaler.kbe3.kinds() == (
        "joint_torque", "joint_velocity")


# --- through the plant ------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("case", ["arm", "panda"])
def test_run_through_the_plant_completes(case, request):
    p = request.getfixturevalue(case)
    result = api.run(p, api.run_spec("ruckig_jerk", "ruckig_jerk"))
    m = result.metrics
    assert m.finite and m.t_complete is not None
