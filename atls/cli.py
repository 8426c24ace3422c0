"""The ``atls`` command.

``atls run [CONFIG ...] [--out DIR] [--force]`` runs experiments (by default the
paper's, ``experiments/paper_cartesian.toml``), prints a table per experiment
and writes ``DIR/<experiment>/summary.json``, ``<experiment>.rrd`` and the
figures.  ``atls demo`` prints a step response of the filter.

Exit status: 0 on success, 2 for a bad config or argument (one message naming
the file and the key, no traceback), 1 when outputs exist and ``--force`` is
not given or a run fails.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from atls.config import DEFAULT_CONFIG, ConfigError, Experiment, load_experiment
from atls.outputs import OutputExists, prepare_dir, write_json
from atls.summary import experiment_header, json_safe, summary_row
from atls.tables import fmt, render

__all__ = ["main"]



def format_table(experiment: str, rows: list[dict]) -> str:
    """The per-experiment table that ``atls run`` prints."""
    head = ("run", "scaler", "e_max", "e_max meas", "t_complete", "tau sat [s]", "qdot sat [s]",
            "tau excess", "qdot_d excess", "wall [s]", "RTF")
    lines = []
    for r in rows:
        lines.append((
            r["name"], r["scaler"], fmt(r["e_max"], ".4g"), fmt(r["e_max_measured"], ".4g"),
            fmt(r["t_complete"], ".3f"), fmt(r["torque_saturation_s"], ".3f"),
            fmt(r["velocity_saturation_s"], ".3f"), fmt(r["torque_excess"], ".3g"),
            fmt(r["velocity_ref_excess"], ".3g"), fmt(r["wall_s"], ".2f"),
            fmt(r["realtime_factor"], ".1f"),
        ))
    return render(experiment, head, lines, left=2)


def output_names(experiment: Experiment) -> list[str]:
    from atls.figures import FIGURE_FILES

    return ["summary.json", f"{experiment.name}.rrd", *FIGURE_FILES.values()]


def run_experiment(experiment: Experiment, out_root: Path, force: bool, *, figures: bool = True,
                   recording: bool = True, stream=None) -> dict:
    """Run every run of one experiment, print its table, write its outputs; return the summary."""
    from atls.run import run, setup

    stream = stream or sys.stdout
    out_dir = out_root / experiment.name
    prepare_dir(out_dir, output_names(experiment), force)  # again: another process may have written
    prepared = setup(experiment)
    results = []
    for spec in experiment.runs:
        print(f"  running {experiment.name}/{spec.name} ({spec.scaler}) ...", file=stream, flush=True)
        results.append(run(experiment, spec, prepared))
    rows = [summary_row(r) for r in results]
    print(format_table(experiment.name, rows), file=stream)
    summary = {**experiment_header(experiment), "runs": rows}
    written = []
    if recording:
        from atls.recording import record_experiment

        rrd = out_dir / f"{experiment.name}.rrd"
        record_experiment(rrd, experiment.name, results, prepared)
        written.append(rrd)
    if figures:
        from atls.figures import paper_figures

        written += paper_figures(out_dir, results, prepared)
    # the summary last: when it is there, the recording and figures beside it are this run's
    write_json(out_dir / "summary.json", json_safe(summary))
    written.insert(0, out_dir / "summary.json")
    print("  wrote " + ", ".join(str(p) for p in written), file=stream)
    bad = [r["name"] for r in rows if not r.get("finite", True)]
    if bad:
        print(f"atls: error: {experiment.name}: runs {', '.join(bad)} produced non-finite values", file=sys.stderr)
    return summary


def _cmd_run(args) -> int:
    configs = [Path(c) for c in args.configs] or [DEFAULT_CONFIG]
    experiments = [load_experiment(c) for c in configs]  # every config checked before any run
    names = [e.name for e in experiments]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(configs[names.index(sorted(dup)[0])], "experiment.name",
                          f"{sorted(dup)[0]!r} is used by more than one config given")
    out = Path(args.out)
    for e in experiments:  # refuse before any run, not after the first experiment's outputs
        prepare_dir(out / e.name, output_names(e), args.force, create=False)
    failed = False
    for e in experiments:
        summary = run_experiment(e, out, args.force, figures=not args.no_figures,
                                 recording=not args.no_recording)
        failed |= any(not r.get("finite", True) for r in summary["runs"])
    return 1 if failed else 0


def _cmd_demo(args) -> int:
    from atls.filter import ATLSFilter, Bounds

    checks = [("--r", math.isfinite(args.r), "must be finite"),
              ("--u-min", math.isfinite(args.u_min) and args.u_min < 0, "must be finite and < 0"),
              ("--u-max", math.isfinite(args.u_max) and args.u_max > 0, "must be finite and > 0"),
              ("--v-min", args.v_min <= 0 and not math.isnan(args.v_min), "must be <= 0"),
              ("--v-max", args.v_max > 0 and not math.isnan(args.v_max), "must be > 0"),
              ("--every", math.isfinite(args.every) and args.every > 0, "must be finite and > 0")]
    for name, ok, what in checks:
        if not ok:
            raise ValueError(f"{name} {what}")
    f = ATLSFilter(args.T)
    b = Bounds(args.u_min, args.u_max, args.v_min, args.v_max)
    print(f"ATLS filter step response: r = {args.r} from rest, T = {args.T} s, "
          f"u in [{args.u_min}, {args.u_max}], xdot in [{args.v_min}, {args.v_max}]")
    print(f"{'k':>6} {'t [s]':>8} {'x':>12} {'xdot':>12} {'xddot':>10}")
    k = 0
    every = max(1, int(round(args.every / args.T)))
    while True:
        s = f.step(args.r, 0.0, b)
        done = abs(s.x - args.r) <= 1e-12 * max(1.0, abs(args.r)) and abs(s.xdot) <= 1e-12
        if k % every == 0 or done:
            print(f"{k:6d} {k * args.T:8.3f} {s.x:12.6f} {s.xdot:12.6f} {s.xddot:10.4f}")
        if done:
            print(f"reached x = r, xdot = 0 after {k} steps ({k * args.T:.3f} s)")
            return 0
        k += 1
        if k > 10_000_000:
            print("not reached", file=sys.stderr)
            return 1


def _lazy_command(module: str):
    def call(args) -> int:
        import importlib

        return importlib.import_module(module).command(args)

    return call


def _lazy_configure(module: str, parser: argparse.ArgumentParser) -> None:
    """A subcommand's module adds its own arguments (``configure_parser``), when it exists."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        parser.set_defaults(func=lambda args: _missing(module))
        return
    mod.configure_parser(parser)


