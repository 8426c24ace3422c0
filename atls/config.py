"""Experiment configs: TOML (or a dict) turned into frozen, validated data.

Nothing here builds a robot, a path or a scaler: :func:`atls.prepare.prepare`
does that once, and checks what needs the model.  What is checked here is
everything the text alone decides: sections and keys, types and ranges,
names of scalers and of path and time-law kinds (and the keys their
constructors take), scaler options against their declarations.  An invalid
config raises :class:`ConfigError`, whose message names the file and the key
(``paper.toml: path.x_end: must be a finite number, got inf``).

Sections: ``[experiment]`` (name, description, duration, sample_time),
``[robot]`` (model: a built-in name, an MJCF or URDF file, or ``example-robot-data:<alias or
path>``; optional limit overrides; for a URDF ``fixed_joints``, ``tool_frame``, ``effort``,
``velocity``), ``[plant]`` (integrator,
timestep, velocity_saturation), ``[controller]`` (kp, kv, torque_saturation),
``[path]``, ``[timelaw]``, one or more ``[[run]]`` tables (name, scaler,
options, noise, mass_scale, friction_scale), and ``[sweep]`` (read by
:mod:`atls.sweep`).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from atls import data
from atls.errors import ConfigError
from atls.noise import NoiseSpec

__all__ = ["ConfigError", "Experiment", "RunSpec", "KindSpec", "UrdfOptions", "load_experiment", "parse_experiment",
           "resolve_config", "check_name", "noise_spec", "read_toml", "INTEGRATORS", "MAX_SAMPLES", "NAME_PATTERN"]

INTEGRATORS = ("RK4", "EULER", "IMPLICIT", "IMPLICITFAST")
MAX_SAMPLES = 10_000_000
"""Most control samples of one run (a run keeps its log in memory)."""

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""Experiment and run names: portable file and entity names (letters, digits, ``. _ -``, not first)."""

SECTIONS = ("experiment", "robot", "plant", "controller", "path", "timelaw", "run", "sweep", "expected")


@dataclass(frozen=True)
class RunSpec:
    """One run: a scaler with its effective options (defaults filled in), optional noise, and an
    optional model mismatch (the controller's and KBE's masses and friction scaled by these
    factors while the plant keeps the true ones)."""

    name: str
    scaler: str
    options: dict[str, Any] = field(default_factory=dict)
    noise: NoiseSpec | None = None
    mass_scale: float = 1.0
    friction_scale: float = 1.0


@dataclass(frozen=True)
class KindSpec:
    """A path or time-law: its ``kind`` name and the keyword arguments of its constructor."""

    kind: str
    params: dict[str, Any]


@dataclass(frozen=True)
class UrdfOptions:
    """The ``[robot]`` keys of a URDF model: the joints welded (at 0), the link of the tool
    frame, and effort / velocity limits by joint name where the URDF has none."""

    fixed_joints: tuple[str, ...] = ()
    tool_frame: str | None = None
    effort: tuple[tuple[str, float], ...] = ()
    velocity: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Experiment:
    """One validated config.  Plain data: it pickles, so runs can go to worker processes.

    ``model`` is a portable reference (a built-in model's name, ``example-robot-data:<alias>`` or
    ``example-robot-data:<path under robots/>``) or the absolute path of an MJCF or URDF file;
    ``limits`` the ``[robot]`` limit overrides (``tau_max`` ... one number per joint), ``urdf`` the
    keys of a URDF model.
    """

    source: Path
    name: str
    description: str
    duration: float
    sample_time: float
    model: str
    limits: dict[str, tuple[float, ...]]
    integrator: str | None
    timestep: float | None
    velocity_saturation: bool
    kp: tuple[float, ...]
    kv: tuple[float, ...]
    torque_saturation: bool
    path: KindSpec
    timelaw: KindSpec
    runs: tuple[RunSpec, ...]
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    urdf: UrdfOptions = UrdfOptions()

    def run(self, name: str) -> RunSpec:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)

    def replace(self, **changes: Any) -> "Experiment":
        return dataclasses.replace(self, **changes)

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.sample_time)) + 1


# --- small typed readers -------------------------------------------------------


def _finite_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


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
        if kind == "vector":
            if not isinstance(v, list) or not v or not all(_finite_number(x) for x in v):
                raise self.error(k, f"must be a non-empty list of finite numbers, got {v!r}")
            v = tuple(float(x) for x in v)
            if positive and any(x <= 0 for x in v):
                raise self.error(k, f"every entry must be > 0, got {list(v)}")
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


def _param_problem(v: Any, default: Any) -> str | None:
    """Why ``v`` cannot be a path or time-law parameter whose default is ``default``
    (numbers finite, lists of finite numbers or of such lists, a string where the
    default is one, an integer where the default is one); ``None`` when it can."""

    def finite_numbers(x) -> bool:
        if isinstance(x, list):
            return bool(x) and all(finite_numbers(e) for e in x)
        return _finite_number(x)

    if isinstance(default, str):
        return None if isinstance(v, str) else f"must be a string, got {v!r}"
    if isinstance(default, int) and not isinstance(default, bool):
        return None if isinstance(v, int) and not isinstance(v, bool) else f"must be an integer, got {v!r}"
    if isinstance(default, float):
        return None if _finite_number(v) else f"must be a finite number, got {v!r}"
    if isinstance(v, (str, bool)):
        return None
    if not finite_numbers(v):
        return f"must be a finite number or a list of finite numbers, got {v!r}"
    return None


