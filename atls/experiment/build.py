"""Experiments from Python objects, without TOML or dotted keys.

Each builder checks its own arguments at once, by the very readers that check a TOML file's
section (:mod:`atls.experiment.config`), and keeps them as the table that section would be;
:func:`experiment` puts the tables together and reads them as a config, so that an experiment
built here is the same frozen :class:`~atls.experiment.spec.Experiment` that ``api.load`` gives
for the equivalent file (its ``raw`` config included: ``api.override``, sweeps and the
provenance of ``summary.json`` work on it unchanged)::

    exp = experiment("planar_2r_spline", duration=3.0,
                     robot=robot("planar_2r"),
                     controller=controller(kp=[400.0, 100.0], kv=[80.0, 20.0]),
                     path=path("joint_spline", waypoints=[[-1.4, 0.6], [1.2, -0.4]], x_end=1.0),
                     timelaw=timelaw("trapezoidal", end=1.0, velocity=2.0, accel=10.0),
                     runs=[run_spec("no_filter", "none"), run_spec("filter", "atls", torque_margin=0.0)])

A bad argument raises :class:`~atls.core.errors.ConfigError` (a :class:`~atls.core.errors.UsageError`
for an argument of the wrong kind of object) whose file is the builder (``atls.api.robot``) and whose
key names the argument (``tau_max``, ``runs[1].options.torque_margin``).  Units are SI: seconds,
N m (or N for a slide), rad and rad/s (or m and m/s).
"""

from __future__ import annotations

import copy
import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from atls.core import paths, timelaws
from atls.core.errors import ConfigError, UsageError
from atls.experiment import config
from atls.experiment.spec import Experiment, KindSpec, RunSpec
from atls.sim.noise import NoiseSpec

__all__ = ["RobotSpec", "PlantSpec", "ControllerSpec", "robot", "plant", "controller", "path", "timelaw", "noise",
           "run_spec", "experiment"]


@dataclass(frozen=True)
class RobotSpec:
    """A checked ``[robot]`` table: the model and its limit overrides (see :func:`robot`)."""

    table: dict[str, Any]


@dataclass(frozen=True)
class PlantSpec:
    """A checked ``[plant]`` table: integrator, physics timestep, velocity saturation (see :func:`plant`)."""

    table: dict[str, Any]


@dataclass(frozen=True)
class ControllerSpec:
    """A checked ``[controller]`` table: the gains of the computed-torque law (see :func:`controller`)."""

    table: dict[str, Any]


def _given(**values: Any) -> dict[str, Any]:
    """The keyword arguments given (not ``None``) in the TOML's shape: tuples and numpy arrays as
    lists, numpy scalars as Python numbers (so that the config's readers check them as a file's)."""
    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [plain(x) for x in v]
        return v.item() if isinstance(v, np.generic) else v
    return {k: plain(v) for k, v in values.items() if v is not None}


def _argument(error: ConfigError, prefix: str, fn: str) -> ConfigError:
    """``error`` of a section read with ``prefix`` (``robot.tau_max``) as one naming the argument of
    ``fn`` (``atls.api.robot: tau_max: ...``), of the same class."""
    key = error.key[len(prefix) + 1:] if error.key.startswith(prefix + ".") else error.key
    return type(error)(fn, key or prefix, error.message)


def _section(section: str, read: Any, table: dict[str, Any]) -> dict[str, Any]:
    """``table``, checked as the config's ``[section]`` by its reader ``read`` (``config._robot``, ...);
    a complaint names the argument of ``atls.api.<section>``."""
    try:
        read(Path(f"atls.api.{section}"), {section: table})
    except ConfigError as exc:
        raise _argument(exc, section, f"atls.api.{section}") from None
    return table


