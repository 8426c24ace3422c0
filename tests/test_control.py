"""The sample-and-hold control callback and the computed-torque law (8) with saturation (6).

These tests run the reference: the Python plant loop with the callback installed
(``plant_loop="Python"``; tests/test_plant_compiled.py checks that the compiled
loop and the lean cycle give the same bits).  The two ways of installing the
callback are compared on the same runs:
``Plant.run`` installs it for the first physics step of each control period;
here it is installed once, PERMANENTLY, so that MuJoCo calls it on every
forward pass (4 per RK4 step, 1 per Euler step), and the plant is stepped by
the test itself (mj_step + the same velocity clipping).  The callback must
then recompute only at its sampling instants, hold ``data.ctrl`` in between,
and produce the very same log.
"""

from __future__ import annotations

from pathlib import Path

import dataclasses

import mujoco
import numpy as np
import pytest

import atls.sim.plant
from atls.experiment.config import load_experiment
from atls.experiment.spec import KindSpec
from atls.sim.control import ComputedTorque
from atls.core.paths import Ellipse, joint_reference
from atls.sim.robots import InverseDynamics, load_robot
from atls.experiment.prepare import prepare
from atls.experiment.run import run

REPO_ROOT = Path(__file__).resolve().parents[1]

DURATION = 0.3


@pytest.fixture(scope="module")
def experiment():
    return load_experiment("paper_cartesian")


class _CountingScaler:
    """Delegates to the real scaler and records (k, t, data.time) of each sample."""

    def __init__(self, inner, data):
        self.inner = inner
        self.data = data
        self.samples = []
        self.name = getattr(inner, "name", "counting")

    def reset(self):
        self.inner.reset()

    def sample(self, k, t, q, qdot):
        self.samples.append((k, t, self.data.time))
        return self.inner.sample(k, t, q, qdot)


class _Recorder:
    """A replacement for Plant.run that installs the callback permanently and steps by hand."""

    def __init__(self):
        self.callback = None
        self.scaler = None
        self.ctrl = None
        self.qfrc_actuator = None
        self.qvel_after = None
        self.substeps = None
        self.n_samples = None

    def __call__(self, plant, callback, n_samples, substeps, clipped):
        m, d = plant.model, plant.data
        self.callback, self.substeps, self.n_samples = callback, substeps, n_samples
        self.scaler = callback.scaler = _CountingScaler(callback.scaler, d)
        n_steps = n_samples * substeps
        self.ctrl = np.zeros((n_steps, m.nu))
        self.qfrc_actuator = np.zeros((n_steps, m.nv))
        self.qvel_after = np.zeros((n_steps, m.nv))
        lo, hi = plant.qdot_min, plant.qdot_max
        mujoco.set_mjcb_control(callback)
        try:
            assert mujoco.get_mjcb_control() is callback
            i = 0
            for k in range(n_samples):
                count = 0
                for _ in range(substeps):
                    mujoco.mj_step(m, d)
                    self.ctrl[i] = d.ctrl
                    self.qfrc_actuator[i] = d.qfrc_actuator
                    if plant.saturate_velocity:
                        hit = False
                        for j in range(m.nv):
                            if d.qvel[j] > hi[j]:
                                d.qvel[j] = hi[j]
                                hit = True
                            elif d.qvel[j] < lo[j]:
                                d.qvel[j] = lo[j]
                                hit = True
                        count += hit
                    self.qvel_after[i] = d.qvel
                    i += 1
                clipped[k] = count
        finally:
            mujoco.set_mjcb_control(None)


def _runs(experiment, name, monkeypatch, **changes):
    """The same run twice: through Plant.run, and with the callback installed permanently."""
    e = dataclasses.replace(experiment, duration=DURATION, **changes)
    spec = e.run(name)
    ref = run(prepare(e), spec, plant_loop="Python")
    assert mujoco.get_mjcb_control() is None
    rec = _Recorder()
    with monkeypatch.context() as mp:
        mp.setattr(atls.sim.plant.Plant, "run", lambda self, *a: rec(self, *a))
        perm = run(prepare(e), spec, plant_loop="Python")
    assert mujoco.get_mjcb_control() is None
    return e, ref, perm, rec


