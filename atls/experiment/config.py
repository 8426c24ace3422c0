"""Experiment configs: TOML (or a dict) turned into frozen, validated data.

Nothing here builds a robot, a path or a scaler: :func:`atls.experiment.prepare.prepare`
does that once, and checks what needs the model.  What is checked here is
everything the text alone decides: sections and keys, types and ranges,
names of scalers and of path and time-law kinds (and the keys their
constructors take), scaler options against their declarations.  An invalid
config raises :class:`ConfigError`, whose message names the file and the key
(``paper.toml: path.x_end: must be a finite number, got inf``).

Sections: ``[experiment]`` (name, description, duration, sample_time),
``[robot]`` (model: a built-in name, an MJCF or URDF file, or ``example-robot-data:<alias or
path>``; optional limit overrides; the interface limits ``qddot_max``, ``qdddot_max``,
``tau_rate_max`` (a number for every joint, or a list of one per joint) and ``tool_speed_max``;
``tool_frame``; for a URDF ``fixed_joints``, ``effort``, ``velocity``), ``[plant]`` (integrator,
timestep, velocity_saturation), ``[controller]`` (kp, kv, torque_saturation),
``[path]``, ``[timelaw]``, one or more ``[[run]]`` tables (name, scaler,
options, noise, mass_scale, friction_scale), and ``[sweep]`` (read by
:mod:`atls.sweep`).

Magnitudes: every number this module reads (a float key, each entry of a vector, each number
of a path or time-law parameter, a URDF ``effort`` or ``velocity``) must be at most
:data:`MAX_MAGNITUDE` (``1e12``, in the SI units of the key) in magnitude, else it is refused
naming the key and the cap (a scaler's options are checked by their own declarations, the sweep
factors by :mod:`atls.sweep`).  That is far beyond any robot (a torque of 1e12 N m, a gain of
1e12, a path through a point 1e12 rad away), while the filter's own tested extremes are bounds
of 1e9: past the cap the arithmetic of the KBE, the controller and the plant (squares and
products of such numbers, the sampled loop's eigenvalues) overflows or loses every digit, and a
run would measure nothing.  Keys with a tighter meaningful range check it too (``mass_scale`` and
``friction_scale``: :data:`SCALE_RANGE`; noise amplitudes against the robot's ranges, at prepare).

Path and time-law parameters are checked by the constructor's annotations where it has them
(``float``, ``int``, ``str``, ``bool``, ``Sequence[float]``, ``Sequence[Sequence[float]]``), else by
the type of their default; a constructor that finds one parameter wrong raises :class:`ParamError`
naming it, so that the error names ``path.<param>`` or ``timelaw.<param>``.
"""

from __future__ import annotations

import collections.abc
import inspect
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from atls import scalers
from atls.core import constraints, paths, timelaws
from atls.core.errors import ConfigError, ParamError
from atls.core.registry import UnknownName
from atls.experiment import builtins
from atls.experiment.spec import (INTEGRATORS, INTERFACE_KEYS, MAX_MAGNITUDE, MAX_PHYSICS_STEPS, MAX_SAMPLES,
                                  MIN_SAMPLES, NAME_PATTERN, SCALE_RANGE, SECTIONS, ConfigWarning, Experiment,
                                  KindSpec, RunSpec, UrdfOptions)
from atls.sim import robot_data
from atls.sim.noise import NoiseSpec

__all__ = ["ConfigError", "ConfigWarning", "Experiment", "RunSpec", "KindSpec", "UrdfOptions", "load_experiment",
           "parse_experiment", "resolve_config", "check_name", "noise_spec", "read_toml", "physics_steps_problem",
           "INTEGRATORS", "MAX_SAMPLES", "MIN_SAMPLES", "MAX_PHYSICS_STEPS", "SCALE_RANGE", "NAME_PATTERN",
           "MAX_MAGNITUDE", "ParamError", "magnitude_problem"]

# --- small typed readers -------------------------------------------------------


def _finite_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def magnitude_problem(values: Any) -> str | None:
    """Why a finite number (or each of a list of them) is refused: beyond :data:`MAX_MAGNITUDE` in
    magnitude; ``None`` when every one is within it."""
    xs = values if isinstance(values, (list, tuple)) else [values]
    worst = max((abs(float(x)) for x in xs), default=0.0)
    if worst <= MAX_MAGNITUDE:
        return None
    return (f"must be at most {MAX_MAGNITUDE:g} in magnitude (the cap on every number of a config: beyond it "
            f"the arithmetic of the KBE and the plant cannot be trusted), got {worst:g}")


