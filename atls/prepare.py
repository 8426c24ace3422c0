"""Preparing an experiment: build its robot, path, time-law and scalers once, and check them.

``prepare(experiment) -> Prepared`` is the step between the config (pure data)
and the runs: it loads the robot (MuJoCo for the plant, Pinocchio for the KBE
and the controller), builds the path and the time-law, and each run's scaler
with its own dynamics model; and it checks what needs the model:

* the limits fit the model's joints and can hold (finite torque bounds, signs);
* the physics timestep divides the sample time;
* the path has one coordinate per joint and the arm can hold itself against
  gravity at every point of it (else ``U^+ <= 0`` or ``U^- >= 0`` there and no
  scaler helps);
* the time-law runs forwards from ``x_start`` to ``x_end``;
* every run's scaler can be built for this robot, path and limits (TOPP-RA
  finds a profile, the look-ahead a controllable velocity).

Each failure is one :class:`~atls.errors.ConfigError` naming the config file
and the key (a :class:`~atls.errors.ModelError` for the model itself), whatever
the library underneath raised.  ``run``, ``compare`` and ``sweep`` all take a
:class:`Prepared`; a sweep's variants share one robot per limit variant and
one built scaler per distinct (scaler, options, model mismatch, gains).
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from atls import data, scalers
from atls.config import Experiment, KindSpec, RunSpec
from atls.errors import ConfigError, GainWarning, ModelError, last_line
from atls.paths import KINDS as PATH_KINDS
from atls.paths import Path as PathCurve
from atls.robots import InverseDynamics, LimitsError, Robot, load_robot
from atls.timelaws import KINDS as TIMELAW_KINDS
from atls.timelaws import TimeLaw

__all__ = ["Prepared", "BuiltScaler", "prepare", "load_experiment_robot", "build_kind", "model_path"]


@dataclass
class BuiltScaler:
    """A run's scaler, the dynamics model it and the controller use, its effective options."""

    scaler: scalers.Scaler
    dynamics: InverseDynamics
    options: dict[str, Any]


@dataclass
class Prepared:
    """An experiment ready to run: robot, path, time-law, and the scalers of its runs."""

    experiment: Experiment
    robot: Robot
    path: PathCurve
    timelaw: TimeLaw
    _built: dict[tuple, BuiltScaler] = field(default_factory=dict, repr=False)
    warnings: list[str] = field(default_factory=list)
    """What the checks found that does not stop the runs (unstable or badly damped gains)."""

    @property
    def n_samples(self) -> int:
        return self.experiment.n_samples

    @property
    def substeps(self) -> int:
        return int(round(self.experiment.sample_time / self.robot.mj_model.opt.timestep))

    def context(self, dynamics: InverseDynamics) -> scalers.ScalerContext:
        e = self.experiment
        return scalers.ScalerContext(
            robot=self.robot, dynamics=dynamics, path=self.path, timelaw=self.timelaw,
            limits=self.robot.limits, kp=np.array(e.kp), kv=np.array(e.kv), T=e.sample_time,
            duration=e.duration,
        )

    def scaler(self, spec: RunSpec) -> BuiltScaler:
        """The scaler of ``spec``, built on first use (a scaler serves every run with the same
        scaler, options, model mismatch and gains; each run resets it)."""
        e = self.experiment
        key = (spec.scaler, json.dumps(spec.options, sort_keys=True, default=str), spec.mass_scale,
               spec.friction_scale, e.kp, e.kv)
        built = self._built.get(key)
        if built is None:
            dynamics = InverseDynamics(self.robot, spec.mass_scale, spec.friction_scale)
            options = scalers.effective(spec.scaler, spec.options)
            built = BuiltScaler(scalers.build(spec.scaler, self.context(dynamics), options), dynamics, options)
            self._built[key] = built
        return built

    def variant(self, experiment: Experiment) -> "Prepared":
        """The same robot, path and time-law for ``experiment`` (other gains or runs; the same
        model, limits, path and time-law), sharing the scalers built so far."""
        return Prepared(experiment, self.robot, self.path, self.timelaw, self._built, self.warnings)


def model_path(ref: str) -> Path:
    """The file of a model reference: a built-in model's name, ``example-robot-data:...`` (the
    installed URDF; :class:`FileNotFoundError` where it is not installed), or a path."""
    from atls import robot_data

    if ref.startswith(robot_data.PREFIX):
        return robot_data.resolve(ref)[0]
    builtin = data.model_file(ref)
    return builtin if builtin is not None and not Path(ref).is_file() else Path(ref)