def robot(model: str, *, tau_max: Sequence[float] | None = None, tau_min: Sequence[float] | None = None,
          qdot_max: Sequence[float] | None = None, qdot_min: Sequence[float] | None = None,
          fixed_joints: Sequence[str] | None = None, tool_frame: str | None = None,
          effort: Mapping[str, float] | None = None, velocity: Mapping[str, float] | None = None,
          qddot_max: float | Sequence[float] | str | None = None, qdddot_max: float | Sequence[float] | str | None = None,
          tau_rate_max: float | Sequence[float] | str | None = None,
          tool_speed_max: float | str | None = None) -> RobotSpec:
    """The robot of an experiment (the ``[robot]`` section).

    Args:
        model: a built-in model's name (``planar_2r``), ``example-robot-data:<alias or path>``, or an
            MJCF or URDF file (a relative path is taken from the current folder).
        tau_max, tau_min: torque bounds, one per joint [N m, or N for a slide]; ``tau_max`` > 0,
            ``tau_min`` < 0 (default ``-tau_max``); ``None`` keeps the model's.
        qdot_max, qdot_min: joint velocity bounds, one per joint [rad/s or m/s], signs as the torques'.
        fixed_joints: a URDF model's joints welded at 0.
        tool_frame: the tool frame: a URDF model's link, or an MJCF model's body or site.
        effort, velocity: a URDF model's limits by joint name where it has none [N m; rad/s].
        qddot_max, qdddot_max, tau_rate_max: a real arm's interface limits, symmetric, a number (every
            joint) or one per joint [rad/s^2, rad/s^3, N m/s]; ``None`` keeps the model's (the built-in
            ``panda`` carries Franka's), ``"none"`` drops it.
        tool_speed_max: the tool frame's largest linear speed [m/s] (``"none"`` drops the model's).

    Returns:
        A :class:`RobotSpec` for :func:`experiment`.

    Raises:
        ConfigError: naming the argument (``atls.api.robot: tau_max: every entry must be > 0``).
    """
    table = _given(model=model, tau_max=tau_max, tau_min=tau_min, qdot_max=qdot_max, qdot_min=qdot_min,
                   fixed_joints=fixed_joints, tool_frame=tool_frame, effort=effort, velocity=velocity,
                   qddot_max=qddot_max, qdddot_max=qdddot_max, tau_rate_max=tau_rate_max,
                   tool_speed_max=tool_speed_max)
    if isinstance(model, str) and not Path(model).is_absolute() and Path(model).is_file():
        table["model"] = str(Path(model).resolve())  # relative to the caller, not to a config file
    return RobotSpec(_section("robot", config._robot, table))


def plant(*, integrator: str | None = None, timestep: float | None = None,
          velocity_saturation: bool = True) -> PlantSpec:
    """How the plant is simulated (the ``[plant]`` section).

    Args:
        integrator: MuJoCo's integrator (``RK4``, ``EULER``, ``IMPLICIT``, ``IMPLICITFAST``); ``None``
            keeps the model's.
        timestep: the physics timestep [s], dividing the sample time; ``None`` keeps the model's.
        velocity_saturation: clip the joint velocities at their bounds (7).

    Returns:
        A :class:`PlantSpec` for :func:`experiment`.

    Raises:
        ConfigError: naming the argument.
    """
    return PlantSpec(_section("plant", config._plant, _given(integrator=integrator, timestep=timestep,
                                                          velocity_saturation=velocity_saturation)))


def controller(kp: Sequence[float], kv: Sequence[float], *, torque_saturation: bool = True) -> ControllerSpec:
    """The computed-torque controller (8) (the ``[controller]`` section).

    Args:
        kp: proportional gains, one per joint, > 0 [1/s^2].
        kv: derivative gains, one per joint, > 0 [1/s].
        torque_saturation: saturate the command at the torque bounds (6).

    Returns:
        A :class:`ControllerSpec` for :func:`experiment`.

    Raises:
        ConfigError: naming the argument (``atls.api.controller: kv: kp has 2 entries, kv has 1``).
    """
    return ControllerSpec(_section("controller", config._controller,
                                   _given(kp=kp, kv=kv, torque_saturation=torque_saturation)))


def _kind_spec(fn: str, section: str, registry: Any, kind: str, params: dict[str, Any]) -> KindSpec:
    file = Path(f"atls.api.{fn}")
    try:
        return config._kind(file, config._Reader(file, _given(kind=kind, **params), section), registry)
    except ConfigError as exc:
        raise _argument(exc, section, f"atls.api.{fn}") from None