class _Reader:
    """The keys of one table, read with their types; ``done()`` refuses the keys never read."""

    def __init__(self, file: Path, table: dict, prefix: str) -> None:
        self.file, self.table, self.prefix = file, table, prefix
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def error(self, k: str, msg: str) -> ConfigError:
        return ConfigError(self.file, self.key(k), msg)

    def get(self, k: str, kind: str, default: Any = ..., *, positive: bool = False) -> Any:
        self.used.add(k)
        if k not in self.table:
            if default is ...:
                raise self.error(k, "missing value")
            return default
        v = self.table[k]
        if kind == "str" and (not isinstance(v, str) or not v):
            raise self.error(k, f"must be a non-empty string, got {v!r}")
        if kind == "bool" and not isinstance(v, bool):
            raise self.error(k, f"must be true or false, got {v!r}")
        if kind == "int" and (isinstance(v, bool) or not isinstance(v, int)):
            raise self.error(k, f"must be an integer, got {v!r}")
        if kind == "table" and not isinstance(v, dict):
            raise self.error(k, f"must be a table, got {v!r}")
        if kind == "float":
            if not _finite_number(v):
                raise self.error(k, f"must be a finite number, got {v!r}")
            v = float(v)
            if positive and v <= 0:
                raise self.error(k, f"must be > 0, got {v}")
            too_large = magnitude_problem(v)
            if too_large:
                raise self.error(k, too_large)
        if kind == "vector":
            if not isinstance(v, list) or not v or not all(_finite_number(x) for x in v):
                raise self.error(k, f"must be a non-empty list of finite numbers, got {v!r}")
            v = tuple(float(x) for x in v)
            if positive and any(x <= 0 for x in v):
                raise self.error(k, f"every entry must be > 0, got {list(v)}")
            too_large = magnitude_problem(v)
            if too_large:
                raise self.error(k, "every entry " + too_large)
        return v

    def done(self) -> None:
        extra = sorted(set(self.table) - self.used)
        if extra:
            raise self.error(extra[0], "unknown key")


def _section(file: Path, doc: dict, name: str, required: bool = True) -> _Reader:
    if name not in doc:
        if required:
            raise ConfigError(file, name, "missing section")
        return _Reader(file, {}, name)
    if not isinstance(doc[name], dict):
        raise ConfigError(file, name, "must be a table")
    return _Reader(file, doc[name], name)


def check_name(file: Path | str, key: str, name: str) -> str:
    """``name`` when it is a portable name (:data:`NAME_PATTERN`), else a config error."""
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(file, key, f"must be 1-100 letters, digits, '.', '_' or '-' (not first), got {name!r}")
    return name


# --- kinds (paths, time-laws) -----------------------------------------------------


