"""The Python API: what the ``atls`` command does, without printing, and writing only when asked.

::

    from atls import api

    exp = api.load("paper_cartesian", {"experiment.duration": 9.0})  # a built-in, a file or a dict
    prepared = api.prepare(exp)                  # robot, path, time-law, scalers: built and checked once
    result = api.run(prepared, "filter")         # one run: result.metrics (RunMetrics), result.log (arrays)
    results = api.run_all(prepared)
    figs = api.figures(prepared, results)        # {"fig5": matplotlib Figure, ...}
    api.record(prepared, results, "paper.rrd")   # the Rerun recording, only when asked
    table = api.compare(prepared, ["none", "atls", "toppra"]).frame()
    sweep = api.sweep("paper_cartesian_sweep", seeds=2, out="runs")
    board = api.bench("quick", out="runs")        # a suite -> Leaderboard; board.frame(), report.html

Every function raises :class:`atls.errors.ConfigError` (and its kin) for bad input,
with a message naming the key, as the command does; a bad argument is a
:class:`atls.errors.UsageError` naming the function and the argument
(``atls.api.run: spec: no run named 'nosuch' ...``).  A scaler that breaks in a run:
:func:`run` raises what it raised, with a note naming the scaler and the sample (a
``SystemExit`` becomes a :class:`atls.scalers.ScalerError`), or a ScalerError for a
value that is not a PathSample (the command records either in the run's row instead);
:func:`compare` keeps it in the scaler's entry.
"""

from __future__ import annotations

import copy
import inspect
import numbers
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from atls.config import ConfigError, Experiment, RunSpec, load_experiment, parse_experiment
from atls.errors import UsageError
from atls.prepare import Prepared
from atls.prepare import prepare as _prepare

if TYPE_CHECKING:
    from atls.bench.leaderboard import Leaderboard

__all__ = ["load", "override", "prepare", "run", "run_all", "figures", "record", "save", "compare", "sweep",
           "bench"]

_STEP = re.compile(r"([^.\[\]]+)|\[([^\]]+)\]")

_SOURCE = "a built-in experiment's name, a TOML file (str or Path), a dict shaped like the TOML or an Experiment"


def _bad(fn: str, arg: str, message: str) -> UsageError:
    return UsageError(f"atls.api.{fn}", arg, message)


def _kind(v: Any) -> str:
    return type(v).__name__


def _check_source(fn: str, arg: str, source: Any, what: str = _SOURCE,
                  objects: tuple[type, ...] = (Mapping, Experiment)) -> None:
    """``source`` is a name or file (non-empty) or one of ``objects`` (a dict, an Experiment), else a
    UsageError."""
    if isinstance(source, objects) or isinstance(source, os.PathLike):
        return
    if not isinstance(source, str):
        raise _bad(fn, arg, f"must be {what}, got {_kind(source)} {source!r}")
    if not source.strip():
        raise _bad(fn, arg, f"must not be empty: give {what}")


def _check_changes(fn: str, arg: str, changes: Any) -> None:
    """``changes`` is ``None`` or a mapping of dotted keys (non-empty strings) to values."""
    if changes is None:
        return
    if not isinstance(changes, Mapping):
        raise _bad(fn, arg, f"must be a mapping of dotted keys to values, like {{'experiment.duration': 9.0}}, "
                   f"got {_kind(changes)}")
    for key in changes:
        if not isinstance(key, str) or not key.strip():
            raise _bad(fn, arg, f"keys must be dotted keys like experiment.duration, got {key!r}")


def _check_count(fn: str, arg: str, v: Any, low: int = 1) -> None:
    """``v`` is ``None`` or an integer ``>= low``."""
    if v is None:
        return
    if not isinstance(v, numbers.Integral) or isinstance(v, bool):
        raise _bad(fn, arg, f"must be an integer >= {low} or None, got {_kind(v)} {v!r}")
    if v < low:
        raise _bad(fn, arg, f"must be >= {low}, got {v}")


def _check_flags(fn: str, **flags: Any) -> None:
    for arg, v in flags.items():
        if not isinstance(v, bool):
            raise _bad(fn, arg, f"must be True or False, got {_kind(v)} {v!r}")


def _check_path(fn: str, arg: str, v: Any) -> None:
    if isinstance(v, os.PathLike):
        return
    if not isinstance(v, str):
        raise _bad(fn, arg, f"must be a path (str or Path), got {_kind(v)} {v!r}")
    if not v.strip():
        raise _bad(fn, arg, "must not be empty: give a path")


def _check_backend(fn: str, backend: Any, address: Any) -> None:
    if backend not in ("local", "ray"):
        raise _bad(fn, "backend", f"must be 'local' or 'ray', got {backend!r}")
    if address is not None and not isinstance(address, str):
        raise _bad(fn, "address", f"must be a Ray address (str) or None, got {_kind(address)} {address!r}")


