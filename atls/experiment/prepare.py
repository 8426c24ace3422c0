"""Preparing an experiment: build its robot, path, time-law and scalers once, and check them.

``prepare(experiment) -> Prepared`` is the step between the config (pure data)
and the runs: it loads the robot (MuJoCo for the plant, Pinocchio for the KBE
and the controller), builds the path and the time-law, and each run's scaler
with its own dynamics model; and it checks what needs the model:

* the limits fit the model's joints and can hold (finite torque bounds, signs);
* the physics timestep divides the sample time, and a run takes at most
  :data:`~atls.experiment.config.MAX_PHYSICS_STEPS` physics steps;
* the path has one coordinate per joint and the arm can hold itself against
  gravity at every point of it (else ``U^+ <= 0`` or ``U^- >= 0`` there and no
  scaler helps; the error names ``robot.effort`` for a URDF model, ``robot.tau_max``
  or ``robot.tau_min`` otherwise);
* the time-law runs forwards from ``x_start`` to ``x_end`` (a duration that ends
  before it does is warned of: no run can complete the path);
* each run's noise is smaller than the robot's joint range and velocity range (a
  noise larger than all the robot can do leaves nothing to measure), and a noise
  that drops most samples is warned of;
* every run's scaler can be built for this robot, path and limits (TOPP-RA
  finds a profile, the look-ahead a controllable velocity).

Each failure is one :class:`~atls.core.errors.ConfigError` naming the config file
and the key (a :class:`~atls.core.errors.ModelError` for the model itself), whatever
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

import mujoco
import numpy as np

from atls import scalers
from atls.core.constraints import ConstraintError, build_constraint
from atls.core.errors import ConfigError, GainWarning, ModelError, ParamError, last_line
from atls.core.paths import KINDS as PATH_KINDS, GeometricPath
from atls.core.timelaws import KINDS as TIMELAW_KINDS, TimeLaw
from atls.experiment import builtins
from atls.experiment.config import physics_steps_problem
from atls.experiment.spec import ConfigWarning, Experiment, KindSpec, RunSpec
from atls.sim import robot_data
from atls.sim.dynamics3 import InverseDynamics3
from atls.sim.gains import MIN_DAMPING, advise, check_gains
from atls.sim.model_checks import ActuatorError, ModelMismatchError
from atls.sim.robots import InverseDynamics, LimitsError, Robot, library_reason, load_robot
from atls.sim.urdf import UrdfError

__all__ = ["Prepared", "BuiltScaler", "prepare", "load_experiment_robot", "build_kind", "model_path",
           "MAX_DROPOUT_RATE"]

MAX_DROPOUT_RATE = 0.5
"""A run whose noise drops (``nan_rate``) this fraction of the samples or more is warned of."""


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
    path: GeometricPath
    timelaw: TimeLaw
    _built: dict[tuple, BuiltScaler] = field(default_factory=dict, repr=False)
    warnings: list[str] = field(default_factory=list)
    constraints: tuple = ()
    """The experiment's own constraints (``[[constraint]]``), built (:func:`build_constraints`)."""
    """What the checks found that does not stop the runs (a duration shorter than the time-law,
    noise that drops most samples, unstable or badly damped gains), each also warned of."""

    @property
    def n_samples(self) -> int:
        """The control samples of one run (:attr:`Experiment.n_samples`)."""
        return self.experiment.n_samples

    @property
    def substeps(self) -> int:
        """Physics steps per control sample: ``sample_time / timestep``."""
        return int(round(self.experiment.sample_time / self.robot.mj_model.opt.timestep))

    def context(self, dynamics: InverseDynamics) -> scalers.ScalerContext:
        """What a scaler is built from (:class:`atls.scalers.ScalerContext`), with ``dynamics`` as its model."""
        e = self.experiment
        return scalers.ScalerContext(
            robot=self.robot, dynamics=dynamics, path=self.path, timelaw=self.timelaw,
            limits=self.robot.limits, kp=np.array(e.kp), kv=np.array(e.kv), T=e.sample_time,
            duration=e.duration, path_kind=e.path.kind, constraints=self.constraints,
        )

    def scaler(self, spec: RunSpec) -> BuiltScaler:
        """The scaler of ``spec``, built on first use (a scaler serves every run with the same
        scaler, options, model mismatch and gains; each run resets it)."""
        e = self.experiment
        key = (spec.scaler, json.dumps(spec.options, sort_keys=True, default=str), spec.mass_scale,
               spec.friction_scale, e.kp, e.kv)
        built = self._built.get(key)
        if built is None:
            # with what the third-order constraints ask of the model too (RNEA derivatives, tool Jacobian)
            dynamics = InverseDynamics3(self.robot, spec.mass_scale, spec.friction_scale)
            options = scalers.effective(spec.scaler, spec.options)
            built = BuiltScaler(scalers.build(spec.scaler, self.context(dynamics), options), dynamics, options)
            self._built[key] = built
        return built

    def variant(self, experiment: Experiment) -> "Prepared":
        """The same robot, path and time-law for ``experiment`` (other gains or runs; the same
        model, limits, path and time-law), sharing the scalers built so far."""
        return Prepared(experiment, self.robot, self.path, self.timelaw, self._built, self.warnings,
                        build_constraints(experiment))


