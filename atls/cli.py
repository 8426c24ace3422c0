"""The ``atls`` command: a thin layer over :mod:`atls.experiment.prepare`, :mod:`atls.experiment.run`, :mod:`atls.experiment.compare`
and :mod:`atls.sweep` that prints tables and writes outputs.

``atls run [CONFIG ...]`` runs experiments (by default the paper's), prints a
table per experiment and writes ``DIR/<experiment>/summary.json``,
``<experiment>.rrd`` and the figures; ``atls compare [CONFIG]`` runs several
scalers on one experiment; ``atls sweep CONFIG`` runs a config's ``[sweep]``;
``atls demo`` prints a step response of the filter.  The exit statuses are
those of :mod:`atls.core.errors`.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import Sequence

from atls.core.errors import (EXIT_INTERRUPTED, EXIT_OK, EXIT_RUNS_FAILED, EXIT_STATUSES, AtlsError, ConfigError,
                              UsageError)
from atls.experiment import builtins, interrupts
from atls.experiment.tables import fmt, render

__all__ = ["main", "entry", "format_run_table", "run_experiment"]

# Each command imports what it runs inside its function (deferred on purpose): `atls --help`, `--version`
# and a usage error answer in a fraction of a second, without the seconds MuJoCo, Pinocchio, Rerun and
# pandas take to import.


EXCESS_LEGEND = ("tau excess: largest excess of the unsaturated torque command (8) over its bound (6); "
                 "qdot_d excess: largest excess of the reference joint velocity Gamma'(x) xdot over (7)")


def format_run_table(experiment: str, rows: list[dict], units=None) -> str:
    """The per-experiment table that ``atls run`` prints, in the robot's ``units`` (atls.experiment.units)."""
    q, qdot, tau = (units.q, units.qdot, units.tau) if units is not None else ("q", "q/s", "tau")
    head = ("run", "scaler", f"e_max [{q}]", f"e_max meas [{q}]", "t_complete [s]", "tau sat [s]",
            "qdot sat [s]", f"tau excess [{tau}]", f"qdot_d excess [{qdot}]", "wall [s]", "RTF")
    lines = [(
        r["name"], r["scaler"], fmt(r["e_max"], ".4g"), fmt(r["e_max_measured"], ".4g"),
        fmt(r["t_complete"], ".3f"), fmt(r["torque_saturation_s"], ".3f"),
        fmt(r["velocity_saturation_s"], ".3f"), fmt(r["torque_excess"], ".3g"),
        fmt(r["velocity_ref_excess"], ".3g"), fmt(r["wall_s"], ".2f"), fmt(r["realtime_factor"], ".1f"),
    ) for r in rows]
    return render(experiment, head, lines, left=2) + "\n  " + EXCESS_LEGEND


def run_experiment(prepared, out_root: Path, force: bool, *, figures: bool = True, recording: bool = True,
                   stream=None) -> dict:
    """Run every run of one prepared experiment, print its table, write its outputs (together, at the
    end: an interrupted run leaves none); return the summary."""
    from atls.outputs.atomic import staged
    from atls.outputs.write import run_output_names, write_run_outputs
    from atls.experiment.run import RunResult, run_each, run_warnings
    from atls.experiment.summary import error_row, experiment_header, summary_row
    from atls.experiment.units import units_of

    stream = stream or sys.stdout
    e = prepared.experiment
    folder = out_root / e.name
    names = run_output_names(e)
    # every run before the staging folder is made: a scaler that ends the process (os._exit) leaves nothing
    outcomes = run_each(prepared, progress=lambda spec: print(f"  running {e.name}/{spec.name} ({spec.scaler}) ...",
                                                              file=stream, flush=True))
    results = [r for r in outcomes if isinstance(r, RunResult)]
    rows = [summary_row(r) if isinstance(r, RunResult) else error_row(r.spec, r.error) for r in outcomes]
    for r in outcomes:
        if not isinstance(r, RunResult):
            print(f"  {e.name}/{r.spec.name} failed: {r.error}", file=stream)
    print(format_run_table(e.name, rows, units_of(prepared.robot, prepared.path)), file=stream)
    for r in results:
        for w in run_warnings(r, prepared):
            warnings.warn(w, stacklevel=2)
    summary = {**experiment_header(e, prepared.robot), "runs": rows}
    with staged(folder, names, force) as stage:
        written = write_run_outputs(stage, prepared, results, summary, figures=figures and bool(results),
                                    recording=recording and bool(results))
    print("  wrote " + ", ".join(str(folder / p.name) for p in written), file=stream)
    _report_failures(e.name, "runs", rows)
    return summary


