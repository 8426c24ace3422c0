"""The plant: velocity saturation (7), the integrator step, and no callback left behind."""

from __future__ import annotations

from pathlib import Path

import dataclasses

import mujoco
import numpy as np
import pytest

from atls import scalers
from atls.experiment.config import load_experiment
from atls.experiment.spec import KindSpec, RunSpec
from atls.sim.plant import Plant, actuator_map, constraint_free
from atls.sim.robots import load_robot
from atls.experiment.prepare import prepare
from atls.experiment.run import run
from atls.experiment.summary import summary_row

REPO_ROOT = Path(__file__).resolve().parents[1]

MODEL = REPO_ROOT / "models" / "cartesian_planar.xml"
QDOT_MAX = np.array([0.1, 0.2])


@pytest.fixture(scope="module")
def experiment():
    return load_experiment("paper_cartesian")


class ConstantTorque:
    """A control callback that writes a constant torque and records the velocity at each step start."""

    def __init__(self, robot, tau):
        self.tau = np.asarray(tau, dtype=float)
        self.clock = robot.clock_adr
        self.qvel_at_start = []
        self.calls = 0

    def __call__(self, m, d):
        self.calls += 1
        if d.sensordata[self.clock] == d.time:  # the real state, not an RK4 stage
            self.qvel_at_start.append(d.qvel.copy())
        d.ctrl[:] = self.tau


def _plant(integrator="RK4", saturate=True):
    robot = load_robot(MODEL, qdot_max=QDOT_MAX.tolist(), integrator=integrator)
    plant = Plant(robot, saturate_velocity=saturate)
    plant.reset(np.zeros(2))
    return robot, plant


@pytest.mark.parametrize("integrator", ["RK4", "EULER"])
def test_velocity_never_exceeds_its_bound(integrator):
    n_steps = 3000  # 0.3 s: joint 2 saturates after about 0.05 s, joint 1 after about 0.19 s
    robot, plant = _plant(integrator)
    cb = ConstantTorque(robot, [-15.0, 15.0])
    clipped = np.zeros(n_steps, dtype=np.int32)
    plant.run(cb, n_steps, 1, clipped)  # one step per period: the callback sees every step start (the reference loop)
    assert mujoco.get_mjcb_control() is None
    v = np.array(cb.qvel_at_start[1:] + [plant.data.qvel.copy()])  # the velocity after each step
    assert v.shape == (n_steps, 2)
    assert np.all(v <= QDOT_MAX) and np.all(v >= -QDOT_MAX)
    # both joints reach their bounds exactly and stay there
    assert v[-1].tolist() == [-0.1, 0.2]
    # the unsaturated plant: same trajectory until a velocity first leaves its range
    robot_u, free = _plant(integrator, saturate=False)
    cb_u = ConstantTorque(robot_u, [-15.0, 15.0])
    clipped_u = np.zeros(n_steps, dtype=np.int32)
    free.run(cb_u, n_steps, 1, clipped_u)
    vu = np.array(cb_u.qvel_at_start[1:] + [free.data.qvel.copy()])
    assert not clipped_u.any()
    assert vu[-1, 1] > 0.5  # without saturation joint 2 keeps accelerating
    first = int(np.argmax(np.any(np.abs(vu) > QDOT_MAX, axis=1)))
    np.testing.assert_array_equal(v[:first], vu[:first])
    # after joint 2 first hits its bound, every step is clipped (the torque keeps pushing)
    assert not clipped[:first].any()
    assert np.all(clipped[first:] == 1)
    # the saturated joint 2 sits at its bound from there on; joint 1 keeps integrating freely
    assert np.all(v[first:, 1] == 0.2)
    assert abs(first * plant.h - 3.88 * 0.2 / 15.0) < 1e-3  # t = m2 qdot_max / tau


