"""The object-first API (:mod:`atls.experiment.build`, on :mod:`atls.api`): an experiment built from
Python objects is the experiment its TOML file gives, runs to the very same metrics, and a bad
argument is an atls error naming the builder and the argument."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from atls import api
from atls.core.errors import ConfigError, UsageError

WAYPOINTS = [[-1.4, 0.6], [-0.3, 1.1], [0.6, 0.4], [1.2, -0.4]]


def planar_2r_spline(**changes) -> api.Experiment:
    """experiments/planar_2r_spline.toml, from objects only."""
    args = dict(
        description="Planar 2R arm with gravity on a joint spline, too demanding a trapezoidal time-law",
        duration=3.0, sample_time=1e-3,
        robot=api.robot("planar_2r"),
        controller=api.controller(kp=[400.0, 100.0], kv=[80.0, 20.0]),
        path=api.path("joint_spline", waypoints=WAYPOINTS, x_end=1.0, bc="clamped"),
        timelaw=api.timelaw("trapezoidal", end=1.0, velocity=2.0, accel=10.0),
        runs=[api.run_spec("no_filter", "none"), api.run_spec("filter", "atls"),
              api.run_spec("filter_noise", "atls", noise=api.noise("uniform", q_pp=2e-3, qdot_pp=2e-2, seed=1))],
    )
    args.update(changes)
    return api.experiment("planar_2r_spline", **args)


def test_the_objects_make_the_experiment_the_file_makes():
    built, loaded = planar_2r_spline(), api.load("planar_2r_spline")
    differ = [f.name for f in dataclasses.fields(api.Experiment)
              if f.compare and f.name != "source" and getattr(built, f.name) != getattr(loaded, f.name)]
    assert differ == []
    assert built.runs[1].options == {"torque_margin": 0.0, "compensated": True}  # the defaults filled in


@pytest.mark.slow
def test_the_runs_give_the_metrics_of_the_file_exactly():
    built = api.run_all(api.prepare(planar_2r_spline()))
    loaded = api.run_all(api.prepare(api.load("planar_2r_spline")))
    assert [r.spec.name for r in built] == ["no_filter", "filter", "filter_noise"]
    for b, lo in zip(built, loaded):
        assert b.metrics == lo.metrics, b.spec.name
    assert built[1].metrics.t_complete is not None and built[0].metrics.torque_excess > 0


def test_an_object_experiment_takes_overrides_and_options():
    e = planar_2r_spline(duration=0.05, runs=[api.run_spec("margin", "atls", torque_margin=0.1, mass_scale=1.2)])
    assert e.run("margin").options["torque_margin"] == 0.1 and e.run("margin").mass_scale == 1.2
    longer = api.override(e, {"experiment.duration": 0.5})  # the config behind it is kept
    assert longer.duration == 0.5 and longer.runs == e.runs
    with pytest.warns(UserWarning, match="ends before the time-law does"):
        result = api.run(api.prepare(e), "margin")
    assert result.metrics.samples == 51


CASES = [
    ("robot-model", lambda: api.robot("nosuch"), ConfigError, "atls.api.robot: model: model 'nosuch' not found"),
    ("robot-tau_max", lambda: api.robot("planar_2r", tau_max=[80.0, -1.0]), ConfigError,
     "atls.api.robot: tau_max: every entry must be > 0"),
    ("robot-tau_min", lambda: api.robot("planar_2r", tau_min=[1.0, 1.0]), ConfigError,
     "atls.api.robot: tau_min: every entry must be < 0"),
    ("plant-integrator", lambda: api.plant(integrator="leapfrog"), ConfigError,
     "atls.api.plant: integrator: must be one of"),
    ("plant-timestep", lambda: api.plant(timestep=0.0), ConfigError, "atls.api.plant: timestep: must be > 0"),
    ("controller-kv", lambda: api.controller(kp=[1.0, 2.0], kv=[1.0]), ConfigError,
     "atls.api.controller: kv: kp has 2 entries, kv has 1"),
    ("controller-kp", lambda: api.controller(kp=[0.0], kv=[1.0]), ConfigError,
     "atls.api.controller: kp: every entry must be > 0"),
    ("path-kind", lambda: api.path("zigzag"), ConfigError, "atls.api.path: kind:"),
    ("path-missing", lambda: api.path("joint_spline", x_end=1.0), ConfigError,
     "atls.api.path: waypoints: missing value"),
    ("path-param", lambda: api.path("joint_spline", waypoints=WAYPOINTS, x_end=float("inf")), ConfigError,
     "atls.api.path: x_end: must be a finite number"),
    ("path-unknown", lambda: api.path("joint_spline", waypoints=WAYPOINTS, speed=1.0), ConfigError,
     "atls.api.path: speed: unknown key"),
    ("timelaw-param", lambda: api.timelaw("trapezoidal", end=1.0, velocity="fast", accel=1.0), ConfigError,
     "atls.api.timelaw: velocity:"),
    ("noise-q_pp", lambda: api.noise(q_pp=-1.0), ConfigError, "atls.api.noise: q_pp: must be >= 0"),
    ("noise-kind", lambda: api.noise("pink"), ConfigError, "atls.api.noise: kind: must be 'uniform' or 'gaussian'"),
    ("run-scaler", lambda: api.run_spec("a", "nosuch"), ConfigError, "atls.api.run_spec: scaler:"),
    ("run-option", lambda: api.run_spec("a", "atls", torque_margin="x"), ConfigError,
     "atls.api.run_spec: options.torque_margin:"),
    ("run-name", lambda: api.run_spec("a b", "none"), ConfigError, "atls.api.run_spec: name: must be 1-100"),
    ("run-mass_scale", lambda: api.run_spec("a", "none", mass_scale=0.0), ConfigError,
     "atls.api.run_spec: mass_scale: must be > 0"),
    ("experiment-duration", lambda: planar_2r_spline(duration=-1.0), ConfigError,
     "atls.api.experiment: duration: must be > 0"),
    ("experiment-name", lambda: api.experiment("a/b", **_args()), ConfigError,
     "atls.api.experiment: name: must be 1-100"),
    ("experiment-runs-empty", lambda: planar_2r_spline(runs=[]), ConfigError,
     "atls.api.experiment: runs: missing"),
    ("experiment-runs-twice", lambda: planar_2r_spline(runs=[api.run_spec("a", "none")] * 2), ConfigError,
     "atls.api.experiment: runs[1].name: duplicate run name 'a'"),
    ("experiment-runs-type", lambda: planar_2r_spline(runs=api.run_spec("a", "none")), UsageError,
     "atls.api.experiment: runs: must be a list of RunSpec"),
    ("experiment-robot-type", lambda: planar_2r_spline(robot="planar_2r"), UsageError,
     "atls.api.experiment: robot: must be what atls.api.robot gives"),
    ("experiment-path-type", lambda: planar_2r_spline(path={"kind": "joint_spline"}), UsageError,
     "atls.api.experiment: path: must be what atls.api.path gives"),
]


def _args() -> dict:
    e = planar_2r_spline()
    return dict(duration=e.duration, robot=api.robot("planar_2r"), controller=api.controller(list(e.kp), list(e.kv)),
                path=e.path, timelaw=e.timelaw, runs=list(e.runs))


@pytest.mark.parametrize("call,error,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_argument_names_the_builder_and_the_argument(call, error, words):
    with pytest.raises(error) as info:
        call()
    assert words in str(info.value)


def test_what_needs_the_model_names_the_config_key_at_prepare():
    e = planar_2r_spline(robot=api.robot("planar_2r", tau_max=[1.0, 1.0]))  # cannot hold itself up
    with pytest.raises(ConfigError, match=r"atls.api.experiment: robot.tau_max: the arm cannot hold itself"):
        api.prepare(e)


def test_import_atls_core_loads_no_simulator_and_atls_exports_lazily():
    code = ("import sys, atls, atls.core, atls.core.filter, atls.core.paths\n"
            "heavy = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'pinocchio', 'rerun')\n"
            "         or m.startswith(('atls.sim', 'atls.experiment', 'atls.api'))]\n"
            "assert heavy == [], heavy\n"
            "assert atls.api.experiment is not None and atls.RunMetrics.__name__ == 'RunMetrics'\n"
            "assert atls.Experiment is atls.api.Experiment\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