def _report_failures(experiment: str, what: str, rows: list[dict]) -> bool:
    """Print (to stderr) which of ``rows`` failed and which produced non-finite values (``what``:
    ``runs`` or ``scalers``); return whether any did."""
    failed = [r["name"] for r in rows if "error" in r]
    if failed:
        print(f"atls: error: {experiment}: {what} {', '.join(failed)} failed (their rows in summary.json say why)",
              file=sys.stderr)
    bad = [r["name"] for r in rows if "error" not in r and not r.get("finite", True)]
    if bad:
        print(f"atls: error: {experiment}: {what} {', '.join(bad)} produced non-finite values", file=sys.stderr)
    return bool(failed or bad)


def _cmd_run(args) -> int:
    from atls.api import load, prepare
    from atls.outputs.atomic import claimed, out_root, prepare_dir
    from atls.outputs.write import run_output_names

    out = out_root("atls run", args.out)
    refs = list(args.configs) or [builtins.DEFAULT_EXPERIMENT]
    experiments = [load(c) for c in refs]  # every config checked before any run
    names = [e.name for e in experiments]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(experiments[names.index(dup[0])].source, "experiment.name",
                          f"{dup[0]!r} is used by more than one config given")
    with contextlib.ExitStack() as claims:
        for e in experiments:  # every folder ours, and none an earlier run's, before any run
            claims.enter_context(claimed(out / e.name))
            prepare_dir(out / e.name, run_output_names(e), args.force, create=False)
        prepared = [prepare(e) for e in experiments]  # every model-dependent check before any run
        failed = False
        for p in prepared:
            summary = run_experiment(p, out, args.force, figures=not args.no_figures, recording=not args.no_recording)
            failed |= any("error" in r or not r.get("finite", True) for r in summary["runs"])
    return EXIT_RUNS_FAILED if failed else EXIT_OK


def _cmd_compare(args) -> int:
    from atls.api import load, prepare
    from atls.experiment.compare import VELOCITY_LEAVE_TOL, compare, format_compare_table, parse_scalers, warnings_of
    from atls.outputs.atomic import claimed, out_root, prepare_dir, staged
    from atls.outputs.write import compare_output_names, write_compare_outputs
    from atls.experiment.summary import experiment_header
    from atls.experiment.units import units_of

    experiment = load(args.config or builtins.DEFAULT_EXPERIMENT)
    names = parse_scalers(args.scalers)
    folder = out_root("atls compare", args.out) / experiment.name / "compare"
    with claimed(folder):  # refused before any run: another process writing there, or an earlier run
        prepare_dir(folder, compare_output_names(experiment), args.force, create=False)
        prepared = prepare(experiment, build_scalers=False)
        # every run before the staging folder is made: a scaler that ends the process (os._exit) leaves nothing
        result = compare(prepared, names, progress=lambda s: print(f"  running {experiment.name}/{s.name} ...",
                                                                   flush=True))
        rows = result.rows()
        for entry in result.failed:
            print(f"  {entry.spec.name} failed: {entry.error}")
        print(format_compare_table(experiment.name, rows, units_of(prepared.robot, prepared.path)))
        for w in warnings_of(result):
            warnings.warn(w, stacklevel=2)
        summary = {**experiment_header(experiment, prepared.robot), "kind": "compare", "scalers": list(names),
                   "reference": {"t_end": prepared.timelaw.t_end, "x_end": prepared.path.x_end},
                   "velocity_leave_tol": VELOCITY_LEAVE_TOL, "runs": rows}
        with staged(folder, compare_output_names(experiment), args.force) as stage:
            written = write_compare_outputs(stage, result, summary, figures=not args.no_figures,
                                            recording=not args.no_recording)
    print("  wrote " + ", ".join(str(folder / p.name) for p in written))
    return EXIT_RUNS_FAILED if _report_failures(experiment.name, "scalers", rows) else EXIT_OK