def path(kind: str, **params: Any) -> KindSpec:
    """The geometric path (the ``[path]`` section): a kind of :data:`atls.core.paths.KINDS` and the
    keyword arguments of its constructor.

    Args:
        kind: ``joint_spline``, ``joint_line``, ``ellipse``, ``task_line``, ... or a plugin's name.
        params: the constructor's arguments (``waypoints`` [rad or m], ``x_end`` [path units], ...).

    Returns:
        A :class:`~atls.experiment.spec.KindSpec`, built at :func:`atls.api.prepare` (with the
        robot for a kind that needs it).

    Raises:
        ConfigError: naming the parameter (``atls.api.path: x_end: must be a finite number``).
    """
    return _kind_spec("path", "path", paths.KINDS, kind, params)


def timelaw(kind: str, **params: Any) -> KindSpec:
    """The time-law r(t) (the ``[timelaw]`` section): a kind of :data:`atls.core.timelaws.KINDS` and
    the keyword arguments of its constructor.

    Args:
        kind: ``trapezoidal``, ``paper``, ``piecewise_polynomial``, ... or a plugin's name.
        params: the constructor's arguments (``end`` [path units], ``velocity`` [path units/s],
            ``accel`` [path units/s^2], ...).

    Returns:
        A :class:`~atls.experiment.spec.KindSpec`.

    Raises:
        ConfigError: naming the parameter.
    """
    return _kind_spec("timelaw", "timelaw", timelaws.KINDS, kind, params)


def noise(kind: str = "uniform", *, q_pp: float = 0.0, qdot_pp: float = 0.0, seed: int = 0,
          nan_rate: float = 0.0) -> NoiseSpec:
    """Measurement noise of a run (a run's ``noise`` table).

    Args:
        kind: ``uniform`` or ``gaussian``.
        q_pp: peak-to-peak noise on the measured q [rad or m], >= 0.
        qdot_pp: peak-to-peak noise on the measured qdot [rad/s or m/s], >= 0.
        seed: the random seed, >= 0.
        nan_rate: the fraction of samples dropped (NaN), in [0, 1).

    Returns:
        A :class:`~atls.sim.noise.NoiseSpec` for :func:`run_spec`.

    Raises:
        ConfigError: naming the argument.
    """
    try:
        spec = config.noise_spec(Path("atls.api.noise"), _given(kind=kind, q_pp=q_pp, qdot_pp=qdot_pp, seed=seed,
                                                                 nan_rate=nan_rate), "noise")
    except ConfigError as exc:
        raise _argument(exc, "noise", "atls.api.noise") from None
    return spec  # type: ignore[return-value]  # a table was given: never None


def run_spec(name: str, scaler: str, /, *, noise: NoiseSpec | Mapping[str, Any] | None = None,
             mass_scale: float = 1.0, friction_scale: float = 1.0, **options: Any) -> RunSpec:
    """One run of an experiment (a ``[[run]]`` table): a scaler with its options.

    Args:
        name: the run's name (letters, digits, ``. _ -``), unique in the experiment.
        scaler: a scaler's name (``none``, ``atls``, ``toppra``, ...: ``atls list`` lists them).
        noise: measurement noise (:func:`noise`, or a dict of its arguments); ``None`` for none.
        mass_scale: the controller's and KBE's masses over the plant's (model mismatch), > 0.
        friction_scale: the same for friction, >= 0.
        options: the scaler's options (``torque_margin=0.05``: a fraction of the bounds), checked
            against its declarations; the defaults fill the rest.

    Returns:
        A :class:`~atls.experiment.spec.RunSpec` (effective options).

    Raises:
        ConfigError: naming the argument (``atls.api.run_spec: options.torque_margin: ...``).
    """
    table = _run_table(name, scaler, noise, mass_scale, friction_scale, options)
    try:
        return config._run(Path("atls.api.run_spec"), 0, table)
    except ConfigError as exc:
        raise _argument(exc, "run[0]", "atls.api.run_spec") from None


