"""``atls sweep CONFIG``: the command line of a sweep."""

from __future__ import annotations

import argparse

from atls.core.errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_RUNS_FAILED, UsageError
from atls.outputs.atomic import out_root
from atls.sweep.grid import load_sweep
from atls.sweep.runner import run_sweep

__all__ = ["configure_parser", "backend_options", "table_options", "command"]


def backend_options(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--backend`` and ``--address``: where the runs go (``atls sweep`` and ``atls bench``)."""
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (local backend; default: all cores) or Ray tasks in flight (ray "
                   "backend; default: the cluster's CPUs)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: Ray tasks (pip install 'atls[ray]') "
                   "(default: local)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="the Ray cluster to run on, host:port (ray backend; default: a local Ray instance)")


def table_options(p: argparse.ArgumentParser, command: str, writes: str, replaced: str, resumed: str = "") -> None:
    """``--out``, ``--force`` / ``--resume`` and ``--no-progress``: the resumable run table of ``command``
    (``atls sweep`` and ``atls bench``), which writes ``DIR/<writes>/``; ``--force`` replaces its
    ``replaced``, ``--resume`` runs the missing runs, ``resumed`` says what it does after them."""
    p.add_argument("--out", default="runs", metavar="DIR",
                   help=f"output folder (default: runs); the {command} writes DIR/<{writes}>/")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help=f"start over, replacing an earlier {command}'s {replaced} "
                   "(default, with neither --force nor --resume: refuse to touch them, exit status 1)")
    g.add_argument("--resume", action="store_true", help="keep the runs in the table, run only the missing ones"
                   f"{resumed} (default: see --force)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (default: show one)")


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Run the [sweep] of an experiment config: every grid point of noise seeds and amplitudes, "
                     "limit scales, gains, model mismatch and scalers; write runs.parquet, stats.json and plots. "
                     f"Exit status {EXIT_RUNS_FAILED} when some runs failed (the table and statistics are still "
                     f"written), {EXIT_INTERRUPTED} when interrupted (the table keeps what is done).")
    p.add_argument("config", metavar="CONFIG", help="experiment TOML file (or a built-in experiment's name) "
                   "with a [sweep] section")
    backend_options(p)
    table_options(p, "sweep", writes="experiment", replaced="outputs")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="run at most N of the missing runs now, spread over the grid (default: all)")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="use only the first N seeds of every grid (default: all the config lists)")


def command(args: argparse.Namespace) -> int:
    out = out_root("atls sweep", args.out)
    sweep = load_sweep(args.config)
    if args.seeds is not None:
        if args.seeds < 1:
            raise UsageError("atls sweep", "--seeds", f"must be >= 1, got {args.seeds}")
        sweep = sweep.limited(args.seeds)
    # SIGTERM arrives as KeyboardInterrupt (atls.cli): run_sweep keeps the table of what is done
    result = run_sweep(sweep, out, workers=args.workers, backend=args.backend, address=args.address,
                       force=args.force, resume=args.resume, limit=args.limit, progress=not args.no_progress)
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_RUNS_FAILED if result.failed else EXIT_OK