def test_clipped_counts_per_period():
    robot, plant = _plant()
    cb = ConstantTorque(robot, [15.0, -15.0])
    n_samples, substeps = 300, 10
    clipped = np.zeros(n_samples, dtype=np.int32)
    plant.run(cb, n_samples, substeps, clipped)
    assert np.all((clipped >= 0) & (clipped <= substeps))
    # the same, one step per period
    robot1, plant1 = _plant()
    clipped1 = np.zeros(n_samples * substeps, dtype=np.int32)
    plant1.run(ConstantTorque(robot1, [15.0, -15.0]), n_samples * substeps, 1, clipped1)
    np.testing.assert_array_equal(clipped, clipped1.reshape(n_samples, substeps).sum(axis=1))
    assert clipped.sum() > 0 and clipped[-1] == substeps
    np.testing.assert_array_equal(plant.data.qvel, [0.1, -0.2])
    np.testing.assert_array_equal(plant.data.qpos, plant1.data.qpos)
    # the callback ran once per period (4 calls, one RK4 step each)
    assert cb.calls == 4 * n_samples


def test_run_counts_velocity_saturation(experiment):
    tl = experiment.timelaw
    e = dataclasses.replace(experiment, duration=0.3, timelaw=KindSpec(tl.kind, {**tl.params, "time_scale": 0.1}))
    res = run(prepare(e), e.run("no_filter"))
    assert res.log.vel_clipped.sum() > 0
    assert res.metrics.velocity_saturation_s == pytest.approx(res.log.vel_clipped.sum() * 1e-4)
    assert np.all(np.abs(res.log.qdot) <= 0.65)
    off = run(prepare(dataclasses.replace(e, velocity_saturation=False)), e.run("no_filter"))
    assert off.metrics.velocity_saturation_s == 0.0
    assert np.abs(off.log.qdot).max() > 0.65


def test_actuator_map(tmp_path):
    robot = load_robot(MODEL)
    joints, gears = actuator_map(robot.mj_model)
    assert joints.tolist() == [0, 1] and gears.tolist() == [1.0, 1.0]
    text = MODEL.read_text().replace('<motor name="tau2" joint="q2" ctrlrange="-15 15" forcerange="-15 15"/>', "")
    p = tmp_path / "one_motor.xml"
    p.write_text(text)
    with pytest.raises(ValueError):
        actuator_map(load_robot(p, tau_max=[15.0, 15.0]).mj_model)


def _compare_timesteps(experiment, name, duration=3.0, steps=(1e-4, 5e-5)):
    out = {}
    for h in steps:
        e = dataclasses.replace(experiment, duration=duration, timestep=h)
        out[h] = run(prepare(e), e.run(name))
    a, b = (out[h] for h in steps)
    assert a.log.length == b.log.length == round(duration / 1e-3) + 1
    diff = {
        "e_max": abs(a.metrics.e_max - b.metrics.e_max),
        "q": np.abs(a.log.q - b.log.q).max(),
        "qdot": np.abs(a.log.qdot - b.log.qdot).max(),
        "x": np.abs(a.log.x - b.log.x).max(),
        "tau": np.abs(a.log.tau - b.log.tau).max(),
    }
    print(f"\n{name}, {duration} s, h = {steps[0]} vs {steps[1]}: e_max {a.metrics.e_max:.10e} vs "
          f"{b.metrics.e_max:.10e}; largest differences " + ", ".join(f"{k} {v:.2e}" for k, v in diff.items()))
    return a, b, diff


def test_rk4_at_1e4_is_converged_filter_run(experiment):
    """The paper's 'filter' run over 3 s at h = 1e-4 and 5e-5.

    Observed on this machine: q and x agree to about 1e-12 (m, rad), e_max (about
    4.2e-5 m) to a few 1e-16 m, tau to about 1e-7 N.  The torque is held constant
    over each 1 ms period and the plant is linear, so RK4's local error is tiny;
    the tolerances below (1e-9 m, 1e-6 relative on e_max, 1e-4 N) keep a factor
    of about 1000 over what was observed, and are still far below any figure the
    benchmark reports (e_max 1.8e-4 m, its error band).
    """
    a, b, diff = _compare_timesteps(experiment, "filter")
    assert a.metrics.e_max == pytest.approx(b.metrics.e_max, rel=1e-6)
    assert diff["q"] < 1e-9
    assert diff["qdot"] < 1e-8
    assert diff["x"] < 1e-9
    assert diff["tau"] < 1e-4
    assert a.metrics.torque_saturation_s == b.metrics.torque_saturation_s
    assert a.metrics.velocity_saturation_s == b.metrics.velocity_saturation_s


