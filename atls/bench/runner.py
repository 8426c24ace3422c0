"""Running a suite: every experiment x scaler (x seeds) in one backend invocation, then the report.

:func:`run_bench` checks every experiment (:func:`atls.experiment.prepare.prepare`) before any
run, runs the missing points of the plan (:mod:`atls.bench.plan`) on one backend
(:func:`atls.sweep.runner.run_points`: the table ``DIR/<suite>/runs.parquet`` as runs
finish, the progress bar, failed runs as rows), then, into a staging folder published
at the end (:mod:`atls.bench.outputs`): re-runs each experiment's noise-free runs for
its figures and recording (:mod:`atls.bench.replay`, checked against the table), builds
the leaderboard from the table (:mod:`atls.bench.leaderboard`) and writes the report.
"""

from __future__ import annotations

import datetime
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from atls.bench import figures as bench_figures, rules
from atls.bench.leaderboard import ExperimentInfo, Leaderboard, build_leaderboard
from atls.bench.outputs import open_table, output_names, write_report_files
from atls.bench.plan import Plan, plan as make_plan
from atls.bench.replay import Replay, replay_experiment
from atls.bench.report import render_report
from atls.bench.rules import path_size
from atls.bench.suite import Suite
from atls.core.errors import UsageError
from atls.core import filter as filters
from atls.experiment.prepare import prepare
from atls.experiment.provenance import versions
from atls.experiment.summary import json_safe
from atls.experiment.tables import render
from atls.experiment.units import units_of
from atls.outputs.atomic import claimed, staged
from atls.outputs.recording import record_experiment
from atls.sweep import worker
from atls.sweep.backend import make_backend
from atls.sweep.runner import check_args, run_points

__all__ = ["BenchResult", "BenchInterrupted", "run_bench", "format_ranking"]


class BenchInterrupted(KeyboardInterrupt):
    """A bench stopped by Ctrl-C or SIGTERM (its message said what was kept); ``result`` is its
    :class:`BenchResult`, without a leaderboard."""

    def __init__(self, result: "BenchResult") -> None:
        super().__init__("interrupted")
        self.result = result


@dataclass
class BenchResult:
    """What :func:`run_bench` did: the leaderboard (``None`` when interrupted), the folder, the table."""

    leaderboard: Leaderboard | None
    out_dir: Path
    table: Path
    runs: int
    new_runs: int
    wall_s: float
    interrupted: bool = False

    @property
    def failed(self) -> int:
        return self.leaderboard.failed_runs if self.leaderboard is not None else 0


def _load() -> tuple[float, float, float] | None:
    try:
        return os.getloadavg()
    except OSError:
        return None


def _info(plan: Plan, prepared, name: str, rerun: Replay, recording: bool) -> ExperimentInfo:
    sweep = plan.sweeps[name]
    e = sweep.experiment
    u = units_of(prepared.robot, prepared.path)
    n = sweep.base_noise
    noise = (f"{n.kind} noise of {n.q_pp:g} {u.q} (q) and {n.qdot_pp:g} {u.qdot} (qdot) peak to peak, "
             f"{len(plan.suite.seeds)} seeds" if plan.noisy(name) and n is not None else None)
    return ExperimentInfo(name, e.description, str(e.source), sweep.config_hash,
                          {"q": u.q, "qdot": u.qdot, "tau": u.tau, "x": u.x}, path_size(prepared.path), noise,
                          e.duration, prepared.timelaw.t_end, f"{name}.rrd" if recording and rerun.results else None,
                          rerun.reproduced, list(rerun.mismatches), _interface_source(prepared.robot.limits))


def _interface_source(limits) -> str | None:
    """Where the robot's interface limits come from, ``None`` where it declares none."""
    if not limits.interface() and limits.tool_speed_max is None:
        return None
    return limits.interface_source or "source not named"


