"""A benchmark suite: a TOML file with a ``[suite]`` section, read into frozen, validated data.

::

    [suite]
    name = "standard"
    description = "the built-in experiments and scalers"
    experiments = ["paper_cartesian", "ur5_ellipse", "../my_arm/my_arm.toml"]
    scalers = ["none", "atls", "my_scalers:Slowdown"]
    seeds = 10                                  # noise seeds 1..10, or a list [1, 7, 9]
    overrides = { "experiment.duration" = 2.0 } # optional: dotted keys set in every experiment

An experiment is a built-in experiment's name or a config file (a relative path is
taken beside the suite file first, then from the working folder); a scaler is a
built-in name, a plugin's name or a ``package.module:attribute`` reference; the
seeds are those of every experiment's noisy runs (an experiment without noise runs
each scaler once; a suite none of whose experiments has a noisy run is warned that
its ``seeds`` go unused).  ``overrides`` are applied to every experiment as
:func:`atls.api.override` applies them.  Every problem is a
:class:`~atls.core.errors.ConfigError` naming the suite file and the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from atls import scalers
from atls.core.errors import ConfigError
from atls.experiment import builtins
from atls.experiment.config import check_name, load_experiment, read_toml
from atls.experiment.override import override
from atls.experiment.spec import ConfigWarning, Experiment
from atls.sim.noise import silent

__all__ = ["Suite", "load_suite", "parse_suite", "is_suite_file", "DEFAULT_SUITE", "SUITE_KEYS"]

DEFAULT_SUITE = "standard"
"""What ``atls bench`` runs when given nothing: ``experiments/standard.toml``."""

SUITE_KEYS = ("name", "description", "experiments", "scalers", "seeds", "overrides")


@dataclass(frozen=True)
class Suite:
    """A validated suite: its experiments (loaded, overrides applied), scalers and noise seeds."""

    source: Path
    name: str
    description: str
    experiments: tuple[Experiment, ...]
    scalers: tuple[str, ...]
    seeds: tuple[int, ...]
    overrides: dict[str, Any] = field(default_factory=dict)

    def with_scalers(self, names: Sequence[str]) -> "Suite":
        """The same suite with other scalers (checked as the suite's own are)."""
        return dataclasses.replace(self, scalers=_scalers(self.source, "scalers", list(names)))

    def override(self, changes: Mapping[str, Any]) -> "Suite":
        """The same suite with ``changes`` (dotted keys) set in every experiment."""
        return dataclasses.replace(self, experiments=tuple(override(e, changes) for e in self.experiments),
                                   overrides={**self.overrides, **changes})


def is_suite_file(path: str | Path) -> bool:
    """Whether the TOML file ``path`` holds a ``[suite]`` section (False when it cannot be read)."""
    try:
        return "suite" in tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _scalers(file: Path, key: str, v: Any) -> tuple[str, ...]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(s, str) and s for s in v):
        raise ConfigError(file, f"suite.{key}", f"must be a non-empty list of scaler names, got {v!r}")
    for i, name in enumerate(v):
        try:
            scalers.REGISTRY.resolve(name)
        except scalers.UnknownName as exc:
            raise ConfigError(file, f"suite.{key}[{i}]", str(exc)) from None
        if name in v[:i]:
            raise ConfigError(file, f"suite.{key}[{i}]", f"scaler {name!r} is listed twice")
    return tuple(v)


def _seeds(file: Path, v: Any) -> tuple[int, ...]:
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise ConfigError(file, "suite.seeds", f"a count of seeds must be >= 1, got {v}")
        return tuple(range(1, v + 1))
    if isinstance(v, list) and v and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
        if len(set(v)) != len(v):
            raise ConfigError(file, "suite.seeds", f"lists a seed twice: {v!r}")
        return tuple(v)
    raise ConfigError(file, "suite.seeds", f"must be a count (seeds 1..N) or a non-empty list of integers >= 0, got {v!r}")


def _experiment_file(file: Path, key: str, ref: Any) -> Path | str:
    """A config file beside the suite, else a built-in name or a path from the working folder."""
    if not isinstance(ref, str) or not ref:
        raise ConfigError(file, key, f"must be a built-in experiment's name or a config file, got {ref!r}")
    beside = Path(file).parent / ref
    if beside.is_file():
        return beside
    if Path(ref).is_file() or builtins.experiment_file(ref) is not None:
        return Path(ref) if Path(ref).is_file() else ref
    raise ConfigError(file, key, f"{ref!r} is neither a config file (looked beside the suite and in the working "
                      "folder) nor a built-in experiment (" + ", ".join(builtins.experiment_names()) + ")")


def _culprit(key: str, overrides: Mapping[str, Any]) -> str | None:
    """The override that an error on ``key`` (an experiment's key) comes from: the one that sets
    ``key``, a table above it or a key inside it; the only one where there is one; else ``None``."""
    def related(k: str) -> bool:
        return any(a == b or a.startswith(b + ".") or a.startswith(b + "[") for a, b in ((key, k), (k, key)))

    matches = [k for k in overrides if related(k)]
    if matches:
        return max(matches, key=len)
    return next(iter(overrides)) if len(overrides) == 1 else None