def test_rk4_at_1e4_is_converged_no_filter_run(experiment):
    """The same check on the 'no_filter' run, which feeds rddot(t) of (32) to the controller.

    rddot jumps from pi/6 to 0 at t = 2 s.  The sample at t = 2 s must see one side
    of the jump whatever the physics timestep; today it reads MuJoCo's accumulated
    data.time (1.9999999999998 with h = 1e-4, 2.000000000002 with h = 5e-5), so the
    two runs differ by a 5 N torque sample and e_max over 3 s by 50 %.
    """
    a, b, diff = _compare_timesteps(experiment, "no_filter")
    assert a.metrics.e_max == pytest.approx(b.metrics.e_max, rel=1e-6)
    assert diff["tau"] < 1e-4
    assert diff["q"] < 1e-9


# --- the callback is uninstalled whatever happens ------------------------------


class Boom(RuntimeError):
    pass


def _raising_scaler(at_sample):
    from atls.scalers.none import NoScaler

    def factory(context, options):
        inner = NoScaler(context, options)

        class Raising:
            name = "test_raising"

            def reset(self):
                inner.reset()

            def sample(self, k, t, q, qdot):
                if k == at_sample:
                    raise Boom(f"scaler failed at sample {k}")
                return inner.sample(k, t, q, qdot)

        return Raising()

    return factory


@pytest.mark.parametrize("loop", ["Python", None])  # None: the default, compiled where built
@pytest.mark.parametrize("at_sample", [0, 37])
@pytest.mark.parametrize("integrator", ["RK4", "EULER"])
def test_callback_uninstalled_when_the_scaler_raises(experiment, monkeypatch, at_sample, integrator, loop):
    scalers.register("test_raising")(_raising_scaler(at_sample))
    e = dataclasses.replace(experiment, duration=0.1, integrator=integrator)
    assert mujoco.get_mjcb_control() is None
    try:
        with pytest.raises(Boom, match=f"sample {at_sample}"):
            run(prepare(e), RunSpec("boom", "test_raising"), plant_loop=loop)
    finally:
        scalers.REGISTRY.discard("test_raising")
    assert mujoco.get_mjcb_control() is None
    # and the next run is unaffected
    res = run(prepare(e), e.run("no_filter"), plant_loop=loop)
    assert res.log.length == 101
    assert mujoco.get_mjcb_control() is None


def test_callback_uninstalled_when_the_callback_raises_in_plant_run():
    robot, plant = _plant()

    def bad(m, d):
        raise Boom("inside the callback")

    with pytest.raises(Boom):
        plant.run(bad, 10, 10, np.zeros(10, dtype=np.int32))
    assert mujoco.get_mjcb_control() is None


# MuJoCo's constraint stage, skipped where it is idle (atls.sim.plant.constraint_free)

_TWO_BODIES = """<mujoco><compiler autolimits="true"/><option timestep="1e-3">{flags}</option><worldbody>
<body><joint name="a" type="slide" axis="1 0 0"{joint}/><geom name="g1" type="box" size=".1 .1 .1"{geom}/></body>
<body pos="0 0 .15"><joint name="b" type="slide" axis="0 1 0"/><geom name="g2" type="sphere" size=".1"{geom}/></body>
</worldbody>{extra}<actuator><motor joint="a"/><motor joint="b"/></actuator></mujoco>"""