def model_path(ref: str) -> Path:
    """The file of a model reference: a built-in model's name, ``example-robot-data:...`` (the
    installed URDF; :class:`FileNotFoundError` where it is not installed), or a path."""
    if ref.startswith(robot_data.PREFIX):
        return robot_data.resolve(ref)[0]
    builtin = builtins.model_file(ref)
    return builtin if builtin is not None and not Path(ref).is_file() else Path(ref)


def _load_arguments(e: Experiment) -> tuple[Path, dict[str, Any]]:
    """The model file and the keyword arguments of :func:`~atls.sim.robots.load_robot` for ``e``: its
    limit overrides (the interface limits too), its plant options, the tool frame and, for a URDF, the welds and the tool frame (an alias's own
    first, then the config's) and the effort / velocity overrides by joint name."""
    path = model_path(e.model)
    kwargs: dict[str, Any] = {k: list(v) for k, v in e.limits.items()}
    kwargs.update(e.interface)  # qddot_max, qdddot_max, tau_rate_max (a number: every joint), tool_speed_max
    kwargs.update(timestep=e.timestep, integrator=e.integrator, tool_frame=e.urdf.tool_frame)  # MJCF: body or site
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

    Loading checks the model itself (:func:`atls.sim.robots.load_robot`): a model whose actuators are
    not plain torque motors, or that MuJoCo and Pinocchio read differently, is a
    :class:`ModelError` on ``robot.model``; ``robot.consistency`` holds how far they differ.
    """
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
        raise ModelError(file, "robot.model", f"cannot load {e.model}: {_load_reason(exc)}") from None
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
    problem = physics_steps_problem(e.duration, h)
    if problem:  # the model's own timestep (a [plant] timestep was checked with the config)
        raise ConfigError(file, "plant.timestep", problem)
    return robot


_MASS_HINT = ("every moving body (a URDF link below a joint that is not fixed) needs a mass and an inertia > 0 "
              "(<inertial> with <mass> and <inertia>)")


def _load_reason(exc: BaseException) -> str:
    """MuJoCo's (or Pinocchio's) reason in one line, with a hint where the fix is known."""
    reason = library_reason(exc)
    return f"{reason}: {_MASS_HINT}" if "mjMINVAL" in reason and "mass" in reason else reason


def build_kind(file: Path | str, key: str, registry, spec: KindSpec, robot: Robot | None = None) -> Any:
    """A path or time-law from its spec; a constructor's complaint becomes a config error on ``key``."""
    cls = registry.resolve(spec.kind)
    extra = {"robot": robot} if getattr(cls, "needs_robot", False) else {}
    try:
        return cls(**spec.params, **extra)
    except ParamError as exc:  # the constructor names the parameter: the error names its key
        raise ConfigError(file, f"{key}.{exc.param}", f"invalid {spec.kind!r}: {last_line(exc.message)}") from None
    except Exception as exc:  # the constructor's own checks (ValueError, an IK failure, ...)
        raise ConfigError(file, key, f"invalid {spec.kind!r}: {last_line(exc)}") from None


def _torque_keys(e: Experiment) -> tuple[str, str]:
    """The keys that set the lower and the upper torque bounds of ``e``'s robot: ``robot.tau_min`` /
    ``robot.tau_max`` where the config gives them (a lower bound not given is ``-tau_max``), else
    ``robot.effort`` for a URDF model (its effort limits, or the config's by joint name) and
    ``robot.tau_min`` / ``robot.tau_max`` for an MJCF model (they override its motors' ranges)."""
    model = "robot.effort" if robot_data.is_urdf_reference(e.model) else None
    upper = "robot.tau_max" if "tau_max" in e.limits else model or "robot.tau_max"
    if "tau_min" in e.limits or "tau_max" in e.limits:
        return ("robot.tau_min" if "tau_min" in e.limits else "robot.tau_max"), upper
    return model or "robot.tau_min", upper


