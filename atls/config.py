"""Experiment configs: TOML files, validated into frozen dataclasses.

An invalid config raises :class:`ConfigError`, whose message names the file
and the key (``paper.toml: path.x_end: must be greater than path.x_start``);
the CLI prints it and exits with status 2.  Paths and time-laws are data: a
``kind`` and its parameters, never code to evaluate.

Sections: ``[experiment]`` (name, description, duration, sample_time),
``[robot]`` (model and optional limit overrides), ``[plant]`` (integrator,
timestep, velocity_saturation), ``[controller]`` (kp, kv, torque_saturation),
``[path]``, ``[timelaw]``, and one or more ``[[run]]`` tables (name, scaler,
options, noise).
"""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from atls import paths as paths_mod
from atls import taskpaths as taskpaths_mod
from atls import timelaws as timelaws_mod
from atls.noise import NoiseSpec

__all__ = ["ConfigError", "Experiment", "RunSpec", "load_experiment", "PATH_KINDS", "TIMELAW_KINDS",
           "REPO_ROOT", "MODELS_DIR", "DEFAULT_CONFIG"]

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
DEFAULT_CONFIG = REPO_ROOT / "experiments" / "paper_cartesian.toml"

PATH_KINDS: dict[str, Any] = {
    "ellipse": paths_mod.Ellipse,
    "joint_spline": paths_mod.JointSpline,
    "task_ellipse": taskpaths_mod.TaskEllipse,
    "task_line": taskpaths_mod.TaskLine,
}
TIMELAW_KINDS: dict[str, Any] = {
    "piecewise_polynomial": timelaws_mod.PiecewisePolynomial,
    "trapezoidal": timelaws_mod.Trapezoidal,
}
INTEGRATORS = ("RK4", "EULER", "IMPLICIT", "IMPLICITFAST")
MAX_SAMPLES = 10_000_000
"""Most control samples of one run (a run keeps its log in memory)."""


class ConfigError(ValueError):
    """A config problem, located by file and key."""

    def __init__(self, file: Path | str, key: str, message: str) -> None:
        self.file, self.key, self.message = str(file), key, message
        super().__init__(f"{file}: {key}: {message}" if key else f"{file}: {message}")


@dataclass(frozen=True)
class RunSpec:
    """One run: a scaler with its options, optional noise, and an optional model
    mismatch (the controller's and KBE's masses and friction scaled by these
    factors while the plant keeps the true ones)."""

    name: str
    scaler: str
    options: dict[str, Any] = field(default_factory=dict)
    noise: NoiseSpec | None = None
    mass_scale: float = 1.0
    friction_scale: float = 1.0


@dataclass(frozen=True)
class Experiment:
    """One validated config.  Plain data: it pickles, so runs can go to worker processes."""

    source: Path
    name: str
    description: str
    duration: float
    sample_time: float
    model: Path
    limits: dict[str, tuple[float, ...]]
    integrator: str | None
    timestep: float | None
    velocity_saturation: bool
    kp: tuple[float, ...]
    kv: tuple[float, ...]
    torque_saturation: bool
    path: dict[str, Any]
    timelaw: dict[str, Any]
    runs: tuple[RunSpec, ...]
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def run(self, name: str) -> RunSpec:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)


# --- small typed readers -------------------------------------------------------


class _Reader:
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
        if kind == "str":
            if not isinstance(v, str) or not v:
                raise self.error(k, f"must be a non-empty string, got {v!r}")
        elif kind == "bool":
            if not isinstance(v, bool):
                raise self.error(k, f"must be true or false, got {v!r}")
        elif kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.error(k, f"must be an integer, got {v!r}")
        elif kind == "float":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.error(k, f"must be a finite number, got {v!r}")
            v = float(v)
            if positive and v <= 0:
                raise self.error(k, f"must be > 0, got {v}")
        elif kind == "vector":
            if not isinstance(v, list) or not v or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
            ):
                raise self.error(k, f"must be a non-empty list of finite numbers, got {v!r}")
            v = tuple(float(x) for x in v)
            if positive and any(x <= 0 for x in v):
                raise self.error(k, f"every entry must be > 0, got {list(v)}")
        elif kind == "table":
            if not isinstance(v, dict):
                raise self.error(k, f"must be a table, got {v!r}")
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


