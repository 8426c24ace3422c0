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

An experiment from Python objects, without TOML or dotted keys (:mod:`atls.experiment.build`)::

    exp = api.experiment(
        "planar_2r_spline", duration=3.0, sample_time=1e-3,              # [s]
        robot=api.robot("planar_2r", tau_max=[80.0, 25.0]),             # [N m]
        controller=api.controller(kp=[400.0, 100.0], kv=[80.0, 20.0]),  # [1/s^2], [1/s]
        path=api.path("joint_spline", waypoints=[[-1.4, 0.6], [1.2, -0.4]], x_end=1.0, bc="clamped"),
        timelaw=api.timelaw("trapezoidal", end=1.0, velocity=2.0, accel=10.0),
        runs=[api.run_spec("no_filter", "none"), api.run_spec("filter", "atls", torque_margin=0.0)])
    result = api.run(api.prepare(exp), "filter")

Each builder checks its arguments as a config's section is checked, and :func:`experiment` gives
the same frozen :class:`Experiment` that :func:`load` gives for the equivalent file.

Every function raises :class:`atls.core.errors.ConfigError` (and its kin) for bad input,
with a message naming the key, as the command does; a bad argument is a
:class:`atls.core.errors.UsageError` naming the function and the argument
(``atls.api.run: spec: no run named 'nosuch' ...``).  A scaler that breaks in a run:
:func:`run` raises what it raised, with a note naming the scaler and the sample (a
``SystemExit`` becomes a :class:`atls.scalers.ScalerError`), or a ScalerError for a
value that is not a PathSample (the command records either in the run's row instead);
:func:`compare` keeps it in the scaler's entry.
"""

from __future__ import annotations

import copy
import inspect
import io
import numbers
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from atls import scalers
from atls.bench.runner import BenchInterrupted, run_bench
from atls.bench.suite import Suite, load_suite
from atls.core.errors import UsageError
from atls.experiment import compare as compare_module, run as run_module
from atls.experiment.build import (ControllerSpec, PlantSpec, RobotSpec, controller, experiment, noise, path, plant,
                                   robot, run_spec, timelaw)
from atls.experiment.compare import Comparison, check_scalers
from atls.experiment.config import load_experiment, parse_experiment
from atls.experiment.override import override as apply_changes
from atls.experiment.prepare import Prepared, prepare as _prepare
from atls.experiment.run import RunResult
from atls.experiment.spec import Experiment, RunSpec
from atls.experiment.summary import experiment_header, summary_row
from atls.outputs.atomic import staged
from atls.outputs.figures import make_paper_figures
from atls.outputs.recording import record_experiment
from atls.outputs.write import run_output_names, write_run_outputs
from atls.sweep import parse_sweep, run_sweep

if TYPE_CHECKING:
    from atls.bench.leaderboard import Leaderboard

__all__ = ["load", "override", "prepare", "run", "run_all", "figures", "record", "save", "compare", "sweep",
           "bench", "experiment", "robot", "plant", "controller", "path", "timelaw", "noise", "run_spec", "RobotSpec",
           "PlantSpec", "ControllerSpec", "Experiment", "RunSpec", "Prepared", "RunResult", "Comparison"]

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
    if scalers is None:
        return None
    if isinstance(scalers, str):  # as the command's --scalers
        return compare_module.parse_scalers(scalers, f"atls.api.{fn}", "scalers")
    if not isinstance(scalers, (Sequence, set, frozenset)):
        raise _bad(fn, "scalers", f"must be a scaler's name, 'a,b,...' or a list of names, got {_kind(scalers)} "
                   f"{scalers!r}")
    names = list(scalers)
    for n in names:
        if not isinstance(n, str) or not n.strip():
            raise _bad(fn, "scalers", f"every scaler must be a name (str), got {n!r}")
    return check_scalers(names, f"atls.api.{fn}", "scalers")


def override(experiment: Experiment, changes: Mapping[str, Any]) -> Experiment:
    """``experiment`` with ``changes`` applied to its config, validated again.

    Args:
        experiment: an Experiment (:func:`load` or :func:`experiment` gives one).
        changes: dotted keys to values (``experiment.duration`` [s], ``robot.tau_max`` [N m],
            ``run[1].options.torque_margin``, ``run[filter].noise``).

    Returns:
        A new Experiment (the given one is frozen and stays as it was).

    Raises:
        ConfigError: a key that names no place in the config, or a value it refuses.
    """
    if not isinstance(experiment, Experiment):
        raise _bad("override", "experiment", f"must be an Experiment (atls.api.load gives one), got "
                   f"{_kind(experiment)}")
    _check_changes("override", "changes", changes)
    return apply_changes(experiment, changes)


def load(source: str | Path | Mapping | Experiment, changes: Mapping[str, Any] | None = None) -> Experiment:
    """An experiment from a built-in name, a TOML file, a dict shaped like the TOML, or an Experiment.

    Args:
        source: a built-in experiment's name (``paper_cartesian``), a TOML file (str or Path), a dict
            shaped like the TOML, or an Experiment (returned as it is, ``changes`` aside).
        changes: dotted keys to values applied after (see :func:`override`), or ``None``.

    Returns:
        The validated, frozen Experiment.

    Raises:
        ConfigError: naming the file and the key (``paper.toml: path.x_end: must be a finite number``).
        UsageError: a ``source`` or ``changes`` of the wrong type.
    """
    _check_source("load", "source", source)
    _check_changes("load", "changes", changes)
    if isinstance(source, Experiment):
        e = source
    elif isinstance(source, Mapping):
        e = parse_experiment(Path("<dict>"), copy.deepcopy(dict(source)))
    else:
        e = load_experiment(source)
    return apply_changes(e, changes) if changes else e


def prepare(experiment: Experiment | str | Path | Mapping, *, build_scalers: bool = True) -> Prepared:
    """The experiment prepared: robot, path, time-law and every run's scaler, built and checked once.

    Args:
        experiment: an Experiment (:func:`load` or :func:`experiment`), or what :func:`load` takes.
        build_scalers: build every run's scaler now (False: on first use).

    Returns:
        A :class:`~atls.experiment.prepare.Prepared` that :func:`run`, :func:`compare`, :func:`figures`,
        :func:`record` and :func:`save` take.

    Raises:
        ConfigError: what needs the model (limits, the path's joints, gravity against the bounds, a
            scaler that cannot run it), naming the key; ModelError for the model itself.
    """
    _check_source("prepare", "experiment", experiment)
    _check_flags("prepare", build_scalers=build_scalers)
    return _prepare(load(experiment), build_scalers=build_scalers)


def _prepared(fn: str, target: Any, build_scalers: bool = True) -> Prepared:
    if isinstance(target, Prepared):
        return target
    _check_source(fn, "target", target, "a Prepared, or " + _SOURCE)
    return _prepare(load(target), build_scalers=build_scalers)


def _spec(fn: str, experiment: Experiment, spec: Any) -> RunSpec:
    """The run ``spec`` names (``None``: the first; a name or a RunSpec, as :func:`run` checked), else a
    UsageError listing the runs."""
    if spec is None:
        return experiment.runs[0]
    if isinstance(spec, RunSpec):
        return _checked_spec(fn, spec)
    for r in experiment.runs:
        if r.name == spec:
            return r
    raise _bad(fn, "spec", f"no run named {spec!r} in {experiment.name}; its runs: "
               + ", ".join(r.name for r in experiment.runs))


def _checked_spec(fn: str, spec: RunSpec) -> RunSpec:
    """A RunSpec made by hand, checked as a config's run is: its scaler resolves, its options fit."""
    try:
        scalers.effective(spec.scaler, dict(spec.options))
    except scalers.UnknownName as exc:
        raise _bad(fn, "spec", f"{spec.name}: {exc}") from None
    except scalers.OptionError as exc:
        raise _bad(fn, "spec", f"{spec.name}: options.{exc.option}: {exc.message}") from None
    return spec


def _results(fn: str, results: Any) -> list:
    """``results`` as a non-empty list of RunResult (one RunResult is taken as a list of one)."""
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


def run(target: Prepared | Experiment | str | Path | Mapping, spec: str | RunSpec | None = None) -> RunResult:
    """One run of the experiment, simulated; nothing written.

    Args:
        target: a Prepared (:func:`prepare`), or an Experiment or what :func:`load` takes (prepared here).
        spec: a run's name, a RunSpec (:func:`run_spec`), or ``None`` for the experiment's first run.

    Returns:
        A :class:`~atls.experiment.run.RunResult`: ``.metrics`` (RunMetrics, SI units), ``.log`` (the
        arrays of every sample), ``.wall_s`` [s].

    Raises:
        UsageError: no run of that name, or a ``spec`` of the wrong type.
        Exception: what the scaler raised, with a note naming it and the sample.
    """
    if spec is not None and not isinstance(spec, (str, RunSpec)):  # refused before the robot is loaded
        raise _bad("run", "spec", f"must be a run's name or a RunSpec, got {_kind(spec)} {spec!r}")
    p = _prepared("run", target)
    return run_module.run(p, _spec("run", p.experiment, spec))


def run_all(target: Prepared | Experiment | str | Path | Mapping) -> list:
    """Every run of the experiment, in order.

    Args:
        target: a Prepared, or an Experiment or what :func:`load` takes.

    Returns:
        One :class:`~atls.experiment.run.RunResult` per run.
    """
    return run_module.run_all(_prepared("run_all", target))


def figures(prepared: Prepared, results: Sequence) -> dict:
    """The paper's Figs. 5-9 that ``results`` allow, as matplotlib figures (nothing written).

    Args:
        prepared: the Prepared the results ran on.
        results: RunResult, or a list of them.

    Returns:
        ``{"fig5": Figure, ...}``.
    """
    _check_prepared("figures", prepared)
    return make_paper_figures(_results("figures", results), prepared)


def record(prepared: Prepared, results: Sequence, path: str | Path) -> Path:
    """Write the Rerun recording of ``results`` (atomically).

    Args:
        prepared: the Prepared the results ran on.
        results: RunResult, or a list of them.
        path: the ``.rrd`` file to write.

    Returns:
        ``path`` as a Path.
    """
    _check_prepared("record", prepared)
    results = _results("record", results)
    _check_path("record", "path", path)
    record_experiment(path, prepared.experiment.name, results, prepared)
    return Path(path)


def save(prepared: Prepared, results: Sequence, out: str | Path = "runs", *, force: bool = False,
         figures: bool = True, recording: bool = True) -> list[Path]:
    """What ``atls run`` writes, together: ``out/<experiment>/summary.json``, the recording, the figures.

    Args:
        prepared: the Prepared the results ran on.
        results: RunResult, or a list of them.
        out: the folder of the experiment's folder.
        force: replace an earlier run's outputs (else :class:`~atls.core.errors.OutputExists`).
        figures: write the figures.
        recording: write the Rerun recording.

    Returns:
        The files written.
    """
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


def compare(target: Prepared | Experiment | str | Path | Mapping,
            scalers: str | Sequence[str] | None = None) -> Comparison:
    """Every scaler of ``scalers`` on the experiment, each with the options the experiment gives it.

    Args:
        target: a Prepared, or an Experiment or what :func:`load` takes.
        scalers: one name, ``"a,b,..."`` (as the command's ``--scalers``), a list of names, or ``None``
            for the built-in peers.

    Returns:
        A :class:`~atls.experiment.compare.Comparison` (``.frame()``: one row per scaler).
    """
    names = _scaler_names("compare", scalers)  # refused before the robot is loaded
    p = _prepared("compare", target, build_scalers=False)
    return compare_module.compare(p, names if names is not None else compare_module.parse_scalers(None))


def sweep(source: str | Path | Mapping | Experiment, *, out: str | Path = "runs", seeds: int | None = None,
          **options: Any):
    """The ``[sweep]`` of an experiment, run.

    Args:
        source: what :func:`load` takes; its config has a ``[sweep]`` table.
        out: the folder the sweep writes in.
        seeds: the first this many seeds only (``None``: all).
        options: those of :func:`atls.sweep.run_sweep`: workers, backend, address, force, resume,
            limit, progress, report.

    Returns:
        A SweepResult (``.frame()``: a pandas DataFrame, one row per run).
    """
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
    as :func:`override`) are set in every experiment.  The other options are ``atls bench``'s:
    ``workers`` (processes), ``backend`` (``local`` or ``ray``, with ``address``), ``force`` (replace
    earlier outputs), ``resume`` (keep the runs done), ``progress`` (a progress line), ``recording``
    (write the recordings); ``verbose`` prints what the command prints.
    Raises :class:`atls.bench.runner.BenchInterrupted` (a KeyboardInterrupt) when interrupted,
    the table keeping what was done."""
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