def _figures(lb: Leaderboard, reruns: dict[str, Replay], prepared: dict) -> dict[str, tuple[bytes, bytes]]:
    colors = {s: bench_figures.scaler_color(i) for i, s in enumerate(lb.scalers)}
    out = {}
    for x in lb.experiments:
        rr = reruns[x.name]
        if not rr.results:
            continue
        entries = {e["scaler"]: e for e in lb.entries if e["experiment"] == x.name}
        sm = bench_figures.small_multiples(rr.results, rr.scalers, [colors[s] for s in rr.scalers],
                                           prepared[x.name], [entries[s]["verdict"] for s in rr.scalers])
        ents = list(entries.values())
        if any(e.get("t_over_toppra") is not None for e in ents):
            sc = bench_figures.scatter(ents, colors, x.threshold, x.units["q"])
        else:  # no TOPP-RA in the suite: completion time over the end of r, on copies of the entries
            ents = [dict(e, _t_over_r=e["t_complete"] / x.r_t_end if e["t_complete"] and x.r_t_end > 0 else None)
                    for e in ents]
            sc = bench_figures.scatter(ents, colors, x.threshold, x.units["q"], "_t_over_r", "completion time / end of r")
        out[x.name] = (sm, sc)
    return out


def _publish(plan: Plan, prepared: dict, by_id: dict, out_dir: Path, meta: dict[str, Any], recording: bool,
             stream) -> Leaderboard:
    """Re-runs, leaderboard, figures, report, recordings: all into a staging folder, published together."""
    suite = plan.suite
    with staged(out_dir, output_names(suite), True) as stage:
        reruns = {}
        for e in suite.experiments:
            print(f"  re-running {e.name}'s noise-free runs for its figures{' and recording' if recording else ''} ...",
                  file=stream, flush=True)
            reruns[e.name] = rr = replay_experiment(plan, e.name, by_id)
            if recording and rr.results:
                record_experiment(stage / f"{e.name}.rrd", e.name, rr.results, prepared[e.name])
            if not rr.reproduced:
                print(f"atls: warning: {e.name}: the re-runs differ from the table: {'; '.join(rr.mismatches)}",
                      file=sys.stderr)
        infos = {e.name: _info(plan, prepared[e.name], e.name, reruns[e.name], recording) for e in suite.experiments}
        lb = build_leaderboard(plan, by_id, infos, meta)
        html = render_report(lb, _figures(lb, reruns, prepared), meta)
        summary = {**meta, "kind": "bench", "suite": suite.name, "ranking": lb.ranking,
                   "failed_runs": lb.failed_runs, "files": output_names(suite)}
        write_report_files(stage, lb, html, json_safe(summary))
    lb.out_dir = out_dir
    lb.files = [out_dir / n for n in output_names(suite) if (out_dir / n).exists()]
    return lb


def _meta(suite: Suite, backend: str, runs: int, new: int, wall: float, load) -> dict[str, Any]:
    return {"created": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "suite_file": str(suite.source), "versions": versions(), "filter_core": filters.IMPLEMENTATION,
            "backend": backend, "runs": runs, "new_runs": new, "grid_wall_s": wall, "load": load,
            "seeds": f"{suite.seeds[0]}..{suite.seeds[-1]}" if list(suite.seeds) == list(
                range(suite.seeds[0], suite.seeds[-1] + 1)) else ", ".join(map(str, suite.seeds)),
            "overrides": dict(suite.overrides)}


def run_bench(suite: Suite, out_root: Path | str = "runs", **options: Any) -> BenchResult:
    """Run ``suite`` (see the module text; ``options`` are :func:`_run_claimed`'s) into
    ``out_root/<suite>/``, held as this process's throughout (:func:`atls.outputs.atomic.claimed`: another atls
    process writing there is refused before any work)."""
    with claimed(Path(out_root) / suite.name):
        return _run_claimed(suite, out_root, **options)