def _run_table(name: Any, scaler: Any, noise: Any, mass_scale: Any, friction_scale: Any,
               options: Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(noise, NoiseSpec):
        noise = dataclasses.asdict(noise)
    table = _given(name=name, scaler=scaler, noise=noise, options=dict(options) if options else None)
    for k, v in (("mass_scale", mass_scale), ("friction_scale", friction_scale)):
        if v != 1.0:  # a default left out, as a config would leave it
            table[k] = v
    return table


def _spec_table(spec: RunSpec) -> dict[str, Any]:
    """A RunSpec as the ``[[run]]`` table that gives it (options None where unset left out)."""
    options = {k: v for k, v in spec.options.items() if v is not None}
    return _run_table(spec.name, spec.scaler, spec.noise, spec.mass_scale, spec.friction_scale, options)


def _expect(arg: str, v: Any, kind: type | tuple[type, ...], builder: str) -> None:
    if not isinstance(v, kind):
        raise UsageError("atls.api.experiment", arg, f"must be what {builder} gives, got {type(v).__name__}")


_RUN_KEY = re.compile(r"^run\[(\d+)\]")


def _experiment_argument(error: ConfigError) -> ConfigError:
    """A config error of the assembled document as one naming :func:`experiment`'s argument:
    ``experiment.duration`` -> ``duration``, ``run[1].scaler`` -> ``runs[1].scaler``."""
    key = error.key
    if key.startswith("experiment."):
        key = key[len("experiment."):]
    key = _RUN_KEY.sub(lambda m: f"runs[{m.group(1)}]", key)
    if key == "run":
        key = "runs"
    return type(error)("atls.api.experiment", key, error.message)


def experiment(name: str, *, robot: RobotSpec, controller: ControllerSpec, path: KindSpec, timelaw: KindSpec,
               runs: Sequence[RunSpec], duration: float, sample_time: float = 1e-3, description: str = "",
               plant: PlantSpec | None = None) -> Experiment:
    """An experiment from objects, checked as a config file is.

    Args:
        name: the experiment's name (letters, digits, ``. _ -``): its output folder.
        robot: :func:`robot`.
        controller: :func:`controller`.
        path: :func:`path`.
        timelaw: :func:`timelaw`.
        runs: one or more :func:`run_spec` (or RunSpec), distinct names.
        duration: the simulated time of each run [s].
        sample_time: the control period T [s].
        description: one line for a reader.
        plant: :func:`plant`; ``None`` keeps the model's integrator and timestep.

    Returns:
        The frozen :class:`~atls.experiment.spec.Experiment` that :func:`atls.api.prepare`,
        ``run``, ``compare``, ``save`` and ``override`` take.

    Raises:
        UsageError: an argument that is not the builder's object (``atls.api.experiment: robot: ...``).
        ConfigError: naming the argument (``atls.api.experiment: duration: must be > 0``,
            ``runs[1].name: duplicate run name``).
    """
    _expect("robot", robot, RobotSpec, "atls.api.robot")
    _expect("controller", controller, ControllerSpec, "atls.api.controller")
    _expect("path", path, KindSpec, "atls.api.path")
    _expect("timelaw", timelaw, KindSpec, "atls.api.timelaw")
    if plant is not None:
        _expect("plant", plant, PlantSpec, "atls.api.plant")
    if isinstance(runs, (str, RunSpec)) or not isinstance(runs, Sequence):
        raise UsageError("atls.api.experiment", "runs", f"must be a list of RunSpec (atls.api.run_spec gives one), "
                         f"got {type(runs).__name__}")
    for i, r in enumerate(runs):
        _expect(f"runs[{i}]", r, RunSpec, "atls.api.run_spec")
    doc: dict[str, Any] = {
        "experiment": _given(name=name, description=description or None, duration=duration,
                             sample_time=sample_time),
        "robot": copy.deepcopy(robot.table),
        "controller": copy.deepcopy(controller.table),
        "path": {"kind": path.kind, **copy.deepcopy(path.params)},
        "timelaw": {"kind": timelaw.kind, **copy.deepcopy(timelaw.params)},
        "run": [_spec_table(r) for r in runs],
    }
    if plant is not None:
        doc["plant"] = copy.deepcopy(plant.table)
    try:
        return config.parse_experiment(Path("atls.api.experiment"), doc)
    except ConfigError as exc:
        raise _experiment_argument(exc) from None