def _shape(annotation: Any) -> str | None:
    """The shape a parameter's annotation asks for: ``number`` (``float``), ``integer``, ``string``,
    ``bool``, ``vector`` (``Sequence[float]``) or ``vectors`` (``Sequence[Sequence[float]]``), an
    optional one (``X | None``) as ``X``; ``None`` for any other annotation."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return _shape(rest[0]) if len(rest) == 1 else None
    simple = {float: "number", int: "integer", str: "string", bool: "bool"}
    if annotation in simple:
        return simple[annotation]
    if origin in (collections.abc.Sequence, list, tuple) and args and (len(args) == 1 or args[1] is Ellipsis):
        return {"number": "vector", "vector": "vectors"}.get(_shape(args[0]) or "")
    return None


def _numbers(x: Any) -> list[Any]:
    """The numbers of a number or of (nested) lists of them, flattened."""
    return [y for e in x for y in _numbers(e)] if isinstance(x, list) else [x]


def _shape_problem(v: Any, shape: str) -> str | None:
    """Why ``v`` is not of ``shape`` (see :func:`_shape`) or holds a number beyond the cap; ``None``
    when it is fine."""
    def vector(x: Any) -> bool:
        return isinstance(x, list) and bool(x) and all(_finite_number(e) for e in x)

    ok, wanted = {
        "string": (isinstance(v, str), "a string"),
        "bool": (isinstance(v, bool), "true or false"),
        "integer": (isinstance(v, int) and not isinstance(v, bool), "an integer"),
        "number": (_finite_number(v), "a finite number"),
        "vector": (vector(v), "a non-empty list of finite numbers"),
        "vectors": (isinstance(v, list) and bool(v) and all(vector(e) for e in v),
                    "a non-empty list of non-empty lists of finite numbers"),
    }[shape]
    if not ok:
        return f"must be {wanted}, got {v!r}"
    if shape in ("number", "vector", "vectors"):
        problem = magnitude_problem(_numbers(v))
        return problem if shape == "number" or not problem else "every entry " + problem
    return None


def _param_problem(v: Any, default: Any, annotation: Any = None) -> str | None:
    """Why ``v`` cannot be a path or time-law parameter annotated ``annotation`` (see :func:`_shape`)
    whose default is ``default``: without a known annotation, numbers finite, lists of finite
    numbers or of such lists, a string where the default is one, an integer where the default is
    one; every number within :data:`MAX_MAGNITUDE`.  ``None`` when it can."""
    shape = _shape(annotation)
    if shape is not None:
        return _shape_problem(v, shape)

    def finite_numbers(x) -> bool:
        if isinstance(x, list):
            return bool(x) and all(finite_numbers(e) for e in x)
        return _finite_number(x)

    if isinstance(default, str):
        return None if isinstance(v, str) else f"must be a string, got {v!r}"
    if isinstance(default, int) and not isinstance(default, bool):
        return None if isinstance(v, int) and not isinstance(v, bool) else f"must be an integer, got {v!r}"
    if isinstance(default, float):
        return _shape_problem(v, "number")
    if isinstance(v, (str, bool)):
        return None
    if not finite_numbers(v):
        return f"must be a finite number or a list of finite numbers, got {v!r}"
    return magnitude_problem(_numbers(v))


def _annotations(cls: Any) -> dict[str, Any]:
    """The evaluated annotations of a kind's constructor (none where they cannot be evaluated)."""
    try:
        return typing.get_type_hints(cls.__init__ if isinstance(cls, type) else cls)
    except Exception:  # a plugin's annotation that does not evaluate: its defaults decide
        return {}


def _kind(file: Path, reader: _Reader, registry) -> KindSpec:
    """A ``kind`` and the keyword arguments of its constructor (``needs_robot`` kinds get the
    robot at prepare time; it is not a key)."""
    kind = reader.get("kind", "str")
    try:
        cls = registry.resolve(kind)
    except UnknownName as exc:
        raise reader.error("kind", str(exc)) from None
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        raise reader.error("kind", f"{kind!r} is not a class or function that takes keyword arguments") from None
    params: dict[str, Any] = {}
    hints = _annotations(cls)
    reserved = {"robot"} if getattr(cls, "needs_robot", False) else set()
    for pname, p in sig.parameters.items():
        if pname in reserved or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if pname in reader.table:
            reader.used.add(pname)
            problem = _param_problem(reader.table[pname], p.default, hints.get(pname))
            if problem:
                raise reader.error(pname, problem)
            params[pname] = reader.table[pname]
        elif p.default is inspect.Parameter.empty:
            raise reader.error(pname, f"missing value (needed by {kind!r})")
    reader.done()
    return KindSpec(kind, params)


# --- noise and runs ---------------------------------------------------------------


def noise_spec(file: Path | str, v: Any, key: str) -> NoiseSpec | None:
    """A ``noise = { ... }`` table as a :class:`NoiseSpec` (``None`` for no table)."""
    if v is None:
        return None
    if not isinstance(v, dict):
        raise ConfigError(file, key, "must be a table like { kind = \"uniform\", q_pp = 0.02, qdot_pp = 0.08, seed = 1 }")
    rd = _Reader(Path(file), v, key)
    kind = rd.get("kind", "str", "uniform")
    if kind not in ("uniform", "gaussian"):
        raise rd.error("kind", f"must be 'uniform' or 'gaussian', got {kind!r}")
    q_pp = rd.get("q_pp", "float", 0.0)
    qdot_pp = rd.get("qdot_pp", "float", 0.0)
    seed = rd.get("seed", "int", 0)
    nan_rate = rd.get("nan_rate", "float", 0.0)
    for k, x in (("q_pp", q_pp), ("qdot_pp", qdot_pp)):
        if x < 0:
            raise rd.error(k, f"must be >= 0, got {x}")
    if not 0.0 <= nan_rate < 1.0:
        raise rd.error("nan_rate", f"must be in [0, 1), got {nan_rate}")
    if seed < 0:
        raise rd.error("seed", f"must be >= 0, got {seed}")
    rd.done()
    return NoiseSpec(kind, q_pp, qdot_pp, seed, nan_rate)