def _fast_no_filter(experiment):
    # the nominal law 10x faster: torque and velocity saturate within the short run
    tl = experiment.timelaw
    return {"timelaw": KindSpec(tl.kind, {**tl.params, "time_scale": 0.1})}


CASES = [
    ("filter", {}),
    ("filter_noise", {}),
    ("no_filter_noise", "fast"),
]


@pytest.mark.parametrize("integrator, calls_per_step", [("RK4", 4), ("EULER", 1)])
@pytest.mark.parametrize("name, extra", CASES)
def test_permanent_callback_equals_plant_run(experiment, monkeypatch, integrator, calls_per_step, name, extra):
    changes = {"integrator": integrator}
    if extra == "fast":
        changes.update(_fast_no_filter(experiment))
    e, ref, perm, rec = _runs(experiment, name, monkeypatch, **changes)
    cb = rec.callback
    n_samples, substeps = rec.n_samples, rec.substeps
    assert substeps == 10
    assert n_samples == round(DURATION / e.sample_time) + 1

    # (a) the scaler and controller ran exactly once per control period ...
    assert cb.k == n_samples
    assert [s[0] for s in rec.scaler.samples] == list(range(n_samples))
    # ... at the period's first physics step (t = k T), while MuJoCo called the callback on every pass
    times = np.array([s[2] for s in rec.scaler.samples])
    np.testing.assert_allclose(times, np.arange(n_samples) * e.sample_time, rtol=0, atol=1e-12)
    assert cb.calls == calls_per_step * n_samples * substeps
    assert perm.log.length == n_samples

    # (b) ctrl is held constant between samples, and it is the logged saturated torque
    ctrl = rec.ctrl.reshape(n_samples, substeps, -1)
    assert np.all(ctrl == ctrl[:, :1, :])
    np.testing.assert_array_equal(ctrl[:, 0, :], perm.log.tau)
    # the torque MuJoCo actually applied is the saturated command
    np.testing.assert_allclose(rec.qfrc_actuator.reshape(n_samples, substeps, -1),
                               np.repeat(perm.log.tau[:, None, :], substeps, axis=1), rtol=0, atol=1e-12)
    # velocity saturation held after every step
    assert np.all(np.abs(rec.qvel_after) <= 0.65 + 1e-15)

    # (c) the same log as Plant.run's
    worst = 0.0
    assert ref.log.length == perm.log.length
    np.testing.assert_allclose(perm.log.table, ref.log.table, rtol=0, atol=1e-12, equal_nan=True)
    worst = max(worst, np.nanmax(np.abs(perm.log.table - ref.log.table)))
    np.testing.assert_array_equal(perm.log.vel_clipped, ref.log.vel_clipped)
    np.testing.assert_array_equal(perm.log.infeasible, ref.log.infeasible)
    for key in ("e_max", "torque_saturation_s", "velocity_saturation_s"):
        assert getattr(perm.metrics, key) == pytest.approx(getattr(ref.metrics, key), rel=1e-12, abs=1e-15)
    print(f"\n{integrator}/{name}: permanent vs per-period install, largest log difference {worst:.3e}; "
          f"e_max {ref.metrics.e_max:.4e}, torque sat {ref.metrics.torque_saturation_s:.3f} s, "
          f"velocity sat {ref.metrics.velocity_saturation_s:.4f} s")
    if extra == "fast":
        # the case exercises both saturations
        assert ref.metrics.torque_saturation_s > 0
        assert ref.metrics.velocity_saturation_s > 0
        assert np.any(np.abs(ref.log.tau_cmd) > 15.0)


def test_plant_run_calls_the_callback_once_per_period_under_rk4(experiment, monkeypatch):
    e = dataclasses.replace(experiment, duration=DURATION)
    seen = {}
    orig = atls.sim.plant.Plant.run

    def spy(self, callback, n_samples, substeps, clipped):
        seen["cb"] = callback
        orig(self, callback, n_samples, substeps, clipped)
        seen["n"] = n_samples

    monkeypatch.setattr(atls.sim.plant.Plant, "run", spy)
    res = run(prepare(e), e.run("filter"), plant_loop="Python")
    # installed for the first of the period's ten RK4 steps: 4 calls, one of them a sample
    assert seen["cb"].calls == 4 * seen["n"]
    assert seen["cb"].k == seen["n"] == res.log.length
    assert mujoco.get_mjcb_control() is None