def _cmd_demo(args) -> int:
    from atls.core.filter import ATLSFilter, Bounds

    checks = [("--r", math.isfinite(args.r), "must be finite"),
              ("--T", math.isfinite(args.T) and args.T > 0, "must be finite and > 0"),
              ("--u-min", math.isfinite(args.u_min) and args.u_min < 0, "must be finite and < 0"),
              ("--u-max", math.isfinite(args.u_max) and args.u_max > 0, "must be finite and > 0"),
              ("--v-min", args.v_min <= 0 and not math.isnan(args.v_min), "must be <= 0"),
              ("--v-max", args.v_max > 0 and not math.isnan(args.v_max), "must be > 0"),
              ("--every", math.isfinite(args.every) and args.every > 0, "must be finite and > 0")]
    for name, ok, what in checks:
        if not ok:
            raise UsageError("atls demo", name, what)
    f = ATLSFilter(args.T)
    b = Bounds(args.u_min, args.u_max, args.v_min, args.v_max)
    print(f"ATLS filter step response: r = {args.r} from rest, T = {args.T} s, "
          f"u in [{args.u_min}, {args.u_max}], xdot in [{args.v_min}, {args.v_max}]")
    print(f"{'k':>6} {'t [s]':>8} {'x':>12} {'xdot':>12} {'xddot':>10}")
    every = max(1, int(round(args.every / args.T)))
    for k in range(10_000_001):
        s = f.step(args.r, 0.0, b)
        done = abs(s.x - args.r) <= 1e-12 * max(1.0, abs(args.r)) and abs(s.xdot) <= 1e-12
        if k % every == 0 or done:
            print(f"{k:6d} {k * args.T:8.3f} {fmt(s.x, '12.6f')} {fmt(s.xdot, '12.6f')} {fmt(s.xddot, '10.4f')}")
        if done:
            print(f"reached x = r, xdot = 0 after {k} steps ({k * args.T:.3f} s)")
            return EXIT_OK
    print("not reached in 1e7 steps", file=sys.stderr)
    return EXIT_RUNS_FAILED


def _cmd_list(args) -> int:
    from atls.listing import listing

    print(listing())
    return EXIT_OK


def _lazy(module: str):
    def call(args) -> int:
        return importlib.import_module(module).command(args)

    return call


def _module_parser(sub, name: str, module: str, help_text: str) -> None:
    """Subcommand ``name`` whose parser and command live in ``module`` (``configure_parser``,
    ``command``; the command's own imports load only when it runs)."""
    p = sub.add_parser(name, help=help_text)
    importlib.import_module(module).configure_parser(p)
    p.set_defaults(func=_lazy(module))


def _exit_statuses() -> str:
    return "exit status:\n" + "\n".join(f"  {code:>3}  {what}" for code, what in EXIT_STATUSES)


def _output_options(p: argparse.ArgumentParser, where: str, figures: str, pronoun: str = "them") -> None:
    p.add_argument("--out", default="runs", metavar="DIR", help=f"output folder (default: runs); files go to {where}")
    p.add_argument("--force", action="store_true", help="overwrite earlier outputs (default: refuse)")
    p.add_argument("--no-figures", action="store_true", help=f"skip the PNG {figures} (default: write {pronoun})")
    p.add_argument("--no-recording", action="store_true", help="skip the Rerun recording (default: write it)")


def _run_parser(sub) -> None:
    r = sub.add_parser("run", help="run experiments (default: the paper's)",
                       description="Run every [[run]] of each experiment; print a table per experiment; write "
                       "DIR/<experiment>/summary.json, <experiment>.rrd and the paper figures.")
    r.add_argument("configs", nargs="*", metavar="CONFIG",
                   help=f"experiment TOML files or built-in experiment names (default: {builtins.DEFAULT_EXPERIMENT})")
    _output_options(r, "DIR/<experiment>/", "figures")
    r.set_defaults(func=_cmd_run)


