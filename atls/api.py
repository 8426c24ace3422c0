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
with a message naming the key, as the command does.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from atls.config import ConfigError, Experiment, load_experiment, parse_experiment
from atls.prepare import Prepared, prepare

if TYPE_CHECKING:
    from atls.bench.leaderboard import Leaderboard

__all__ = ["load", "override", "prepare", "run", "run_all", "figures", "record", "save", "compare", "sweep",
           "bench"]

_STEP = re.compile(r"([^.\[\]]+)|\[([^\]]+)\]")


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
    node: Any = doc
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
        nxt = steps[i + 1]
        if step not in node or not isinstance(node[step], (dict, list)):
            node[step] = [] if isinstance(nxt, int) else {}
        node = node[step]
    node[steps[-1]] = value


def override(experiment: Experiment, changes: Mapping[str, Any]) -> Experiment:
    """``experiment`` with ``changes`` applied to its config (dotted keys: ``experiment.duration``,
    ``robot.tau_max``, ``run[1].options.torque_margin``, ``run[filter].noise``), validated again."""
    doc = copy.deepcopy(experiment.raw)
    for key, value in changes.items():
        _set(doc, key, value, experiment.source)
    return parse_experiment(experiment.source, doc)


def load(source: str | Path | Mapping | Experiment, changes: Mapping[str, Any] | None = None) -> Experiment:
    """An experiment from a built-in name, a TOML file, a dict shaped like the TOML, or an Experiment;
    then ``changes`` (see :func:`override`)."""
    if isinstance(source, Experiment):
        e = source
    elif isinstance(source, Mapping):
        e = parse_experiment(Path("<dict>"), copy.deepcopy(dict(source)))
    else:
        e = load_experiment(source)
    return override(e, changes) if changes else e


def _prepared(target: Prepared | Experiment | str | Path | Mapping) -> Prepared:
    return target if isinstance(target, Prepared) else prepare(load(target))


def run(target: Prepared | Experiment | str | Path | Mapping, spec=None):
    """One run (``spec``: a run's name or a RunSpec; default the experiment's first run) -> RunResult."""
    from atls import run as run_module

    p = _prepared(target)
    return run_module.run(p, spec if spec is not None else p.experiment.runs[0])


def run_all(target: Prepared | Experiment | str | Path | Mapping) -> list:
    """Every run of the experiment, in order -> [RunResult]."""
    from atls import run as run_module

    return run_module.run_all(_prepared(target))


def figures(prepared: Prepared, results: Sequence) -> dict:
    """The paper's Figs. 5-9 that ``results`` allow, as matplotlib figures (nothing written)."""
    from atls.figures import make_paper_figures

    return make_paper_figures(results, prepared)


def record(prepared: Prepared, results: Sequence, path: str | Path) -> Path:
    """Write the Rerun recording of ``results`` to ``path`` (atomically) and return it."""
    from atls.recording import record_experiment

    record_experiment(path, prepared.experiment.name, results, prepared)
    return Path(path)


def save(prepared: Prepared, results: Sequence, out: str | Path = "runs", *, force: bool = False,
         figures: bool = True, recording: bool = True) -> list[Path]:
    """What ``atls run`` writes, together: ``out/<experiment>/summary.json``, the recording, the figures."""
    from atls.outputs import run_output_names, staged, write_run_outputs
    from atls.summary import experiment_header, summary_row

    e = prepared.experiment
    folder = Path(out) / e.name
    summary = {**experiment_header(e, prepared.robot), "runs": [summary_row(r) for r in results]}
    with staged(folder, run_output_names(e), force) as stage:
        written = write_run_outputs(stage, prepared, results, summary, figures=figures, recording=recording)
    return [folder / p.name for p in written]


def compare(target: Prepared | Experiment | str | Path | Mapping, scalers: Sequence[str] | None = None):
    """Every scaler of ``scalers`` (default: the built-in peers) on the experiment -> Comparison."""
    from atls import compare as compare_module

    p = target if isinstance(target, Prepared) else prepare(load(target), build_scalers=False)
    names = list(scalers) if scalers is not None else compare_module.parse_scalers(None)
    return compare_module.compare(p, names)


def sweep(source: str | Path | Mapping | Experiment, *, out: str | Path = "runs", seeds: int | None = None,
          **options: Any):
    """The ``[sweep]`` of an experiment -> SweepResult (``options``: those of
    :func:`atls.sweep.run_sweep`: workers, backend, address, force, resume, limit, progress)."""
    from atls.sweep import parse_sweep, run_sweep

    s = parse_sweep(load(source)).limited(seeds)
    options.setdefault("report", False)
    return run_sweep(s, out, **options)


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

    s = load_suite(suite)
    if scalers is not None:
        s = s.with_scalers(list(scalers))
    if overrides:
        s = s.override(overrides)
    result = run_bench(s, out, workers=workers, backend=backend, address=address, force=force, resume=resume,
                       progress=progress, recording=recording, stream=None if verbose else io.StringIO())
    if result.interrupted:
        raise BenchInterrupted(result)
    return result.leaderboard