def scaler_and_options(file: Path | str, key: str, scaler: str, options: dict[str, Any]) -> tuple[str, dict]:
    """A scaler name that resolves, and its effective options; errors name ``key`` (the run's)."""
    try:
        return scaler, scalers.effective(scaler, options)
    except scalers.UnknownName as exc:
        raise ConfigError(file, f"{key}.scaler", str(exc)) from None
    except scalers.OptionError as exc:
        raise ConfigError(file, f"{key}.options.{exc.option}", exc.message) from None


def _run(file: Path, i: int, table: Any) -> RunSpec:
    if not isinstance(table, dict):
        raise ConfigError(file, f"run[{i}]", "must be a table")
    rr = _Reader(file, table, f"run[{i}]")
    name = check_name(file, f"run[{i}].name", rr.get("name", "str"))
    scaler, options = scaler_and_options(file, f"run[{i}]", rr.get("scaler", "str"), rr.get("options", "table", {}))
    rr.used.add("noise")
    noise = noise_spec(file, table.get("noise"), f"run[{i}].noise")
    mass_scale = rr.get("mass_scale", "float", 1.0, positive=True)
    friction_scale = rr.get("friction_scale", "float", 1.0)
    if friction_scale < 0:
        raise rr.error("friction_scale", f"must be >= 0, got {friction_scale}")
    lo, hi = SCALE_RANGE
    if not lo <= mass_scale <= hi:
        raise rr.error("mass_scale", f"must be in [{lo:g}, {hi:g}] (the controller's masses over the plant's), "
                       f"got {mass_scale:g}")
    if friction_scale > hi:
        raise rr.error("friction_scale", f"must be in [0, {hi:g}] (the controller's friction over the plant's), "
                       f"got {friction_scale:g}")
    rr.done()
    return RunSpec(name, scaler, options, noise, mass_scale, friction_scale)


# --- the sections --------------------------------------------------------------------


def _model_ref(file: Path, reader: _Reader) -> str:
    """The model as a portable reference (a built-in model's name, ``example-robot-data:<alias>`` or
    ``example-robot-data:<path under robots/>``: every machine has them) or an absolute file path
    (an MJCF file, or a URDF file when it ends in ``.urdf``).  Whether an ``example-robot-data:``
    file is installed is for :func:`atls.experiment.prepare.prepare` to find out."""
    text = reader.get("model", "str")
    if text.startswith(robot_data.PREFIX):
        problem = robot_data.reference_problem(text)
        if problem:
            raise reader.error("model", problem)
        return text
    p = Path(text)
    builtin = builtins.model_file(text)
    c = p if p.is_absolute() else Path(file).parent / p
    if c.is_file():
        c = c.resolve()
        return c.stem if c.parent == builtins.models_dir().resolve() else str(c)
    if builtin is not None:
        return builtin.stem
    hint = (f"; example-robot-data's {text} is {robot_data.PREFIX}{text}" if text in robot_data.ALIASES else "")
    raise reader.error("model", f"model {text!r} not found (looked beside the config and among the built-in "
                       f"models: {', '.join(builtins.model_names())}){hint}")


def _urdf_options(rb: _Reader) -> UrdfOptions:
    fixed: tuple[str, ...] = ()
    if "fixed_joints" in rb.table:
        rb.used.add("fixed_joints")
        v = rb.table["fixed_joints"]
        if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v) or len(set(v)) != len(v):
            raise rb.error("fixed_joints", f"must be a list of distinct joint names, got {v!r}")
        fixed = tuple(v)
    per_joint: dict[str, tuple[tuple[str, float], ...]] = {}
    for k in ("effort", "velocity"):
        if k in rb.table:
            rb.used.add(k)
            table = rb.table[k]
            if not isinstance(table, dict) or not table or any(
                    not _finite_number(x) or not 0 < x <= MAX_MAGNITUDE for x in table.values()):
                by_name = " (by joint name, not a list in joint order)" if isinstance(table, list) else ""
                raise rb.error(k, f"must be a table of joint names to numbers in (0, {MAX_MAGNITUDE:g}], like "
                               f"{k} = {{ joint1 = 10.0, joint2 = 5.0 }}{by_name}, got {table!r}")
            per_joint[k] = tuple((name, float(x)) for name, x in table.items())
    return UrdfOptions(fixed, rb.get("tool_frame", "str", None), per_joint.get("effort", ()),
                       per_joint.get("velocity", ()))