def _compare_parser(sub) -> None:
    from atls.experiment.compare import DEFAULT_SCALERS

    c = sub.add_parser("compare", help="run several scalers on one experiment, side by side",
                       description="Run each scaler once, without noise, on one experiment; print one table; "
                       "write DIR/<experiment>/compare/summary.json, a recording and the overlay figure.")
    c.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                   help=f"experiment TOML file or built-in name (default: {builtins.DEFAULT_EXPERIMENT})")
    c.add_argument("--scalers", default=None, metavar="a,b,...",
                   help="comma-separated scalers: built-in names, plugin names or module:attribute references "
                   "(default: " + ", ".join(DEFAULT_SCALERS) + ")")
    _output_options(c, "DIR/<experiment>/compare/", "overlay figure", "it")
    c.set_defaults(func=_cmd_compare)


def _demo_parser(sub) -> None:
    d = sub.add_parser("demo", help="print a step response of the filter",
                       description="The ATLS filter from rest to a constant r under constant bounds.")
    d.add_argument("--r", type=float, default=1.0, help="target position (default: 1)")
    d.add_argument("--T", type=float, default=1e-3, help="sampling time in s (default: 1e-3)")
    d.add_argument("--u-min", type=float, default=-3.0, help="lower acceleration bound U^-, < 0 (default: -3)")
    d.add_argument("--u-max", type=float, default=1.0, help="upper acceleration bound U^+, > 0 (default: 1)")
    d.add_argument("--v-min", type=float, default=0.0, help="lower velocity bound, <= 0 (default: 0)")
    d.add_argument("--v-max", type=float, default=0.5, help="upper velocity bound, > 0 (default: 0.5)")
    d.add_argument("--every", type=float, default=0.1, help="print every this many seconds (default: 0.1)")
    d.set_defaults(func=_cmd_demo)


def _parser() -> argparse.ArgumentParser:
    from atls import __version__

    p = argparse.ArgumentParser(prog="atls", description="Online trajectory scaling benchmark (the ATLS filter "
                                "of Gerelli & Guarino Lo Bianco, IEEE TIE 2009, in MuJoCo).",
                                epilog=_exit_statuses(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"atls {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _run_parser(sub)
    _compare_parser(sub)
    _module_parser(sub, "sweep", "atls.sweep.command", "Monte-Carlo and parameter sweeps of an experiment")
    _module_parser(sub, "bench", "atls.bench.command",
                   "the whole benchmark: a suite of experiments x scalers, one report")
    _demo_parser(sub)
    lst = sub.add_parser("list", help="list the built-in experiments and models, the scalers and the kinds",
                         description="What this installation offers: built-in experiments and models, every "
                         "scaler (plugins included, with their options and why any cannot load), the path "
                         "and time-law kinds.")
    lst.set_defaults(func=_cmd_list)
    return p


_PYTHON_SHOWWARNING = warnings.showwarning


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """atls's own warnings as one line on stderr; others as Python shows them."""
    from atls.core.errors import AtlsWarning

    if issubclass(category, AtlsWarning):
        print(f"atls: warning: {message}", file=sys.stderr)
    else:
        _PYTHON_SHOWWARNING(message, category, filename, lineno, file, line)


def main(argv: Sequence[str] | None = None) -> int:
    shown, warnings.showwarning = warnings.showwarning, _show_warning

    args = _parser().parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    interrupts.clear()
    # SIGTERM stops a command like Ctrl-C; both are recorded (atls.experiment.interrupts), so that nothing
    # half-written is published even where Python swallows the KeyboardInterrupt
    signals = (signal.SIGINT, signal.SIGTERM) if in_main_thread else ()
    old = {sig: signal.signal(sig, interrupts.handle) for sig in signals}
    try:
        return args.func(args)
    except AtlsError as exc:
        print(f"atls: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"atls: interrupted ({args.command}); nothing of the unfinished work was kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `atls ... | head`: the reader is gone; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    finally:
        warnings.showwarning = shown
        for sig, handler in old.items():
            signal.signal(sig, handler)


def entry() -> None:
    """The ``atls`` command: :func:`main`, then the exit.  After an interrupt nothing is left to do
    (the outputs are cleaned up), and the interpreter's shutdown could meet Rerun's native threads
    still releasing a recording's data (a fatal error, seen as exit -6 or -2 instead of 130): the
    process ends at once."""
    code = main()
    if code == EXIT_INTERRUPTED:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