def _overridden(file: Path, key: str, e: Experiment, overrides: Mapping[str, Any]) -> Experiment:
    """``e`` (the experiment of ``key``) with the suite's ``overrides``: an error they cause names the
    suite file and the override (``suite.overrides.experiment.duration``), then the experiment."""
    try:
        return override(e, overrides)
    except ConfigError as exc:
        culprit = _culprit(exc.key, overrides)
        where = f"{exc.key}: " if exc.key and exc.key != culprit else ""
        listed = "" if culprit else f" (overrides: {', '.join(overrides)})"
        raise ConfigError(file, f"suite.overrides.{culprit}" if culprit else "suite.overrides",
                          f"applied to {key} ({e.name}, {e.source}){listed}: {where}{exc.message}") from None


def _experiments(file: Path, v: Any, overrides: Mapping[str, Any]) -> tuple[Experiment, ...]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v:
        raise ConfigError(file, "suite.experiments", f"must be a non-empty list of experiments, got {v!r}")
    out: list[Experiment] = []
    for i, ref in enumerate(v):
        key = f"suite.experiments[{i}]"
        path = _experiment_file(file, key, ref)
        resolved = path if isinstance(path, Path) else builtins.experiment_file(path)
        if resolved is not None and is_suite_file(resolved):
            raise ConfigError(file, key, f"{ref!r} is a suite, not an experiment")
        e = load_experiment(path)
        if overrides:
            e = _overridden(file, key, e, overrides)
        if any(o.name == e.name for o in out):
            raise ConfigError(file, key, f"experiment name {e.name!r} is used by more than one experiment of the suite")
        out.append(e)
    return tuple(out)


def parse_suite(file: Path | str, doc: Mapping[str, Any]) -> Suite:
    """Validate a parsed suite document (``{"suite": {...}}``); ``file`` names it in errors and is
    where relative experiment files are looked for."""
    file = Path(file)
    if "suite" not in doc:
        raise ConfigError(file, "suite", "missing section: a suite needs a [suite] table")
    extra = sorted(set(doc) - {"suite"})
    if extra:
        raise ConfigError(file, extra[0], "unknown section: a suite file holds only [suite]")
    table = doc["suite"]
    if not isinstance(table, dict):
        raise ConfigError(file, "suite", "must be a table")
    unknown = sorted(set(table) - set(SUITE_KEYS))
    if unknown:
        raise ConfigError(file, f"suite.{unknown[0]}", f"unknown key; known: {', '.join(SUITE_KEYS)}")
    for k in ("name", "experiments", "scalers", "seeds"):
        if k not in table:
            raise ConfigError(file, f"suite.{k}", "missing value")
    name = table["name"]
    if not isinstance(name, str):
        raise ConfigError(file, "suite.name", f"must be a string, got {name!r}")
    check_name(file, "suite.name", name)
    description = table.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(file, "suite.description", f"must be a string, got {description!r}")
    overrides = table.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ConfigError(file, "suite.overrides", 'must be a table of dotted keys, like { "experiment.duration" = 2.0 }')
    scalers = _scalers(file, "scalers", table["scalers"])
    seeds = _seeds(file, table["seeds"])
    experiments = _experiments(file, table["experiments"], overrides)
    _warn_unused_seeds(file, name, experiments)
    return Suite(file.resolve() if file.exists() else file, name, description, experiments, scalers, seeds,
                 dict(overrides))


def _warn_unused_seeds(file: Path, name: str, experiments: Sequence[Experiment]) -> None:
    """A :class:`~atls.experiment.config.ConfigWarning` when no experiment has a noisy run: the seeds are those
    of the noisy runs, so none is used and each scaler runs once per experiment."""
    if any(not silent(r.noise) for e in experiments for r in e.runs):
        return
    warnings.warn(f"{file}: suite.seeds: no experiment of suite {name!r} has a noisy run ([[run]] noise), so its "
                  "seeds are not used: each scaler runs once per experiment, noise-free", ConfigWarning, stacklevel=3)


def _suite_file(ref: str | Path) -> Path:
    p = Path(ref)
    if p.is_file():
        return p
    builtin = builtins.experiment_file(str(ref))
    if builtin is not None and is_suite_file(builtin):
        return builtin
    suites = [n for n in builtins.experiment_names() if is_suite_file(builtins.experiment_file(n))]
    raise ConfigError(p, "", "no such suite file, nor a built-in suite (built-in: " + ", ".join(suites) + ")")


def load_suite(ref: "str | Path | Mapping[str, Any] | Suite" = DEFAULT_SUITE) -> Suite:
    """A suite from a built-in suite's name (``standard``, ``quick``), a TOML file, a dict shaped like
    the TOML (relative experiment files are then taken from the working folder), or a Suite."""
    if isinstance(ref, Suite):
        return ref
    if isinstance(ref, Mapping):
        return parse_suite(Path("<dict>"), dict(ref))
    file = _suite_file(ref)
    return parse_suite(file, read_toml(file))