def _check_path(e: Experiment, robot: Robot, path: GeometricPath, points: int = 201) -> None:
    """One coordinate per joint, and at rest on every point gravity within the torque bounds."""
    file = e.source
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
            key = _torque_keys(e)[1 if tau[j] > hi[j] else 0]
            name = robot.joint_names[j]
            hint = (f"; raise its effort above {abs(tau[j]):.3g} N m ([robot] effort = {{ {name} = "
                    f"{abs(tau[j]) * 1.5:.3g} }}, say)" if key == "robot.effort" else "")
            raise ConfigError(
                file, key,
                f"the arm cannot hold itself at x = {x:.4g} of the path: joint {name} "
                f"needs {tau[j]:.4g} N m against gravity, its bounds are [{lo[j]:.4g}, {hi[j]:.4g}]{hint}",
            )


def _set_by(tl: TimeLaw) -> str:
    """`` (r is set by timelaw.a and timelaw.b)`` for a time-law that says which of its parameters set
    the values of r (``value_keys``), else nothing."""
    keys = [f"timelaw.{k}" for k in getattr(tl, "value_keys", ())]
    if not keys:
        return ""
    return " (r is set by " + (" and ".join(keys) if len(keys) < 3 else ", ".join(keys)) + ")"


def _check_timelaw(file: Path, path: GeometricPath, tl: TimeLaw) -> None:
    """r must not decrease (the path is followed forwards) and must run from x_start to x_end."""
    ts = np.linspace(0.0, tl.t_end, 4001)
    rs = np.array([tl.evaluate(float(t))[0] for t in ts])
    tol = 1e-9 * max(1.0, abs(path.x_end))
    if not np.all(np.isfinite(rs)):
        raise ConfigError(file, "timelaw", f"r(t) is not finite everywhere{_set_by(tl)}")
    back = np.diff(rs) < -tol
    if np.any(back):
        t_back = ts[int(np.argmax(back))]
        raise ConfigError(file, "timelaw", f"must not decrease (the path is followed forwards): "
                          f"r goes back at t = {t_back:.4g} s{_set_by(tl)}")
    r0 = rs[0]
    if abs(r0 - path.x_start) > 1e-9 or abs(tl.r_end - path.x_end) > 1e-6 * max(1.0, abs(path.x_end)):
        raise ConfigError(file, "timelaw", f"must run from path.x_start ({path.x_start}) to path.x_end "
                          f"({path.x_end}); it runs from {r0} to {tl.r_end}{_set_by(tl)}")
    if not math.isfinite(tl.t_end) or tl.t_end < 0:
        raise ConfigError(file, "timelaw", f"its end time must be finite and >= 0, got {tl.t_end}")


def _warn(category: type[Warning], msg: str) -> list[str]:
    warnings.warn(msg, category, stacklevel=4)
    return [msg]


def _check_duration(e: Experiment, timelaw: TimeLaw) -> list[str]:
    """Warn (:class:`~atls.experiment.config.ConfigWarning`) when the runs stop before the time-law ends: no
    scaler can complete the path then (a scaler only slows the time-law down)."""
    if e.duration >= timelaw.t_end:
        return []
    return _warn(ConfigWarning, f"{e.source}: experiment.duration: {e.duration:g} s ends before the time-law "
                 f"does ({timelaw.t_end:.4g} s): no run can complete the path")


def _joint_span(robot: Robot, path: GeometricPath, points: int = 201) -> float:
    """The largest range of motion among the joints: the model's bounds where it has them, else
    2 pi for a hinge and the path's extent for a slide."""
    m = robot.mj_model
    g = np.zeros((3, path.n))
    qs = []
    for x in np.linspace(path.x_start, path.x_end, points):
        path.evaluate(float(x), g)
        qs.append(g[0].copy())
    extent = np.ptp(np.array(qs), axis=0)
    spans = []
    for j in range(robot.n):
        if m.jnt_limited[j]:
            spans.append(float(m.jnt_range[j, 1] - m.jnt_range[j, 0]))
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            spans.append(2 * math.pi)
        else:
            spans.append(float(extent[j]))
    return max(spans)