def _run_claimed(suite: Suite, out_root: Path | str = "runs", *, workers: int | None = None, backend: str = "local",
                 address: str | None = None, force: bool = False, resume: bool = False, progress: bool = True,
                 recording: bool = True, stream=None, err=None) -> BenchResult:
    """Run ``suite``; the report's files appear only when everything is done."""
    stream, err = stream or sys.stdout, err or sys.stderr
    check_args(backend, address, workers, command="atls bench")
    if force and resume:
        raise UsageError("atls bench", "--resume", "give --force or --resume, not both")
    load = _load()
    plan = make_plan(suite)
    prepared = {e.name: prepare(e, build_scalers=False) for e in suite.experiments}  # every check before any run
    chosen = make_backend(backend, workers, address, command="atls.api.bench")  # before any run: see make_backend
    out_dir = Path(out_root) / suite.name
    table, kept = open_table(out_dir, suite, plan.jobs, force, resume)
    by_id = {r["run_id"]: r for r in kept}
    to_run = [p for p in plan.points if p["run_id"] not in by_id]
    print(f"bench {suite.name}: {len(suite.experiments)} experiments x {len(suite.scalers)} scalers, "
          f"{len(plan.points)} runs ({len(plan.points) - len(to_run)} done before, {len(to_run)} to run now) on "
          f"{chosen.describe()}; table {table}", file=stream, flush=True)
    origin = {"suite": suite.name, "suite_file": str(suite.source),
              "experiments": {n: j.config_hash for n, j in plan.jobs.items()}}
    done = run_points(chosen, plan.jobs, to_run, table, by_id, list(plan.points), origin, progress=progress, err=err,
                      desc="bench")
    result = BenchResult(None, out_dir, table, len(plan.points), done.new, done.wall_s, done.interrupted)
    if done.interrupted:
        print(f"interrupted: {sum(p['run_id'] in by_id for p in plan.points)} of {len(plan.points)} runs are in "
              f"{table}; `--resume` runs the rest and writes the report", file=err)
        return result
    meta = _meta(suite, chosen.describe(), len(plan.points), done.new, done.wall_s, load)
    try:
        result.leaderboard = _publish(plan, prepared, by_id, out_dir, meta, recording, stream)
    except KeyboardInterrupt:
        print(f"interrupted while writing the report: every run is in {table}; `--resume` writes the report",
              file=err)
        result.interrupted = True
    finally:
        worker.forget_prepared()  # the re-runs' robots and scalers: not kept after the bench
    return result


def format_ranking(lb: Leaderboard) -> str:
    """The suite's ranking as the command prints it: one line per scaler, its rank per experiment."""
    names = [x.name for x in lb.experiments]
    tier = {(e["experiment"], e["scaler"]): e["tier"] for e in lb.entries}
    mark = {rules.CLEAN: "", rules.INTERFACE: " ~", rules.CROSSED: " ^", rules.LOST: " x", rules.FAILED: " !"}
    lines = [(str(r["rank"]), r["scaler"], f"{r['mean_rank']:.2f}", f"{r['clean']}/{r['experiments']}",
              *(f"{r['ranks'][n]}{mark[tier.get((n, r['scaler']), rules.FAILED)]}" for n in names)) for r in lb.ranking]
    table = render(f"bench {lb.suite}: ranking over {len(names)} experiments", ("rank", "scaler", "mean rank",
                   "clean", *names), lines, left=2)
    legend = ("\n  rank per experiment; ~ an interface limit crossed (samples a real controller would reject), "
              "^ a bound crossed, x the path lost, ! a failed run (report.html says where)")
    declared = [x.name for x in lb.experiments if x.interface_source]
    if declared:  # the tier re-ranks these experiments: say so where the ranking is shown
        legend += (f"\n  interface limits are declared in {', '.join(declared)}: there a scaler whose samples a real "
                   "controller would reject ranks below the clean ones (~)")
    return table + legend