def _kind_params(file: Path, reader: _Reader, kinds: dict[str, Any], model: Path | None = None) -> dict[str, Any]:
    """A ``kind`` and the parameters of its constructor, checked by building it once.
    Kinds that need the robot (task-space paths) get the model file as ``model``."""
    kind = reader.get("kind", "str")
    if kind not in kinds:
        raise reader.error("kind", f"unknown kind {kind!r}; known: {', '.join(sorted(kinds))}")
    cls = kinds[kind]
    sig = inspect.signature(cls.__init__)
    params = {}
    needs_model = getattr(cls, "needs_model", False)
    for pname, p in list(sig.parameters.items())[1:]:
        if needs_model and pname == "model":
            continue
        if pname in reader.table:
            reader.used.add(pname)
            v = reader.table[pname]
            problem = _param_problem(v, p.default)
            if problem:
                raise reader.error(pname, problem)
            params[pname] = v
        elif p.default is inspect.Parameter.empty:
            raise reader.error(pname, f"missing value (needed by {kind!r})")
    reader.done()
    try:
        cls(**params, **({"model": str(model)} if needs_model else {}))
    except (ValueError, TypeError, ArithmeticError) as exc:
        raise ConfigError(file, reader.prefix, f"invalid {kind!r}: {_last_line(exc)}") from None
    return {"kind": kind, **params}


def _param_problem(v: Any, default: Any) -> str | None:
    """Why ``v`` cannot be a path or time-law parameter whose default is ``default``
    (numbers finite, lists of finite numbers or of such lists, a string where the
    default is one, an integer where the default is one); ``None`` when it can."""

    def finite_numbers(x) -> bool:
        if isinstance(x, list):
            return bool(x) and all(finite_numbers(e) for e in x)
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    if isinstance(default, str):
        return None if isinstance(v, str) else f"must be a string, got {v!r}"
    if isinstance(default, int) and not isinstance(default, bool):
        return None if isinstance(v, int) and not isinstance(v, bool) else f"must be an integer, got {v!r}"
    if isinstance(default, float):
        return None if finite_numbers(v) and not isinstance(v, list) else f"must be a finite number, got {v!r}"
    if isinstance(v, str):
        return None
    if not finite_numbers(v):
        return f"must be a finite number or a list of finite numbers, got {v!r}"
    return None


def _noise(file: Path, v: Any, key: str) -> NoiseSpec | None:
    if v is None:
        return None
    if not isinstance(v, dict):
        raise ConfigError(file, key, "must be a table like { kind = \"uniform\", q_pp = 0.02, qdot_pp = 0.08, seed = 1 }")
    rd = _Reader(file, v, key)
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


def check_scaler_options(file: Path, key: str, scaler: str, options: dict[str, Any]) -> dict[str, Any]:
    """The options of a scaler, checked against the names and types it registered
    (integers accepted for floats); a ``torque_margin`` must lie in [0, 1)."""
    from atls import scalers

    allowed = scalers.options_of(scaler)
    checked = {}
    for ok, ov in options.items():
        if ok not in allowed:
            raise ConfigError(file, f"{key}.{ok}", f"unknown option of scaler {scaler!r}"
                              + (f"; known: {', '.join(sorted(allowed))}" if allowed else "; it takes none"))
        want = allowed[ok]
        if want is float and isinstance(ov, int) and not isinstance(ov, bool):
            ov = float(ov)
        if not isinstance(ov, want) or (isinstance(ov, bool) and want is not bool):
            raise ConfigError(file, f"{key}.{ok}", f"must be of type {getattr(want, '__name__', want)}, got {ov!r}")
        if ok == "torque_margin" and not 0.0 <= ov < 1.0:
            raise ConfigError(file, f"{key}.{ok}", f"must be in [0, 1), got {ov}")
        checked[ok] = ov
    return checked