def _load_arguments(e: Experiment) -> tuple[Path, dict[str, Any]]:
    """The model file and the keyword arguments of :func:`~atls.robots.load_robot` for ``e``: its
    limit overrides, its plant options and, for a URDF, the welds and the tool frame (an alias's own
    first, then the config's) and the effort / velocity overrides by joint name."""
    from atls import robot_data

    path = model_path(e.model)
    kwargs: dict[str, Any] = {k: list(v) for k, v in e.limits.items()}
    kwargs.update(timestep=e.timestep, integrator=e.integrator)
    if robot_data.is_urdf_reference(e.model):
        alias = robot_data.resolve(e.model)[1] if e.model.startswith(robot_data.PREFIX) else None
        welded = alias.fixed_joints if alias else ()
        kwargs["fixed_joints"] = welded + tuple(j for j in e.urdf.fixed_joints if j not in welded)
        kwargs["tool_frame"] = e.urdf.tool_frame or (alias.tool_frame if alias else None)
        for k, given in (("effort", e.urdf.effort), ("velocity", e.urdf.velocity)):
            if given:
                kwargs[k] = dict(given)
    return path, kwargs


def load_experiment_robot(e: Experiment) -> Robot:
    """The robot of ``e`` with its limit overrides, checked; errors name ``robot.*`` keys.

    Loading checks the model itself (:func:`atls.robots.load_robot`): a model whose actuators are
    not plain torque motors, or that MuJoCo and Pinocchio read differently, is a
    :class:`ModelError` on ``robot.model``; ``robot.consistency`` holds how far they differ.
    """
    from atls.model_checks import ActuatorError, ModelMismatchError
    from atls.urdf import UrdfError

    file = e.source
    try:
        path, kwargs = _load_arguments(e)
    except (OSError, ValueError) as exc:  # an example-robot-data file that is not installed
        raise ModelError(file, "robot.model", f"cannot load {e.model}: {last_line(exc)}") from None
    try:
        robot = load_robot(path, **kwargs)
    except LimitsError as exc:
        raise ConfigError(file, f"robot.{exc.key}", exc.message) from None
    except UrdfError as exc:
        error = ModelError if exc.key == "model" else ConfigError
        raise error(file, f"robot.{exc.key}", last_line(exc)) from None
    except (ActuatorError, ModelMismatchError) as exc:
        raise ModelError(file, "robot.model", f"{path}: {last_line(exc)}") from None
    except Exception as exc:  # MuJoCo's and Pinocchio's parse errors alike
        raise ModelError(file, "robot.model", f"cannot load {e.model}: {last_line(exc)}") from None
    n = robot.n
    for k, v in (("kp", e.kp), ("kv", e.kv)):
        if len(v) != n:
            raise ConfigError(file, f"controller.{k}", f"has {len(v)} entries, the model has {n} joints")
    problems = robot.limits.problems()
    if problems:
        key = "robot.tau_max" if "tau" in problems[0] else "robot.qdot_max"
        raise ConfigError(file, key, "limits cannot hold: " + "; ".join(problems)
                          + " (set them in [robot] when the model has none)")
    h = float(robot.mj_model.opt.timestep)
    ratio = e.sample_time / h
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ConfigError(file, "plant.timestep", f"{h} must divide experiment.sample_time ({e.sample_time})")
    return robot


def build_kind(file: Path | str, key: str, registry, spec: KindSpec, robot: Robot | None = None) -> Any:
    """A path or time-law from its spec; a constructor's complaint becomes a config error on ``key``."""
    cls = registry.resolve(spec.kind)
    extra = {"robot": robot} if getattr(cls, "needs_robot", False) else {}
    try:
        return cls(**spec.params, **extra)
    except Exception as exc:  # the constructor's own checks (ValueError, an IK failure, ...)
        raise ConfigError(file, key, f"invalid {spec.kind!r}: {last_line(exc)}") from None


def _check_path(file: Path, robot: Robot, path: PathCurve, points: int = 201) -> None:
    """One coordinate per joint, and at rest on every point gravity within the torque bounds."""
    if path.n != robot.n:
        raise ConfigError(file, "path", f"is a path in {path.n} joints, the model has {robot.n}")
    dyn = InverseDynamics(robot)
    g = np.zeros((3, path.n))
    lo, hi = robot.limits.tau_min, robot.limits.tau_max
    zero = np.zeros(path.n)
    for x in np.linspace(path.x_start, path.x_end, points):
        path.evaluate(float(x), g)
        tau = dyn.tau(g[0], zero, zero)
        bad = np.nonzero((tau < lo) | (tau > hi))[0]
        if bad.size:
            j = int(bad[0])
            key = "robot.tau_max" if tau[j] > hi[j] else "robot.tau_min"
            raise ConfigError(
                file, key,
                f"the arm cannot hold itself at x = {x:.4g} of the path: joint {robot.joint_names[j]} "
                f"needs {tau[j]:.4g} N m against gravity, its bounds are [{lo[j]:.4g}, {hi[j]:.4g}]",
            )