def _scaler_names(fn: str, scalers: Any) -> list[str] | None:
    """``scalers``: ``None``, one name or ``"a,b,..."`` (as the command's --scalers), or a sequence of
    names; every name checked (it resolves, none twice)."""
    from atls.compare import check_scalers

    if scalers is None:
        return None
    if isinstance(scalers, str):
        names = [n.strip() for n in scalers.split(",") if n.strip()]
    elif isinstance(scalers, Sequence) or isinstance(scalers, (set, frozenset)):
        names = list(scalers)
        for n in names:
            if not isinstance(n, str) or not n.strip():
                raise _bad(fn, "scalers", f"every scaler must be a name (str), got {n!r}")
    else:
        raise _bad(fn, "scalers", f"must be a scaler's name, 'a,b,...' or a list of names, got {_kind(scalers)} "
                   f"{scalers!r}")
    return check_scalers(names, f"atls.api.{fn}", "scalers")


def _steps(key: str) -> list[str | int]:
    """``"run[1].options.x"`` -> ``["run", 1, "options", "x"]`` (``run[filter]`` selects by name)."""
    out: list[str | int] = []
    for name, index in _STEP.findall(key):
        out.append(name if name else (int(index) if index.lstrip("-").isdigit() else index))
    return out


def _set(doc: dict, key: str, value: Any, source) -> None:
    steps = _steps(key)
    if not steps or not isinstance(steps[0], str):
        raise ConfigError(source, key, "cannot override: not a dotted key like experiment.duration or run[1].scaler")
    node = _walk(doc, steps, key, source)
    last = steps[-1]
    if isinstance(node, list):  # run.scaler: a list of tables, none chosen; run[9]: no such entry
        if not isinstance(last, int):
            raise ConfigError(source, key, f"cannot override: {_head(steps)} is a list of tables; choose one, "
                              f"like {_head(steps)}[1].{last} or {_head(steps)}[<name>].{last}")
        if not -len(node) <= last < len(node):
            raise ConfigError(source, key, f"cannot override: no entry [{last}]")
    elif isinstance(last, int):
        raise ConfigError(source, key, f"cannot override: {_head(steps)} is not a list")
    node[last] = value


def _head(steps: list[str | int]) -> str:
    """The dotted key of ``steps`` but the last (what the last step is taken from)."""
    return "".join(f"[{s}]" if isinstance(s, int) else (f".{s}" if i else s) for i, s in enumerate(steps[:-1]))


def _walk(node: Any, steps: list[str | int], key: str, source) -> Any:
    """The table or list that the last of ``steps`` is set in (tables made on the way)."""
    for i, step in enumerate(steps[:-1]):
        if isinstance(step, str) and isinstance(node, list):  # run[filter]: the table of that name
            node = next((t for t in node if isinstance(t, dict) and t.get("name") == step), None)
            if node is None:
                raise ConfigError(source, key, f"cannot override: no table named {step!r}")
            continue
        if isinstance(step, int):
            if not isinstance(node, list) or not -len(node) <= step < len(node):
                raise ConfigError(source, key, f"cannot override: no entry [{step}]")
            node = node[step]
            continue
        if not isinstance(node, dict):
            raise ConfigError(source, key, f"cannot override: {_head(steps[: i + 1])} is not a table")
        nxt = steps[i + 1]
        if step not in node or not isinstance(node[step], (dict, list)):
            node[step] = [] if isinstance(nxt, int) else {}
        node = node[step]
    return node


def override(experiment: Experiment, changes: Mapping[str, Any]) -> Experiment:
    """``experiment`` with ``changes`` applied to its config (dotted keys: ``experiment.duration``,
    ``robot.tau_max``, ``run[1].options.torque_margin``, ``run[filter].noise``), validated again."""
    if not isinstance(experiment, Experiment):
        raise _bad("override", "experiment", f"must be an Experiment (atls.api.load gives one), got "
                   f"{_kind(experiment)}")
    _check_changes("override", "changes", changes)
    doc = copy.deepcopy(experiment.raw)
    for key, value in changes.items():
        _set(doc, key, value, experiment.source)
    return parse_experiment(experiment.source, doc)


def load(source: str | Path | Mapping | Experiment, changes: Mapping[str, Any] | None = None) -> Experiment:
    """An experiment from a built-in name, a TOML file, a dict shaped like the TOML, or an Experiment;
    then ``changes`` (see :func:`override`)."""
    _check_source("load", "source", source)
    _check_changes("load", "changes", changes)
    if isinstance(source, Experiment):
        e = source
    elif isinstance(source, Mapping):
        e = parse_experiment(Path("<dict>"), copy.deepcopy(dict(source)))
    else:
        e = load_experiment(source)
    return override(e, changes) if changes else e