def test_samples_are_taken_at_exactly_k_T(experiment, monkeypatch):
    """The scaler gets the sampling instant t_k = k T, the one the log records, not MuJoCo's
    accumulated data.time.

    data.time is a sum of physics steps and drifts from k T by rounding (about 2e-13 s
    after 2 s with h = 1e-4, 2e-12 s with h = 5e-5); at a break of the time-law, such
    as t = 2 s and t = 6 s of (32), that rounding picks the segment, so the reference
    would depend on the physics timestep (see test_plant's no_filter convergence), and
    the logged t = k T would not be the time at which r, rdot, xddot were evaluated.
    """
    orig = atls.sim.plant.Plant.run
    for h in (1e-4, 5e-5):
        seen = {}

        def spy(self, callback, *args):
            seen["scaler"] = callback.scaler = _CountingScaler(callback.scaler, self.data)
            return orig(self, callback, *args)

        monkeypatch.setattr(atls.sim.plant.Plant, "run", spy)
        e = dataclasses.replace(experiment, duration=2.5, timestep=h)
        res = run(prepare(e), e.run("no_filter"), plant_loop="Python")
        k = np.arange(res.log.length)
        t_scaler = np.array([s[1] for s in seen["scaler"].samples])
        print(f"\nh = {h}: largest |t_scaler - k T| = {np.abs(t_scaler - k * e.sample_time).max():.2e} s, "
              f"largest |log.t - k T| = {np.abs(res.log.t - k * e.sample_time).max():.2e} s")
        np.testing.assert_array_equal(res.log.t, k * e.sample_time)
        np.testing.assert_array_equal(t_scaler, res.log.t)
        # the logged reference is the time-law at the logged time
        law = [seen["scaler"].inner.timelaw.evaluate(t) for t in res.log.t]
        np.testing.assert_array_equal(res.log.r, [v[0] for v in law])
        np.testing.assert_array_equal(res.log.xddot, [v[2] for v in law])
        # right-continuous at 2 s: the sample at t = 2 s uses the second segment (rddot = 0)
        assert res.log.xddot[2000] == 0.0


# --- ComputedTorque -------------------------------------------------------------


@pytest.fixture(scope="module")
def robot():
    return load_robot(REPO_ROOT / "models" / "cartesian_planar.xml")


def _ref(path, rng):
    g, out = np.zeros((3, path.n)), np.zeros((3, path.n))
    return joint_reference(path, rng.uniform(0, 6.3), rng.uniform(0, 1), rng.uniform(-2, 2), g, out).copy()


def test_zero_error_command_is_inverse_dynamics(robot):
    ct = ComputedTorque(InverseDynamics(robot), robot.limits, [200.0, 200.0], [60.0, 60.0])
    dyn = InverseDynamics(robot)
    path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
    m = robot.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(8)
    for _ in range(50):
        ref = _ref(path, rng)
        tau = ct.command(ref, ref[0].copy(), ref[1].copy())
        np.testing.assert_allclose(tau, dyn.tau(ref[0], ref[1], ref[2]), rtol=0, atol=1e-12)
        # and MuJoCo's H qddot_d + F qdot_d at q_d
        d.qpos[:], d.qvel[:] = ref[0], ref[1]
        mujoco.mj_forward(m, d)
        H = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, H)
        np.testing.assert_allclose(tau, H @ ref[2] + d.qfrc_bias - d.qfrc_damper, rtol=0, atol=1e-12)


def test_feedback_terms(robot):
    kp, kv = np.array([200.0, 150.0]), np.array([60.0, 40.0])
    ct = ComputedTorque(InverseDynamics(robot), robot.limits, kp, kv)
    dyn = InverseDynamics(robot)
    path = Ellipse([0.4, 0.0], [-0.4, 0.0], [0.0, 0.8])
    rng = np.random.default_rng(9)
    for _ in range(50):
        ref = _ref(path, rng)
        q = ref[0] + rng.uniform(-0.1, 0.1, 2)
        qdot = ref[1] + rng.uniform(-0.5, 0.5, 2)
        want = dyn.tau(ref[0], ref[1], ref[2]) + kp * (ref[0] - q) + kv * (ref[1] - qdot)
        np.testing.assert_allclose(ct.command(ref, q, qdot), want, rtol=1e-13, atol=1e-12)