def _kind(file: Path, reader: _Reader, registry) -> KindSpec:
    """A ``kind`` and the keyword arguments of its constructor (``needs_robot`` kinds get the
    robot at prepare time; it is not a key)."""
    from atls.registry import UnknownName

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
    reserved = {"robot"} if getattr(cls, "needs_robot", False) else set()
    for pname, p in sig.parameters.items():
        if pname in reserved or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if pname in reader.table:
            reader.used.add(pname)
            problem = _param_problem(reader.table[pname], p.default)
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
    from atls import scalers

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
    rr.done()
    return RunSpec(name, scaler, options, noise, mass_scale, friction_scale)


# --- the sections --------------------------------------------------------------------


def _model_ref(file: Path, reader: _Reader) -> str:
    """The model as a portable reference (a built-in model's name, ``example-robot-data:<alias>`` or
    ``example-robot-data:<path under robots/>``: every machine has them) or an absolute file path
    (an MJCF file, or a URDF file when it ends in ``.urdf``).  Whether an ``example-robot-data:``
    file is installed is for :func:`atls.prepare.prepare` to find out."""
    from atls import robot_data

    text = reader.get("model", "str")
    if text.startswith(robot_data.PREFIX):
        problem = robot_data.reference_problem(text)
        if problem:
            raise reader.error("model", problem)
        return text
    p = Path(text)
    builtin = data.model_file(text)
    c = p if p.is_absolute() else Path(file).parent / p
    if c.is_file():
        c = c.resolve()
        return c.stem if c.parent == data.models_dir().resolve() else str(c)
    if builtin is not None:
        return builtin.stem
    hint = (f"; example-robot-data's {text} is {robot_data.PREFIX}{text}" if text in robot_data.ALIASES else "")
    raise reader.error("model", f"model {text!r} not found (looked beside the config and among the built-in "
                       f"models: {', '.join(data.model_names())}){hint}")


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
            table = rb.get(k, "table")
            if not table or any(not _finite_number(x) or x <= 0 for x in table.values()):
                raise rb.error(k, f"must be a table of joint names to numbers > 0, like {{ joint1 = 10.0 }}, "
                               f"got {table!r}")
            per_joint[k] = tuple((name, float(x)) for name, x in table.items())
    return UrdfOptions(fixed, rb.get("tool_frame", "str", None), per_joint.get("effort", ()),
                       per_joint.get("velocity", ()))


def _robot(file: Path, doc: dict) -> tuple[str, dict[str, tuple[float, ...]], UrdfOptions]:
    """The model reference, the limit overrides (one number per joint) and a URDF model's own keys."""
    from atls import robot_data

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
    urdf_only = [k for k in ("fixed_joints", "tool_frame", "effort", "velocity") if k in rb.table]
    if urdf_only and not robot_data.is_urdf_reference(model):
        raise rb.error(urdf_only[0], f"applies to URDF models only; {rb.table['model']!r} is an MJCF model")
    rb.done()
    return model, limits, urdf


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
    from atls import paths, timelaws

    file = Path(file)
    if "suite" in doc:
        raise ConfigError(file, "suite", f"this is a benchmark suite, not an experiment: run it with "
                          f"`atls bench {file.stem if data.experiment_file(file.stem) == file else file}`")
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
    model, limits, urdf = _robot(file, doc)
    integrator, timestep, velocity_saturation = _plant(file, doc)
    kp, kv, torque_saturation = _controller(file, doc)
    path = _kind(file, _section(file, doc, "path"), paths.KINDS)
    timelaw = _kind(file, _section(file, doc, "timelaw"), timelaws.KINDS)
    return Experiment(
        source=file.resolve() if file.exists() else file, name=name, description=description,
        duration=duration, sample_time=sample_time, model=model, limits=limits, integrator=integrator,
        timestep=timestep, velocity_saturation=velocity_saturation, kp=kp, kv=kv,
        torque_saturation=torque_saturation, path=path, timelaw=timelaw, runs=_runs(file, doc), raw=doc,
        urdf=urdf,
    )


def resolve_config(ref: str | Path) -> Path:
    """A config file given as a path, or a built-in experiment's name (``paper_cartesian``)."""
    p = Path(ref)
    if p.is_file() or p.is_dir():
        return p
    builtin = data.experiment_file(str(ref))
    return builtin if builtin is not None else p


def load_experiment(ref: str | Path) -> Experiment:
    """Read and validate one experiment config: a file, or a built-in experiment's name."""
    file = resolve_config(ref)
    if file.is_dir():
        raise ConfigError(file, "", "is a folder, not a config file")
    if not file.is_file():
        raise ConfigError(file, "", "no such config file, nor a built-in experiment (built-in: "
                          + ", ".join(data.experiment_names()) + ")")
    return parse_experiment(file, read_toml(file))


def read_toml(file: Path) -> dict[str, Any]:
    """The TOML document of ``file``; a ConfigError naming the file for text that is not TOML or UTF-8."""
    try:
        return tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(file, "", f"not UTF-8 text: {exc}") from None
