"""``atls bench [SUITE]``: the command line of a benchmark suite (:func:`atls.bench.runner.run_bench`; :func:`atls.api.bench` is the same from Python)."""

from __future__ import annotations

import argparse

from atls.bench.runner import format_ranking, run_bench
from atls.bench.suite import DEFAULT_SUITE, load_suite
from atls.core.errors import EXIT_EXISTS, EXIT_INTERRUPTED, EXIT_OK, EXIT_RUNS_FAILED
from atls.experiment.compare import parse_scalers
from atls.outputs.atomic import out_root
from atls.sweep.command import backend_options, table_options

__all__ = ["configure_parser", "command"]


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Run a benchmark suite: every experiment x scaler (x noise seeds) through the sweep machinery, then "
        "write DIR/<suite>/: runs.parquet (every run, resumable), leaderboard.json and leaderboard.parquet "
        "(per experiment and scaler: e_max, completion time over TOPP-RA's, saturations, constraint excess, "
        "path lost, compute time, failures, rank), report.html (one self-contained page) and one "
        "<experiment>.rrd each. "
        f"Exit status {EXIT_RUNS_FAILED} when some runs failed (the outputs are still written), {EXIT_EXISTS} when "
        f"an earlier bench's outputs are there (give --resume or --force), {EXIT_INTERRUPTED} when interrupted "
        "(the table keeps what is done; no report is written).")
    p.add_argument("suite", nargs="?", default=DEFAULT_SUITE, metavar="SUITE",
                   help=f"suite TOML file with a [suite] section, or a built-in suite's name: standard, quick "
                   f"(default: {DEFAULT_SUITE})")
    p.add_argument("--scalers", default=None, metavar="a,b,...",
                   help="comma-separated scalers to run instead of the suite's: built-in names, plugin names or "
                   "module:attribute references (default: the suite's scalers)")
    backend_options(p)
    table_options(p, "bench", writes="suite", replaced="table and report", resumed=", then write the report again")
    p.add_argument("--no-recording", action="store_true",
                   help="skip the Rerun recordings (default: write one .rrd per experiment)")


def command(args: argparse.Namespace) -> int:
    out = out_root("atls bench", args.out)
    scalers = None if args.scalers is None else parse_scalers(args.scalers, "atls bench")
    suite = load_suite(args.suite)
    if scalers is not None:
        suite = suite.with_scalers(scalers)
    # SIGTERM arrives as KeyboardInterrupt (atls.cli): run_bench keeps in the table what is done
    result = run_bench(suite, out, workers=args.workers, backend=args.backend, address=args.address,
                       force=args.force, resume=args.resume, progress=not args.no_progress,
                       recording=not args.no_recording)
    if result.interrupted:
        return EXIT_INTERRUPTED
    lb = result.leaderboard
    print(format_ranking(lb))
    h = lb.header
    print(f"{h['new_runs']} runs in {h['grid_wall_s']:.1f} s, then the report ({lb.failed_runs} of {h['runs']} runs "
          "failed); wrote " + ", ".join(str(p) for p in lb.files))
    return EXIT_RUNS_FAILED if lb.failed_runs else EXIT_OK
