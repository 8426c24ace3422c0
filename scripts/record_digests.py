#!/usr/bin/env python
"""Record the digest of every logged array of every built-in experiment: the proof that nothing changed.

For every built-in experiment (suites are not experiments), through the Python API:

* every run of ``api.run_all`` (with its noise, which is seeded), keyed
  ``<experiment>/run/<run name>/<array>``;
* every entry of ``atls compare`` with every built-in scaler (``api.compare``: one noise-free
  run per scaler), keyed ``<experiment>/compare/<scaler>/<array>``.

``<array>`` is every signal the run's log exposes by name (``atls.sim.log.SCALARS`` and ``VECTORS``;
``infeasible`` as the log's flag array, bool), ``vel_clipped`` (the int32 counts of velocity-clipped
physics steps) and ``infeasible_column`` (the float column the flag is read from).  A digest is the
sha256 of the array's dtype, shape and C-contiguous bytes, so one changed bit, a changed dtype or a
changed length shows.  Each run's ``plant_loop`` / ``control_cycle`` and ``e_max`` are kept beside
the digests for whoever reads a mismatch (they are not part of the proof: the reference Python
loop gives the same bits, tests/test_plant_compiled.py).

The digests are of the default run path; the script refuses to record where a run did not take the
compiled loop and the lean cycle.  It takes ``atls`` as it finds it on the import path (record from a
clean checkout of the commit to prove, e.g. a ``git worktree``, with ``PYTHONPATH`` pointing at it).
tests/test_digests.py recomputes the digests with this module's functions and compares.

Usage: ``python scripts/record_digests.py [--out tests/data/digests.json] [experiment ...]``.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, Iterable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "tests" / "data" / "digests.json"
FORMAT = 1

EXCLUDED: dict[str, str] = {}
"""Arrays left out, by name, with the reason.  None: three recordings, each in its own process, gave
the same bits for every array (the log holds no wall-clock figure; a run's ``wall_s`` and compare's
``compute_us_*`` live outside it and are not digested)."""

VERSIONED = ("numpy", "mujoco", "pin", "toppra", "ruckig")
"""Distributions whose version is kept with the digests: a mismatch after an upgrade points there."""


def array_digest(a: np.ndarray) -> str:
    """sha256 of ``a``'s dtype, shape and C-contiguous bytes (``-0.0``, NaN payloads included)."""
    a = np.asarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def log_arrays(log) -> dict[str, np.ndarray]:
    """Every array the run's log exposes, by name."""
    # the names come from the log's own module, wherever a refactoring puts it
    module = sys.modules[type(log).__module__]
    arrays = {name: getattr(log, name) for name in (*module.SCALARS, *module.VECTORS)}
    arrays["vel_clipped"] = log.vel_clipped
    arrays["infeasible_column"] = log.table[: log.length, log.column("infeasible")]
    return {name: a for name, a in arrays.items() if name not in EXCLUDED}


def result_digests(prefix: str, result) -> tuple[dict[str, str], dict[str, Any]]:
    """The digests of one run's log, keyed ``<prefix>/<array>``, and what a reader of a mismatch wants."""
    digests = {f"{prefix}/{name}": array_digest(a) for name, a in log_arrays(result.log).items()}
    info = {"plant_loop": result.plant_loop, "control_cycle": result.control_cycle,
            "e_max": result.metrics.e_max, "length": result.log.length}
    return digests, info


def experiment_digests(name: str, scaler_names: Iterable[str]) -> tuple[dict[str, str], dict[str, dict]]:
    """Every run of the built-in experiment ``name`` and its comparison of ``scaler_names``:
    ``(digests, info)``, info keyed ``<experiment>/run/<run>`` and ``<experiment>/compare/<scaler>``
    (a compare entry that failed has its ``error`` and no digests)."""
    from atls import api

    digests: dict[str, str] = {}
    info: dict[str, dict] = {}
    for result in api.run_all(api.prepare(api.load(name))):
        prefix = f"{name}/run/{result.spec.name}"
        d, info[prefix] = result_digests(prefix, result)
        digests.update(d)
    comparison = api.compare(name, list(scaler_names))
    for entry in comparison.entries:
        prefix = f"{name}/compare/{entry.spec.scaler}"
        if entry.result is None:
            info[prefix] = {"error": entry.error}
            continue
        d, info[prefix] = result_digests(prefix, entry.result)
        digests.update(d)
    return digests, info


def builtin_experiments() -> list[str]:
    """The built-in experiments, by name (the suites, files with a ``[suite]`` table, left out)."""
    from atls.experiment import builtins

    return [n for n in builtins.experiment_names()
            if "suite" not in tomllib.loads(builtins.experiment_file(n).read_text(encoding="utf-8"))]


def builtin_scalers() -> list[str]:
    """The built-in scalers, by name (plugins left out)."""
    from atls import scalers

    plugins = set(scalers.REGISTRY.plugin_names())
    return [n for n in scalers.names() if n not in plugins]


def not_default_path(info: dict[str, dict]) -> list[str]:
    """The runs that did not take the compiled loop and the lean cycle."""
    return [key for key, i in info.items()
            if "error" not in i and (i["plant_loop"], i["control_cycle"]) != ("C", "C")]


def _source_commit(package_dir: Path) -> dict[str, Any]:
    """The commit of the checkout ``atls`` was imported from, and whether its tree was clean."""
    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True, text=True, check=True)
        except (OSError, subprocess.CalledProcessError):
            return None
        return done.stdout.strip()

    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD"), "clean": None if status is None else status == ""}


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for dist in VERSIONED:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def record(experiments: list[str], scaler_names: list[str]) -> dict[str, Any]:
    """The document of tests/data/digests.json for ``experiments`` and ``scaler_names``."""
    import atls

    digests: dict[str, str] = {}
    info: dict[str, dict] = {}
    for name in experiments:
        d, i = experiment_digests(name, scaler_names)
        digests.update(d)
        info.update(i)
    return {
        "format": FORMAT,
        "about": "sha256 of dtype|shape|bytes of every logged array; written by scripts/record_digests.py, "
                 "checked by tests/test_digests.py",
        "source": _source_commit(Path(atls.__file__).resolve().parent),
        "versions": _versions(),
        "excluded": dict(EXCLUDED),
        "experiments": experiments,
        "scalers": scaler_names,
        "runs": info,
        "digests": digests,
    }


def main(argv: list[str] | None = None) -> int:
    import atls

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the JSON file written (default %(default)s)")
    parser.add_argument("experiments", nargs="*", help="built-in experiments (default: all of them)")
    args = parser.parse_args(argv)
    from atls.experiment import builtins

    # the experiments and models are data packages, found apart from atls/ (an editable install maps them)
    print(f"atls from {Path(atls.__file__).resolve().parent}, experiments from {builtins.experiments_dir().resolve()}, "
          f"models from {builtins.models_dir().resolve()}", file=sys.stderr)
    t0 = time.perf_counter()
    doc = record(args.experiments or builtin_experiments(), builtin_scalers())
    off = not_default_path(doc["runs"])
    if off:
        print(f"record_digests: not the default run path (compiled loop, lean cycle): {', '.join(off)}; "
              "build the compiled parts (pip install -e .) and leave ATLS_PURE_PYTHON unset", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"{len(doc['digests'])} digests of {len(doc['runs'])} runs in {time.perf_counter() - t0:.1f} s "
          f"-> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