def resolve_model(file: Path, model: str) -> Path | None:
    p = Path(model)
    candidates = [p] if p.is_absolute() else [file.parent / p, MODELS_DIR / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    return None


def load_experiment(file: str | Path) -> Experiment:
    """Read and validate one experiment config."""
    file = Path(file)
    if file.is_dir():
        raise ConfigError(file, "", "is a folder, not a config file")
    if not file.is_file():
        raise ConfigError(file, "", "no such config file")
    try:
        doc = tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(file, "", f"not UTF-8 text: {exc}") from None
    return parse_experiment(file, doc)


def parse_experiment(file: Path, doc: dict) -> Experiment:
    from atls import scalers  # the registry of scaler names and options

    known = {"experiment", "robot", "plant", "controller", "path", "timelaw", "run", "sweep", "expected"}
    for k in doc:
        if k not in known:
            raise ConfigError(file, k, f"unknown section; known: {', '.join(sorted(known))}")

    ex = _section(file, doc, "experiment")
    name = ex.get("name", "str")
    if any(c in name for c in "/\\") or name in (".", ".."):
        raise ex.error("name", f"must be usable as a folder name, got {name!r}")
    description = ex.get("description", "str", "")
    duration = ex.get("duration", "float", positive=True)
    sample_time = ex.get("sample_time", "float", 1e-3, positive=True)
    ex.done()
    if duration / sample_time > MAX_SAMPLES:
        raise ex.error("duration", f"{duration} s at {sample_time} s per sample is more than {MAX_SAMPLES:.0e} "
                       "samples (the log is kept in memory)")

    rb = _section(file, doc, "robot")
    model_name = rb.get("model", "str")
    model = resolve_model(file, model_name)
    if model is None:
        raise rb.error("model", f"model file {model_name!r} not found (looked beside the config and in {MODELS_DIR})")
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
    rb.done()

    pl = _section(file, doc, "plant", required=False)
    integrator = pl.get("integrator", "str", None)
    if integrator is not None and integrator.upper() not in INTEGRATORS:
        raise pl.error("integrator", f"must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    timestep = pl.get("timestep", "float", None, positive=True) if "timestep" in pl.table else None
    velocity_saturation = pl.get("velocity_saturation", "bool", True)
    pl.done()

    ct = _section(file, doc, "controller")
    kp = ct.get("kp", "vector", positive=True)
    kv = ct.get("kv", "vector", positive=True)
    torque_saturation = ct.get("torque_saturation", "bool", True)
    ct.done()
    if len(kp) != len(kv):
        short = "kp" if len(kp) < len(kv) else "kv"
        raise ct.error(short, f"kp has {len(kp)} entries, kv has {len(kv)}: they need one per joint")

    path = _kind_params(file, _section(file, doc, "path"), PATH_KINDS, model)
    timelaw = _kind_params(file, _section(file, doc, "timelaw"), TIMELAW_KINDS)

    runs_raw = doc.get("run")
    if not isinstance(runs_raw, list) or not runs_raw:
        raise ConfigError(file, "run", "missing: at least one [[run]] table is needed")
    runs = []
    seen = set()
    for i, rt in enumerate(runs_raw):
        if not isinstance(rt, dict):
            raise ConfigError(file, f"run[{i}]", "must be a table")
        rr = _Reader(file, rt, f"run[{i}]")
        rname = rr.get("name", "str")
        if rname in seen:
            raise rr.error("name", f"duplicate run name {rname!r}")
        if any(c in rname for c in "/\\"):
            raise rr.error("name", f"must not contain a path separator, got {rname!r}")
        seen.add(rname)
        scaler = rr.get("scaler", "str")
        if scaler not in scalers.names():
            missing = "".join(f"; {m} {why}" for m, why in sorted(scalers.unavailable().items()))
            raise rr.error("scaler", f"unknown scaler {scaler!r}; known: {', '.join(scalers.names())}{missing}")
        options = check_scaler_options(file, f"run[{i}].options", scaler, rr.get("options", "table", {}))
        rr.used.add("noise")
        noise = _noise(file, rt.get("noise"), f"run[{i}].noise")
        mass_scale = rr.get("mass_scale", "float", 1.0, positive=True)
        friction_scale = rr.get("friction_scale", "float", 1.0)
        if friction_scale < 0:
            raise rr.error("friction_scale", f"must be >= 0, got {friction_scale}")
        rr.done()
        runs.append(RunSpec(rname, scaler, dict(options), noise, mass_scale, friction_scale))

    exp = Experiment(
        source=file.resolve(), name=name, description=description, duration=duration,
        sample_time=sample_time, model=model, limits=limits, integrator=integrator,
        timestep=timestep, velocity_saturation=velocity_saturation, kp=kp, kv=kv,
        torque_saturation=torque_saturation, path=path, timelaw=timelaw, runs=tuple(runs), raw=doc,
    )
    _check_against_model(file, exp)
    return exp


def _check_against_model(file: Path, exp: Experiment) -> None:
    """What needs the model: joint count, limits that can hold, timestep dividing the sample time."""
    import numpy as np

    from atls.robots import load_robot

    try:
        robot = load_robot(exp.model, **{k: list(v) for k, v in exp.limits.items()},
                           timestep=exp.timestep, integrator=exp.integrator)
    except (ValueError, OSError) as exc:
        raise ConfigError(file, "robot.model", f"cannot load {exp.model}: {_last_line(exc)}") from None
    n = robot.n
    for k, v in exp.limits.items():
        if len(v) != n:
            raise ConfigError(file, f"robot.{k}", f"has {len(v)} entries, the model has {n} joints")
    for k, v in (("kp", exp.kp), ("kv", exp.kv)):
        if len(v) != n:
            raise ConfigError(file, f"controller.{k}", f"has {len(v)} entries, the model has {n} joints")
    problems = robot.limits.problems()
    if problems:
        key = "robot.tau_max" if "tau" in problems[0] else "robot.qdot_max"
        raise ConfigError(file, key, "limits cannot hold: " + "; ".join(problems)
                          + " (set them in [robot] when the model has none)")
    path = build_path(exp.path, exp.model)
    if path.n != n:
        raise ConfigError(file, "path", f"is a path in {path.n} joints, the model has {n}")
    _check_holds_itself(file, robot, path)
    h = float(robot.mj_model.opt.timestep)
    ratio = exp.sample_time / h
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ConfigError(file, "plant.timestep", f"{h} must divide experiment.sample_time ({exp.sample_time})")
    tl = build_timelaw(exp.timelaw)
    _check_scalers(file, exp, robot, path, tl)
    r0, _, _ = tl.evaluate(0.0)
    ts = np.linspace(0.0, tl.t_end, 4001)
    rs = np.array([tl.evaluate(float(t))[0] for t in ts])
    if np.any(np.diff(rs) < -1e-9 * max(1.0, abs(path.x_end))):
        k = int(np.argmax(np.diff(rs) < -1e-9 * max(1.0, abs(path.x_end))))
        raise ConfigError(file, "timelaw", f"must not decrease (the path is followed forwards): "
                          f"r goes back at t = {ts[k]:.4g} s")
    if abs(r0 - path.x_start) > 1e-9 or abs(tl.r_end - path.x_end) > 1e-6 * max(1.0, abs(path.x_end)):
        raise ConfigError(file, "timelaw", f"must run from path.x_start ({path.x_start}) to path.x_end "
                          f"({path.x_end}); it runs from {r0} to {tl.r_end}")


def _last_line(exc: BaseException) -> str:
    """The last non-empty line of an exception's text (library errors can span several)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


def _check_scalers(file: Path, exp: Experiment, robot, path, timelaw) -> None:
    """Build each run's scaler once, so that an option out of range (or a path it cannot
    handle) is a config error naming the run, not a failure in the middle of a run."""
    import numpy as np

    from atls import scalers
    from atls.robots import InverseDynamics

    dyn = InverseDynamics(robot)
    ctx = scalers.ScalerContext(robot=robot, dynamics=dyn, path=path, timelaw=timelaw, limits=robot.limits,
                                kp=np.array(exp.kp), kv=np.array(exp.kv), T=exp.sample_time,
                                duration=exp.duration)
    built: dict[tuple, None] = {}
    for i, spec in enumerate(exp.runs):
        key = (spec.scaler, tuple(sorted(spec.options.items())))
        if key in built:
            continue
        try:
            scalers.build(spec.scaler, ctx, spec.options)
        except (ValueError, TypeError) as exc:
            raise ConfigError(file, f"run[{i}].options" if spec.options else f"run[{i}].scaler",
                              f"scaler {spec.scaler!r} cannot run this experiment: {_last_line(exc)}") from None
        built[key] = None


def _check_holds_itself(file: Path, robot, path, points: int = 201) -> None:
    """At rest on every point of the path, gravity must be within the torque bounds:
    otherwise U^+ <= 0 or U^- >= 0 there (the arm cannot hold itself) and no scaler helps."""
    import numpy as np

    from atls.robots import InverseDynamics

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


def build_path(spec: dict[str, Any], model: Path | None = None):
    cls = PATH_KINDS[spec["kind"]]
    params = {k: v for k, v in spec.items() if k != "kind"}
    if getattr(cls, "needs_model", False):
        params["model"] = str(model)
    return cls(**params)


def build_timelaw(spec: dict[str, Any]):
    params = {k: v for k, v in spec.items() if k != "kind"}
    return TIMELAW_KINDS[spec["kind"]](**params)
