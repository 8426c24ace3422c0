"""Scalers behind one interface; the KBE's terms reproduce the computed-torque law (8) as (9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from atls import scalers
from atls.experiment.config import load_experiment
from atls.sim.control import ComputedTorque
from atls.core.paths import joint_reference
from atls.sim.robots import InverseDynamics
from atls.experiment.prepare import prepare

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ctx():
    e = load_experiment(REPO_ROOT / "experiments" / "paper_cartesian.toml")
    s = prepare(e)
    return e, s, s.context(InverseDynamics(s.robot))


def test_registry_lists_builtin_scalers():
    assert {"none", "atls"} <= set(scalers.names())
    with pytest.raises(scalers.UnknownName, match="unknown scaler 'nope'"):
        scalers.build("nope", None)


def test_build_checks_options_against_the_declaration(ctx):
    """A typo or a wrong type in an option given from Python is an error, not silently ignored."""
    e, s, c = ctx
    with pytest.raises(scalers.OptionError, match="torque_margn: unknown option; known: compensated, torque_margin"):
        scalers.build("atls", c, {"torque_margn": 0.1})
    with pytest.raises(scalers.OptionError, match="torque_margin: must be in"):
        scalers.build("atls", c, {"torque_margin": 1.0})
    with pytest.raises(scalers.OptionError, match="lookahead_grid: must be an integer"):
        scalers.effective("atls_lookahead", {"lookahead_grid": 10.5})
    assert scalers.effective("atls_lookahead", {"stop_at_end": True}) == {
        "torque_margin": 0.0, "compensated": True, "lookahead_margin": 0.1, "lookahead_grid": 2000,
        "stop_at_end": True}
    assert scalers.effective("none") == {}


@pytest.mark.parametrize("name", ["atls", "atls_lookahead", "symmetric", "dahl_nielsen", "ruckig", "toppra", "topp3", "ruckig_jerk"])
def test_every_scaler_hands_terms_that_equal_eq8(ctx, name):
    """The protocol's promise: terms evaluated at this sample's (x, xdot) and measured (q, qdot),
    so that b1 xddot + b2 is the law (8) the controller would evaluate itself."""
    e, s, c = ctx
    sc = scalers.build(name, c)
    sc.reset()
    ctl = ComputedTorque(c.dynamics, s.robot.limits, np.array(e.kp), np.array(e.kv))
    rng = np.random.default_rng(7)
    g, ref = np.zeros((3, 2)), np.zeros((3, 2))
    checked = 0
    for k in range(0, 8000, 97):
        q = rng.normal(0, 0.3, 2)
        qdot = rng.normal(0, 0.5, 2)
        ps = sc.sample(k, k * 1e-3, q, qdot)
        assert ps.terms is not None
        joint_reference(s.path, ps.x, ps.xdot, ps.xddot, g, ref)
        np.testing.assert_allclose(ctl.command_from_terms(ps.terms.b1, ps.terms.b2, ps.xddot),
                                   ctl.command(ref, q, qdot), rtol=1e-12, atol=1e-10)
        checked += 1
    assert checked > 50


def test_none_scaler_is_the_time_law(ctx):
    e, s, c = ctx
    sc = scalers.build("none", c)
    for t in np.linspace(0, 10, 57):
        ps = sc.sample(0, float(t), np.zeros(2), np.zeros(2))
        assert (ps.x, ps.xdot, ps.xddot) == s.timelaw.evaluate(float(t))
        assert ps.terms is None and np.isnan(ps.bounds.u_min)


def test_terms_reproduce_eq8(ctx):
    """tau = b1 xddot + b2 (9) from the KBE equals the controller's own evaluation of (8)."""
    e, s, c = ctx
    sc = scalers.build("atls", c)
    ctl = ComputedTorque(InverseDynamics(s.robot), s.robot.limits, np.array(e.kp), np.array(e.kv))
    rng = np.random.default_rng(3)
    g = np.zeros((3, 2))
    ref = np.zeros((3, 2))
    for _ in range(100):
        x, xdot = rng.uniform(0, 2 * np.pi), rng.uniform(0, 1.5)
        sc.filter.reset(x, xdot)
        q, qdot = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)
        ps = sc.sample(0, rng.uniform(0, 8), q, qdot)
        assert (ps.x, ps.xdot) == (x, xdot)
        joint_reference(s.path, ps.x, ps.xdot, ps.xddot, g, ref)
        tau8 = ctl.command(ref, q, qdot)
        tau9 = ctl.command_from_terms(ps.terms.b1, ps.terms.b2, ps.xddot)
        np.testing.assert_allclose(tau9, tau8, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(ps.terms.g, g, rtol=0, atol=0)
        np.testing.assert_allclose(ps.terms.qdot_d, ref[1], rtol=1e-15, atol=1e-15)
        # the filter's acceleration keeps (8) inside the torque bounds whenever the range is feasible
        if ps.bounds.u_min <= ps.bounds.u_max:
            assert np.all(tau8 <= 15.0 + 1e-9) and np.all(tau8 >= -15.0 - 1e-9)


def test_atls_reset_restarts_at_path_start(ctx):
    e, s, c = ctx
    sc = scalers.build("atls", c, {"torque_margin": 0.1})
    for k in range(10):
        sc.sample(k, k * 1e-3, np.zeros(2), np.zeros(2))
    assert sc.filter.x > 0
    sc.reset()
    assert sc.filter.state == (s.path.x_start, 0.0)
    assert sc.kbe.tau_max == pytest.approx([13.5, 13.5])