def _interface(rb: _Reader) -> dict[str, float | tuple[float, ...]]:
    """The interface-limit keys given (:data:`~atls.experiment.spec.INTERFACE_KEYS`), each > 0: a
    per-joint one a number (every joint) or a list of one per joint, ``tool_speed_max`` a number; or
    ``"none"``: the model's limit of that name dropped."""
    out: dict[str, float | tuple[float, ...]] = {}
    for k in INTERFACE_KEYS:
        if k not in rb.table:
            continue
        v = rb.table[k]
        if v == "none":  # the model's limit dropped (panda_jerk: Franka's limits but the torque rate)
            rb.used.add(k)
            out[k] = "none"
        elif isinstance(v, list) and k != "tool_speed_max":
            out[k] = rb.get(k, "vector", positive=True)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = rb.get(k, "float", positive=True)
        else:
            wanted = ("a number [m/s]" if k == "tool_speed_max" else "a number (every joint) or a list of one per joint"
                      ) + ', or "none" (no such limit, whatever the model declares)' 
            raise rb.error(k, f"must be {wanted}, got {v!r}")
    return out


def _robot(file: Path, doc: dict) -> tuple[str, dict[str, tuple[float, ...]], UrdfOptions,
                                          dict[str, float | tuple[float, ...]]]:
    """The model reference, the limit overrides (one number per joint), a URDF model's own keys (and
    the tool frame) and the interface-limit overrides."""
    rb = _section(file, doc, "robot")
    model = _model_ref(file, rb)
    limits: dict[str, tuple[float, ...]] = {}
    for k in ("tau_max", "qdot_max"):
        if k in rb.table:
            limits[k] = rb.get(k, "vector", positive=True)
    for k in ("tau_min", "qdot_min"):
        if k in rb.table:
            v = rb.get(k, "vector")
            if any(x >= 0 for x in v):
                raise rb.error(k, f"every entry must be < 0, got {list(v)}")
            limits[k] = v
    urdf = _urdf_options(rb)
    urdf_only = [k for k in ("fixed_joints", "effort", "velocity") if k in rb.table]
    if urdf_only and not robot_data.is_urdf_reference(model):
        raise rb.error(urdf_only[0], f"applies to URDF models only; {rb.table['model']!r} is an MJCF model")
    interface = _interface(rb)
    rb.done()
    return model, limits, urdf, interface