def _missing(module: str) -> int:
    print(f"atls: error: {module} is not available in this installation", file=sys.stderr)
    return 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="atls", description="Online trajectory scaling benchmark (ATLS filter).")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run experiments (default: the paper's)")
    r.add_argument("configs", nargs="*", metavar="CONFIG", help=f"experiment TOML files (default {DEFAULT_CONFIG.name})")
    r.add_argument("--out", default="runs", metavar="DIR", help="output folder (default: runs)")
    r.add_argument("--force", action="store_true", help="overwrite an earlier run's outputs")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--no-recording", action="store_true", help="skip the Rerun recording")
    r.set_defaults(func=_cmd_run)
    for name, module, help_text in (
        ("compare", "atls.compare", "run several scalers on one experiment, side by side"),
        ("sweep", "atls.sweep", "Monte-Carlo and parameter sweeps of an experiment"),
    ):
        c = sub.add_parser(name, help=help_text)
        c.set_defaults(func=_lazy_command(module), _module=module)
        _lazy_configure(module, c)
    d = sub.add_parser("demo", help="print a step response of the filter")
    d.add_argument("--r", type=float, default=1.0, help="target position (default 1)")
    d.add_argument("--T", type=float, default=1e-3, help="sampling time (default 1e-3 s)")
    d.add_argument("--u-min", type=float, default=-3.0)
    d.add_argument("--u-max", type=float, default=1.0)
    d.add_argument("--v-min", type=float, default=0.0)
    d.add_argument("--v-max", type=float, default=0.5)
    d.add_argument("--every", type=float, default=0.1, help="print every this many seconds")
    d.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"atls: error: {exc}", file=sys.stderr)
        return 2
    except OutputExists as exc:
        print(f"atls: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # --out not a folder, not writable, disk full...
        print(f"atls: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        if args.command == "demo":
            print(f"atls: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