def prepare(experiment: Experiment | str | Path | Mapping, *, build_scalers: bool = True) -> Prepared:
    """The experiment (an Experiment, or what :func:`load` takes) prepared: robot, path, time-law
    and, unless ``build_scalers`` is False, every run's scaler, built and checked once."""
    _check_source("prepare", "experiment", experiment)
    _check_flags("prepare", build_scalers=build_scalers)
    return _prepare(load(experiment), build_scalers=build_scalers)


def _prepared(fn: str, target: Any, build_scalers: bool = True) -> Prepared:
    if isinstance(target, Prepared):
        return target
    _check_source(fn, "target", target, "a Prepared, or " + _SOURCE)
    return _prepare(load(target), build_scalers=build_scalers)


def _spec(fn: str, experiment: Experiment, spec: Any) -> RunSpec:
    """The run ``spec`` names (``None``: the first), else a UsageError listing the runs."""
    if spec is None:
        return experiment.runs[0]
    if isinstance(spec, RunSpec):
        return _checked_spec(fn, spec)
    if not isinstance(spec, str):
        raise _bad(fn, "spec", f"must be a run's name or a RunSpec, got {_kind(spec)} {spec!r}")
    for r in experiment.runs:
        if r.name == spec:
            return r
    raise _bad(fn, "spec", f"no run named {spec!r} in {experiment.name}; its runs: "
               + ", ".join(r.name for r in experiment.runs))


def _checked_spec(fn: str, spec: RunSpec) -> RunSpec:
    """A RunSpec made by hand, checked as a config's run is: its scaler resolves, its options fit."""
    from atls import scalers

    try:
        scalers.effective(spec.scaler, dict(spec.options))
    except scalers.UnknownName as exc:
        raise _bad(fn, "spec", f"{spec.name}: {exc}") from None
    except scalers.OptionError as exc:
        raise _bad(fn, "spec", f"{spec.name}: options.{exc.option}: {exc.message}") from None
    return spec


def _results(fn: str, results: Any) -> list:
    """``results`` as a non-empty list of RunResult (one RunResult is taken as a list of one)."""
    from atls.run import RunResult

    if isinstance(results, RunResult):
        return [results]
    if not isinstance(results, Sequence) or isinstance(results, str):
        raise _bad(fn, "results", f"must be a list of RunResult (atls.api.run_all gives one), got {_kind(results)}")
    if not results:
        raise _bad(fn, "results", "must not be empty: give at least one RunResult")
    for r in results:
        if not isinstance(r, RunResult):
            raise _bad(fn, "results", f"every item must be a RunResult, got {_kind(r)} {r!r}"[:200])
    return list(results)


def _check_prepared(fn: str, prepared: Any) -> None:
    if not isinstance(prepared, Prepared):
        raise _bad(fn, "prepared", f"must be a Prepared (atls.api.prepare gives one), got {_kind(prepared)}")


def run(target: Prepared | Experiment | str | Path | Mapping, spec=None):
    """One run (``spec``: a run's name or a RunSpec; default the experiment's first run) -> RunResult."""
    from atls import run as run_module

    if spec is not None and not isinstance(spec, (str, RunSpec)):  # refused before the robot is loaded
        raise _bad("run", "spec", f"must be a run's name or a RunSpec, got {_kind(spec)} {spec!r}")
    p = _prepared("run", target)
    return run_module.run(p, _spec("run", p.experiment, spec))


def run_all(target: Prepared | Experiment | str | Path | Mapping) -> list:
    """Every run of the experiment, in order -> [RunResult]."""
    from atls import run as run_module

    return run_module.run_all(_prepared("run_all", target))


def figures(prepared: Prepared, results: Sequence) -> dict:
    """The paper's Figs. 5-9 that ``results`` allow, as matplotlib figures (nothing written)."""
    from atls.figures import make_paper_figures

    _check_prepared("figures", prepared)
    return make_paper_figures(_results("figures", results), prepared)


def record(prepared: Prepared, results: Sequence, path: str | Path) -> Path:
    """Write the Rerun recording of ``results`` to ``path`` (atomically) and return it."""
    from atls.recording import record_experiment

    _check_prepared("record", prepared)
    results = _results("record", results)
    _check_path("record", "path", path)
    record_experiment(path, prepared.experiment.name, results, prepared)
    return Path(path)