NO_CONTACT = '<flag contact="disable"/>'
IDLE_CASES = {  # name: (format fields, constraint_free)
    "contact possible": ({}, False),
    "contact disabled": ({"flags": NO_CONTACT}, True),
    "no contact bits": ({"geom": ' contype="0" conaffinity="0"'}, True),
    "bits that never match": ({"geom": ' contype="1" conaffinity="0"'}, True),
    "an explicit pair": ({"geom": ' contype="0" conaffinity="0"', "extra": '<contact><pair geom1="g1" geom2="g2"/></contact>'},
                         False),
    "a joint limit": ({"flags": NO_CONTACT, "joint": ' range="-.1 .1"'}, False),
    "a joint limit, limits disabled": ({"flags": '<flag contact="disable" limit="disable"/>', "joint": ' range="-.1 .1"'},
                                       True),
    "friction loss": ({"flags": NO_CONTACT, "joint": ' frictionloss="0.5"'}, False),
    "an equality": ({"flags": NO_CONTACT, "extra": '<equality><joint joint1="a" joint2="b"/></equality>'}, False),
    "constraints disabled": ({"flags": '<flag constraint="disable"/>', "joint": ' range="-.1 .1"'}, True),
}


def _two_bodies(flags="", joint="", geom="", extra="") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(_TWO_BODIES.format(flags=flags, joint=joint, geom=geom, extra=extra))


@pytest.mark.parametrize("case", IDLE_CASES)
def test_constraint_free_against_the_rows_mujoco_makes(case):
    """The rule against MuJoCo itself, whole pipeline on: where it says idle, no state of 400 random
    ones (positions, velocities, torques) makes a constraint row; where it says not, one does."""
    fields, free = IDLE_CASES[case]
    m = _two_bodies(**fields)
    assert constraint_free(m) is free
    d, rng = mujoco.MjData(m), np.random.default_rng(3)
    rows = 0
    for _ in range(400):
        d.qpos[:], d.qvel[:], d.ctrl[:] = rng.uniform(-0.3, 0.3, 2), rng.normal(size=2), rng.normal(size=2)
        mujoco.mj_step(m, d)
        rows = max(rows, d.nefc)
    assert (rows == 0) is free


def test_the_paper_robot_skips_the_constraint_stage_and_arms_with_limits_do_not():
    robot, plant = _plant()
    assert plant.skipped_stages == ("constraint",)
    assert Plant(robot, lean_stages=False).skipped_stages == ()
    arm = prepare(load_experiment("planar_2r_too_fast"), build_scalers=False).robot
    assert arm.mj_model.jnt_limited.any() and Plant(arm).skipped_stages == ()


@pytest.mark.parametrize("loop", ["Python", None])
def test_the_model_keeps_its_flags_after_a_run_and_after_an_error(loop):
    robot, plant = _plant()
    flags = int(robot.mj_model.opt.disableflags)
    seen = []

    def look(m, d):
        seen.append(int(m.opt.disableflags))
        if len(seen) == 3:
            raise Boom("third sample")

    with pytest.raises(Boom):
        if loop == "Python":
            plant.run(look, 5, 10, np.zeros(5, dtype=np.int32))
        else:
            plant.run_compiled(lambda: look(plant.model, plant.data), 5, 10, np.zeros(5, dtype=np.int32))
    assert set(seen) == {flags | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)}
    assert int(robot.mj_model.opt.disableflags) == flags


@pytest.mark.parametrize("loop", ["Python", None])
def test_skipping_the_idle_stage_changes_no_bit(experiment, loop):
    """Every run of the paper's experiment (noise included), 2 s: the log, the clip counts and the
    metrics with the constraint stage skipped and with MuJoCo's whole pipeline, bit for bit."""
    p = prepare(dataclasses.replace(experiment, duration=2.0))
    for spec in p.experiment.runs:
        lean = run(p, spec, plant_loop=loop)
        whole = run(p, spec, plant_loop=loop, lean_stages=False)
        assert (lean.plant_skipped, whole.plant_skipped) == (("constraint",), ())
        assert lean.log.table.tobytes() == whole.log.table.tobytes()
        assert lean.log.clipped_steps.tobytes() == whole.log.clipped_steps.tobytes()
        assert np.array(list(lean.metrics.as_dict().values()), dtype=float).tobytes() == \
            np.array(list(whole.metrics.as_dict().values()), dtype=float).tobytes()
        assert summary_row(lean)["plant_skipped"] == ["constraint"] and summary_row(whole)["plant_skipped"] == []