def _check_noise(e: Experiment, robot: Robot, path: GeometricPath) -> list[str]:
    """Refuse a run's noise larger than the robot's largest joint range (``q_pp``) or velocity range
    (``qdot_pp``): the measurement would hold nothing of the state.  Warn when its dropouts
    (``nan_rate``) are most of the samples: the run then measures the sample-and-hold."""
    noisy = [(i, r.noise) for i, r in enumerate(e.runs) if r.noise is not None]
    if not noisy:
        return []
    q_span = _joint_span(robot, path)
    lim = robot.limits
    velocity = lim.qdot_max - lim.qdot_min
    qdot_span = float(np.max(velocity[np.isfinite(velocity)])) if np.any(np.isfinite(velocity)) else math.inf
    out: list[str] = []
    for i, noise in noisy:
        for k, pp, span, what in (("q_pp", noise.q_pp, q_span, "joint range"),
                                  ("qdot_pp", noise.qdot_pp, qdot_span, "joint velocity range")):
            if span > 0 and pp > span:
                raise ConfigError(e.source, f"run[{i}].noise.{k}", f"{pp:g} peak to peak is more than the robot's "
                                  f"whole {what} ({span:.4g} at most): the measurement would hold nothing of the "
                                  "state")
        if noise.nan_rate >= MAX_DROPOUT_RATE:
            out += _warn(ConfigWarning, f"{e.source}: run[{i}].noise.nan_rate: {noise.nan_rate:g} of the samples "
                         f"are dropouts (each replaced by the last measurement): run {e.runs[i].name!r} measures "
                         "the sample-and-hold more than the scaler")
    return out


def _check_gains(e: Experiment, robot: Robot, path: GeometricPath) -> list[str]:
    """Warn (:class:`GainWarning`) when the sampled loop of (8) is unstable or badly damped somewhere,
    with the change of the worst joint's gains that helps (:func:`atls.sim.gains.advise`)."""
    dynamics = InverseDynamics(robot)
    loop = check_gains(dynamics, path, e.kp, e.kv, e.sample_time)
    if not (loop.unstable or loop.badly_damped):
        return []
    joint = robot.joint_names[loop.joint]
    what = (f"is unstable (pole of modulus {_modulus(loop.radius)})" if loop.unstable else
            f"is badly damped (damping ratio {loop.damping:.2g} < {MIN_DAMPING})")
    by_text: dict[str, list[str]] = {}
    for a in advise(dynamics, path, e.kp, e.kv, e.sample_time, loop):
        by_text.setdefault(a.text(), []).append(robot.joint_names[a.joint])
    advice = "; ".join(f"joint{'s' if len(names) > 1 else ''} {', '.join(names)}: {text}"
                       for text, names in by_text.items())
    msg = (f"{e.source}: controller.kp/controller.kv: the sampled computed-torque loop (8) at "
           f"T = {e.sample_time:g} s {what} at x = {loop.x:.4g} of the path, mostly in joint {joint}; {advice}")
    return _warn(GainWarning, msg)


def _modulus(r: float) -> str:
    """A pole's modulus with the digits that tell it from 1 (``1+0.0005``, not ``1``)."""
    return f"{r:.3g}" if abs(r - 1.0) >= 5e-3 else f"1{r - 1.0:+.2g}"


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


def build_constraints(e: Experiment) -> tuple:
    """The experiment's ``[[constraint]]`` tables built (:func:`atls.core.constraints.build_constraint`); a
    :class:`ConfigError` naming ``constraint[i]`` and the parameter where one cannot be built."""
    out = []
    for i, spec in enumerate(e.constraints):
        try:
            out.append(build_constraint(spec.kind, spec.params))
        except ConstraintError as exc:
            raise ConfigError(e.source, f"constraint[{i}]" + (f".{exc.param}" if exc.param else ".kind"),
                              str(exc)) from None
    return tuple(out)


def prepare(experiment: Experiment, *, build_scalers: bool = True) -> Prepared:
    """Build and check everything the runs of ``experiment`` need.

    Args:
        experiment: the validated config (:func:`atls.api.load` or :func:`atls.api.experiment`).
        build_scalers: build every run's scaler now; False leaves them to be built on first use.

    Returns:
        The :class:`Prepared` experiment: its robot, path, time-law and (built) scalers, and the
        warnings its checks gave.

    Raises:
        ConfigError: a check of the module text failed (limits, timestep, the path's joints,
            gravity against the torque bounds, the time-law's direction, noise, a scaler that
            cannot run it), naming the config file and the key.
        ModelError: the model itself cannot be loaded or is not consistent.
    """
    file = experiment.source
    robot = load_experiment_robot(experiment)
    path = build_kind(file, "path", PATH_KINDS, experiment.path, robot)
    _check_path(experiment, robot, path)
    timelaw = build_kind(file, "timelaw", TIMELAW_KINDS, experiment.timelaw)
    _check_timelaw(file, path, timelaw)
    noise = _check_noise(experiment, robot, path)
    prepared = Prepared(experiment, robot, path, timelaw, constraints=build_constraints(experiment))
    prepared.warnings = noise + _check_gains(experiment, robot, path) + _check_duration(experiment, timelaw)
    if build_scalers:
        _build_scalers(prepared)
    return prepared