def _plant(file: Path, doc: dict) -> tuple[str | None, float | None, bool]:
    pl = _section(file, doc, "plant", required=False)
    integrator = pl.get("integrator", "str", None)
    if integrator is not None and integrator.upper() not in INTEGRATORS:
        raise pl.error("integrator", f"must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    timestep = pl.get("timestep", "float", None, positive=True) if "timestep" in pl.table else None
    velocity_saturation = pl.get("velocity_saturation", "bool", True)
    pl.done()
    return integrator, timestep, velocity_saturation


def _controller(file: Path, doc: dict) -> tuple[tuple[float, ...], tuple[float, ...], bool]:
    ct = _section(file, doc, "controller")
    kp = ct.get("kp", "vector", positive=True)
    kv = ct.get("kv", "vector", positive=True)
    torque_saturation = ct.get("torque_saturation", "bool", True)
    ct.done()
    if len(kp) != len(kv):
        short = "kp" if len(kp) < len(kv) else "kv"
        raise ct.error(short, f"kp has {len(kp)} entries, kv has {len(kv)}: they need one per joint")
    return kp, kv, torque_saturation


def _constraints(file: Path, doc: dict) -> tuple[KindSpec, ...]:
    """The ``[[constraint]]`` tables: constraints of one's own for the third-order KBE, each a ``kind`` of
    :data:`atls.core.constraints.CONSTRAINTS` (a built-in, an ``atls.constraints`` entry point or
    ``module:attribute``) and the keyword arguments of its constructor."""
    raw = doc.get("constraint", [])
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise ConfigError(file, "constraint", "must be an array of tables: [[constraint]] with kind = ...")
    return tuple(_kind(file, _Reader(file, t, f"constraint[{i}]"), constraints.CONSTRAINTS)
                 for i, t in enumerate(raw))


def _runs(file: Path, doc: dict) -> tuple[RunSpec, ...]:
    runs_raw = doc.get("run")
    if not isinstance(runs_raw, list) or not runs_raw:
        raise ConfigError(file, "run", "missing: at least one [[run]] table is needed")
    runs: list[RunSpec] = []
    for i, table in enumerate(runs_raw):
        spec = _run(file, i, table)
        if any(r.name == spec.name for r in runs):
            raise ConfigError(file, f"run[{i}].name", f"duplicate run name {spec.name!r}")
        runs.append(spec)
    return tuple(runs)


def parse_experiment(file: Path | str, doc: dict) -> Experiment:
    """Validate a parsed TOML document (or any dict of the same shape); ``file`` names it in errors."""
    file = Path(file)
    if "suite" in doc:
        raise ConfigError(file, "suite", f"this is a benchmark suite, not an experiment: run it with "
                          f"`atls bench {file.stem if builtins.experiment_file(file.stem) == file else file}`")
    for k in doc:
        if k not in SECTIONS:
            raise ConfigError(file, k, f"unknown section; known: {', '.join(sorted(SECTIONS))}")
    ex = _section(file, doc, "experiment")
    name = check_name(file, "experiment.name", ex.get("name", "str"))
    description = ex.get("description", "str", "")
    duration = ex.get("duration", "float", positive=True)
    sample_time = ex.get("sample_time", "float", 1e-3, positive=True)
    ex.done()
    if duration / sample_time > MAX_SAMPLES:
        raise ex.error("duration", f"{duration} s at {sample_time} s per sample is more than {MAX_SAMPLES:.0e} "
                       "samples (the log is kept in memory)")
    if duration < MIN_SAMPLES * sample_time * (1 - 1e-9):
        raise ex.error("duration", f"{duration:g} s is less than {MIN_SAMPLES} samples of experiment.sample_time "
                       f"({sample_time:g} s): a run must cover at least {MIN_SAMPLES * sample_time:g} s")
    model, limits, urdf, interface = _robot(file, doc)
    integrator, timestep, velocity_saturation = _plant(file, doc)
    problem = physics_steps_problem(duration, timestep) if timestep is not None else None
    if problem:
        raise ConfigError(file, "plant.timestep", problem)
    kp, kv, torque_saturation = _controller(file, doc)
    path = _kind(file, _section(file, doc, "path"), paths.KINDS)
    timelaw = _kind(file, _section(file, doc, "timelaw"), timelaws.KINDS)
    return Experiment(
        source=file.resolve() if file.exists() else file, name=name, description=description,
        duration=duration, sample_time=sample_time, model=model, limits=limits, integrator=integrator,
        timestep=timestep, velocity_saturation=velocity_saturation, kp=kp, kv=kv,
        torque_saturation=torque_saturation, path=path, timelaw=timelaw, runs=_runs(file, doc), raw=doc,
        urdf=urdf, interface=interface, constraints=_constraints(file, doc),
    )


def physics_steps_problem(duration: float, timestep: float) -> str | None:
    """Why a run of ``duration`` at ``timestep`` per physics step is refused (more than
    :data:`MAX_PHYSICS_STEPS` steps), or ``None``."""
    steps = duration / timestep
    if steps <= MAX_PHYSICS_STEPS:
        return None
    return (f"{timestep:g} s per physics step makes {steps:.3g} steps for experiment.duration = {duration:g} s, "
            f"more than {MAX_PHYSICS_STEPS:.0e} per run (hours of simulation): use a coarser timestep")


def resolve_config(ref: str | Path) -> Path:
    """A config file given as a path, or a built-in experiment's name (``paper_cartesian``)."""
    p = Path(ref)
    if p.is_file() or p.is_dir():
        return p
    builtin = builtins.experiment_file(str(ref))
    return builtin if builtin is not None else p


def load_experiment(ref: str | Path) -> Experiment:
    """Read and validate one experiment config: a file, or a built-in experiment's name."""
    file = resolve_config(ref)
    if file.is_dir():
        raise ConfigError(file, "", "is a folder, not a config file")
    if not file.is_file():
        raise ConfigError(file, "", "no such config file, nor a built-in experiment (built-in: "
                          + ", ".join(builtins.experiment_names()) + ")")
    return parse_experiment(file, read_toml(file))


def read_toml(file: Path) -> dict[str, Any]:
    """The TOML document of ``file``; a ConfigError naming the file for text that is not TOML or UTF-8."""
    try:
        return tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(file, "", f"not UTF-8 text: {exc}") from None