def save(prepared: Prepared, results: Sequence, out: str | Path = "runs", *, force: bool = False,
         figures: bool = True, recording: bool = True) -> list[Path]:
    """What ``atls run`` writes, together: ``out/<experiment>/summary.json``, the recording, the figures."""
    from atls.outputs import run_output_names, staged, write_run_outputs
    from atls.summary import experiment_header, summary_row

    _check_prepared("save", prepared)
    results = _results("save", results)
    _check_path("save", "out", out)
    _check_flags("save", force=force, figures=figures, recording=recording)
    e = prepared.experiment
    folder = Path(out) / e.name
    summary = {**experiment_header(e, prepared.robot), "runs": [summary_row(r) for r in results]}
    with staged(folder, run_output_names(e), force) as stage:
        written = write_run_outputs(stage, prepared, results, summary, figures=figures, recording=recording)
    return [folder / p.name for p in written]


def compare(target: Prepared | Experiment | str | Path | Mapping, scalers: str | Sequence[str] | None = None):
    """Every scaler of ``scalers`` (default: the built-in peers; one name, ``"a,b,..."`` as the
    command's ``--scalers``, or a list of names) on the experiment -> Comparison."""
    from atls import compare as compare_module

    names = _scaler_names("compare", scalers)  # refused before the robot is loaded
    p = _prepared("compare", target, build_scalers=False)
    return compare_module.compare(p, names if names is not None else compare_module.parse_scalers(None))


def sweep(source: str | Path | Mapping | Experiment, *, out: str | Path = "runs", seeds: int | None = None,
          **options: Any):
    """The ``[sweep]`` of an experiment -> SweepResult (``options``: those of
    :func:`atls.sweep.run_sweep`: workers, backend, address, force, resume, limit, progress)."""
    from atls.sweep import parse_sweep, run_sweep

    _check_source("sweep", "source", source)
    _check_path("sweep", "out", out)
    _check_count("sweep", "seeds", seeds)
    _check_sweep_options(run_sweep, options)
    s = parse_sweep(load(source)).limited(seeds)
    options.setdefault("report", False)
    return run_sweep(s, out, **options)


def _check_sweep_options(run_sweep, options: Mapping[str, Any]) -> None:
    """The keyword options of :func:`sweep`: those of ``run_sweep`` (its sweep and folder aside), each
    of its kind."""
    known = [n for n, prm in inspect.signature(run_sweep).parameters.items() if prm.kind is prm.KEYWORD_ONLY]
    for name in options:
        if name not in known:
            raise _bad("sweep", name, "no such option; the options: " + ", ".join(known))
    _check_count("sweep", "workers", options.get("workers"))
    _check_count("sweep", "limit", options.get("limit"), low=0)
    _check_backend("sweep", options.get("backend", "local"), options.get("address"))
    _check_flags("sweep", **{k: options[k] for k in ("force", "resume", "progress", "report") if k in options})


def bench(suite: Any = "standard", *, scalers: Sequence[str] | None = None, out: str | Path = "runs",
          overrides: Mapping[str, Any] | None = None, workers: int | None = None, backend: str = "local",
          address: str | None = None, force: bool = False, resume: bool = False, progress: bool = False,
          recording: bool = True, verbose: bool = False) -> "Leaderboard":
    """A benchmark suite -> :class:`atls.bench.Leaderboard` (``.frame()``: a pandas DataFrame per
    experiment and scaler; ``.ranking_frame()``: the suite's ranking), written to ``out/<suite>/``.

    ``suite``: a built-in suite's name (``standard``, ``quick``), a suite TOML file, a dict shaped like
    it, or an :class:`atls.bench.Suite`; ``scalers`` replaces the suite's; ``overrides`` (dotted keys,
    as :func:`override`) are set in every experiment.  The other options are ``atls bench``'s;
    ``verbose`` prints what the command prints.  Raises :class:`atls.bench.runner.BenchInterrupted`
    (a KeyboardInterrupt) when interrupted, the table keeping what was done."""
    import io

    from atls.bench.runner import BenchInterrupted, run_bench
    from atls.bench.suite import load_suite

    from atls.bench.suite import Suite

    _check_source("bench", "suite", suite, "a built-in suite's name, a suite TOML file (str or Path), a dict "
                  "shaped like it or a Suite", objects=(Mapping, Suite))
    names = _scaler_names("bench", scalers)
    _check_path("bench", "out", out)
    _check_changes("bench", "overrides", overrides)
    _check_count("bench", "workers", workers)
    _check_backend("bench", backend, address)
    _check_flags("bench", force=force, resume=resume, progress=progress, recording=recording, verbose=verbose)
    s = load_suite(suite)
    if names is not None:
        s = s.with_scalers(names)
    if overrides:
        s = s.override(overrides)
    result = run_bench(s, out, workers=workers, backend=backend, address=address, force=force, resume=resume,
                       progress=progress, recording=recording, stream=None if verbose else io.StringIO())
    if result.interrupted:
        raise BenchInterrupted(result)
    return result.leaderboard