def test_saturation_clips_to_the_bounds(robot):
    lim = dataclasses.replace(robot.limits, tau_min=np.array([-5.0, -15.0]), tau_max=np.array([15.0, 7.0]))
    ct = ComputedTorque(InverseDynamics(robot), lim, [200.0, 200.0], [60.0, 60.0])
    rng = np.random.default_rng(10)
    for cmd in rng.uniform(-40, 40, (200, 2)):
        out = ct.saturated(cmd)
        np.testing.assert_array_equal(out, np.clip(cmd, lim.tau_min, lim.tau_max))
        inside = (cmd >= lim.tau_min) & (cmd <= lim.tau_max)
        np.testing.assert_array_equal(out[inside], cmd[inside])
    off = ComputedTorque(InverseDynamics(robot), lim, [200.0, 200.0], [60.0, 60.0], saturate=False)
    cmd = np.array([100.0, -100.0])
    np.testing.assert_array_equal(off.saturated(cmd), cmd)


def test_applied_torque_equals_saturated_command(robot):
    """MuJoCo's qfrc_actuator after a step is the saturated command, under RK4 and Euler."""
    ct = ComputedTorque(InverseDynamics(robot), robot.limits, [200.0, 200.0], [60.0, 60.0])
    rng = np.random.default_rng(12)
    for integrator in ("RK4", "EULER"):
        r = load_robot(robot.model_path, integrator=integrator)
        m = r.mj_model
        d = mujoco.MjData(m)
        for cmd in rng.uniform(-40, 40, (100, 2)):
            d.qpos[:] = rng.uniform(-0.5, 0.5, 2)
            d.qvel[:] = rng.uniform(-0.5, 0.5, 2)
            tau = ct.saturated(cmd).copy()
            d.ctrl[:] = tau
            mujoco.mj_step(m, d)
            np.testing.assert_allclose(d.qfrc_actuator, tau, rtol=0, atol=1e-12)
            assert np.all(np.abs(d.qfrc_actuator) <= 15.0)


def test_callback_maps_torques_through_gears_and_actuator_order(experiment, tmp_path, monkeypatch):
    """Motors declared in reverse order with gear 2: ctrl[a] = tau[j] / gear, applied torque = tau."""
    text = (REPO_ROOT / "models" / "cartesian_planar.xml").read_text()
    old = ('<motor name="tau1" joint="q1" ctrlrange="-15 15" forcerange="-15 15"/>\n'
           '    <motor name="tau2" joint="q2" ctrlrange="-15 15" forcerange="-15 15"/>')
    assert old in text
    new = ('<motor name="tau2" joint="q2" gear="2" ctrlrange="-7.5 7.5"/>\n'
           '    <motor name="tau1" joint="q1" gear="2" ctrlrange="-7.5 7.5"/>')
    p = tmp_path / "geared.xml"
    p.write_text(text.replace(old, new))
    e = dataclasses.replace(experiment, model=str(p), limits={"tau_max": (15.0, 15.0)},
                            **_fast_no_filter(experiment))
    rec = _Recorder()
    monkeypatch.setattr(atls.sim.plant.Plant, "run", lambda self, *a: rec(self, *a))
    res = run(prepare(dataclasses.replace(e, duration=DURATION)), e.run("no_filter"), plant_loop="Python")
    n, s = rec.n_samples, rec.substeps
    tau = res.log.tau
    assert np.any(np.abs(tau) == 15.0)  # saturated samples included
    ctrl = rec.ctrl.reshape(n, s, 2)[:, 0, :]
    np.testing.assert_allclose(ctrl[:, 0], tau[:, 1] / 2.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl[:, 1], tau[:, 0] / 2.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.qfrc_actuator.reshape(n, s, 2),
                               np.repeat(tau[:, None, :], s, axis=1), rtol=0, atol=1e-12)