def _check_timelaw(file: Path, path: PathCurve, tl: TimeLaw) -> None:
    """r must not decrease (the path is followed forwards) and must run from x_start to x_end."""
    ts = np.linspace(0.0, tl.t_end, 4001)
    rs = np.array([tl.evaluate(float(t))[0] for t in ts])
    tol = 1e-9 * max(1.0, abs(path.x_end))
    if not np.all(np.isfinite(rs)):
        raise ConfigError(file, "timelaw", "r(t) is not finite everywhere")
    back = np.diff(rs) < -tol
    if np.any(back):
        t_back = ts[int(np.argmax(back))]
        raise ConfigError(file, "timelaw", f"must not decrease (the path is followed forwards): "
                          f"r goes back at t = {t_back:.4g} s")
    r0 = rs[0]
    if abs(r0 - path.x_start) > 1e-9 or abs(tl.r_end - path.x_end) > 1e-6 * max(1.0, abs(path.x_end)):
        raise ConfigError(file, "timelaw", f"must run from path.x_start ({path.x_start}) to path.x_end "
                          f"({path.x_end}); it runs from {r0} to {tl.r_end}")
    if not math.isfinite(tl.t_end) or tl.t_end < 0:
        raise ConfigError(file, "timelaw", f"its end time must be finite and >= 0, got {tl.t_end}")


def _check_gains(e: Experiment, robot: Robot, path: PathCurve) -> list[str]:
    """Warn (:class:`GainWarning`) when the sampled loop of (8) is unstable or badly damped somewhere."""
    from atls.gains import MIN_DAMPING, check_gains

    loop = check_gains(InverseDynamics(robot), path, e.kp, e.kv, e.sample_time)
    if not (loop.unstable or loop.badly_damped):
        return []
    joint = robot.joint_names[loop.joint]
    what = (f"is unstable (pole of modulus {loop.radius:.3g})" if loop.unstable else
            f"is badly damped (damping ratio {loop.damping:.2g} < {MIN_DAMPING})")
    msg = (f"{e.source}: controller.kp/controller.kv: the sampled computed-torque loop (8) at "
           f"T = {e.sample_time:g} s {what} at x = {loop.x:.4g} of the path, mostly in joint {joint}: "
           "its inertia is too small for these gains at this rate; lower controller.kv (and kp) for that joint")
    warnings.warn(msg, GainWarning, stacklevel=3)
    return [msg]


def _build_scalers(prepared: Prepared) -> None:
    """Every run's scaler, so that one that cannot run this experiment is a config error naming the
    run, not a failure in the middle of it."""
    e = prepared.experiment
    for i, spec in enumerate(e.runs):
        try:
            prepared.scaler(spec)
        except scalers.OptionError as exc:
            raise ConfigError(e.source, f"run[{i}].options.{exc.option}", exc.message) from None
        except scalers.UnknownName as exc:
            raise ConfigError(e.source, f"run[{i}].scaler", str(exc)) from None
        except Exception as exc:  # whatever the scaler or its library raises (TOPP-RA: RuntimeError)
            key = f"run[{i}].options" if spec.options else f"run[{i}].scaler"
            raise ConfigError(e.source, key, f"scaler {spec.scaler!r} cannot run this experiment: "
                              f"{last_line(exc)}") from None


def prepare(experiment: Experiment, *, build_scalers: bool = True) -> Prepared:
    """Build and check everything the runs of ``experiment`` need (see the module text).

    ``build_scalers=False`` leaves the scalers to be built on first use.
    """
    file = experiment.source
    robot = load_experiment_robot(experiment)
    path = build_kind(file, "path", PATH_KINDS, experiment.path, robot)
    _check_path(file, robot, path)
    timelaw = build_kind(file, "timelaw", TIMELAW_KINDS, experiment.timelaw)
    _check_timelaw(file, path, timelaw)
    prepared = Prepared(experiment, robot, path, timelaw)
    prepared.warnings = _check_gains(experiment, robot, path)
    if build_scalers:
        _build_scalers(prepared)
    return prepared
