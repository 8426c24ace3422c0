"""The grid spec: a ``[sweep]`` section turned into the ordered list of grid points.

The section names the ``[[run]]`` it varies (``run``, default: the first run
with noise, else the first run) and the values of each parameter
(:data:`atls.sweep.parameters.PARAMETERS`, ``seeds`` and ``scaler``); the
parameters combine as a grid, and each ``[[sweep.also]]`` table adds one more
grid (the main one with those keys replaced)::

    [sweep]
    run = "filter_noise"                   # the template run
    seeds = 100                            # noise seeds 1..100, or a list [1, 7, 9]
    noise_scale = [0.5, 1.0, 2.0, 4.0]     # x the template's q_pp and qdot_pp (0: no noise)
    scaler = ["none", "atls"]              # default: the template's scaler
    noise = { kind = "uniform", q_pp = 2e-2, qdot_pp = 8e-2 }   # optional: the base noise
    options.atls = { torque_margin = 0.0 } # optional: options per scaler

    [[sweep.also]]                         # more grids: the main one with these keys replaced
    noise_scale = [1.0]
    mass_scale = [0.8, 1.2]

A value may be one number (or name) or a non-empty list of distinct ones.  The
template run's options go to the runs of its own scaler; ``options.<scaler>``
adds to (or sets) the options of any scaler swept.  A run without noise (zero
amplitude) is the same for every seed, so it is run once, with seed ``None``.
Points are ordered seeds outermost, so that a partial sweep covers every cell
with fewer seeds.  A sweep holds at most :data:`MAX_RUNS` runs: a larger grid (say
``seeds = 10000000``) is a ConfigError naming the key that makes it large, found
before any point is built (the points are all held in memory, about 1 kB each).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment, noise_spec, scaler_and_options
from atls.experiment.provenance import config_hash
from atls.experiment.spec import Experiment, RunSpec
from atls.sim.noise import NoiseSpec, silent
from atls.sweep.parameters import BY_NAME, GRID_ORDER, PARAMETERS

__all__ = ["Sweep", "parse_sweep", "load_sweep", "run_id", "KEYS", "MAX_RUNS"]

MAX_RUNS = 100_000
"""The most runs a sweep may hold (the paper's sweep has 4200; 100 000 runs of 14 s are a week on 16 cores)."""

KEYS = ("seeds", "scaler", *(p.name for p in PARAMETERS))
"""The keys a ``[sweep]`` grid may give (``seeds`` gives the ``seed`` column)."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the experiment, its template run, and the grid points in order."""

    experiment: Experiment
    base: RunSpec
    base_noise: NoiseSpec | None
    points: tuple[dict[str, Any], ...]
    options: dict[str, dict[str, Any]]
    config_hash: str

    @property
    def varied(self) -> tuple[str, ...]:
        """The swept columns (besides ``seed``) that take more than one value."""
        return tuple(k for k in GRID_ORDER if len({p[k] for p in self.points}) > 1)

    def limited(self, seeds: int | None) -> "Sweep":
        """The same sweep with only the first ``seeds`` seeds of every grid."""
        if seeds is None:
            return self
        return dataclasses.replace(self, points=tuple(p for p in self.points if p["_seed_rank"] < seeds))


def run_id(p: dict[str, Any]) -> str:
    return "|".join([f"seed={p['seed']}"] + [f"{k}={p[k]!r}" if k != "scaler" else f"scaler={p[k]}"
                                              for k in GRID_ORDER])


def _values(file: Path, key: str, v: Any, kind: str, lo: float = 0.0, lo_ok: bool = True,
            hi: float = math.inf) -> list:
    vals = v if isinstance(v, list) else [v]
    if not vals:
        raise ConfigError(file, key, "must not be an empty list")
    out = []
    for x in vals:
        if kind == "str":
            if not isinstance(x, str) or not x:
                raise ConfigError(file, key, f"must be a name or a list of names, got {x!r}")
        else:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ConfigError(file, key, f"must be a finite number or a list of them, got {x!r}")
            x = float(x)
            if x < lo or (x == lo and not lo_ok):
                raise ConfigError(file, key, f"every value must be {'>=' if lo_ok else '>'} {lo:g}, got {x:g}")
            if x > hi:
                raise ConfigError(file, key, f"every value must be <= {hi:g} (a factor of the experiment's own "
                                  f"value: beyond that the variant measures nothing of the scaler), got {x:g}")
        if x in out:
            raise ConfigError(file, key, f"lists {x!r} twice")
        out.append(x)
    return out


def _seeds(file: Path, key: str, v: Any) -> list[int]:
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise ConfigError(file, key, f"a count of seeds must be >= 1, got {v}")
        if v > MAX_RUNS:  # refused before the list is built
            raise ConfigError(file, key, f"{v} seeds make more runs than a sweep may hold ({MAX_RUNS})")
        return list(range(1, v + 1))
    if isinstance(v, list):
        if not v:
            raise ConfigError(file, key, "must not be an empty list")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
            raise ConfigError(file, key, f"must be a list of integers >= 0, got {v!r}")
        if len(set(v)) != len(v):
            raise ConfigError(file, key, f"lists a seed twice: {v!r}")
        return list(v)
    raise ConfigError(file, key, f"must be a count (seeds 1..N) or a list of seeds, got {v!r}")


def _grid(file: Path, table: dict, prefix: str, defaults: dict[str, list]) -> dict[str, list]:
    grid = {k: list(v) for k, v in defaults.items()}
    for k, v in table.items():
        key = f"{prefix}.{k}"
        if k == "seeds":
            grid["seeds"] = _seeds(file, key, v)
        elif k == "scaler":
            vals = _values(file, key, v, "str")
            for s in vals:
                scaler_and_options(file, prefix, s, {})  # a name that resolves (errors name the key below)
            grid["scaler"] = vals
        elif k in BY_NAME:
            p = BY_NAME[k]
            grid[k] = _values(file, key, v, "float", p.lower, p.lower_ok, p.upper)
        else:
            raise ConfigError(file, key, f"unknown sweep parameter; known: {', '.join(KEYS)}")
    return grid


def _options(file: Path, v: Any) -> dict[str, dict[str, Any]]:
    if not isinstance(v, dict):
        raise ConfigError(file, "sweep.options", "must be a table of tables, like options.atls = { torque_margin = 0.1 }")
    out = {}
    for name, opts in v.items():
        key = f"sweep.options.{name}"
        if not isinstance(opts, dict):
            raise ConfigError(file, key, f"must be a table, got {opts!r}")
        try:
            out[name] = scaler_and_options(file, key, name, opts)[1]
        except ConfigError as exc:  # name the options table, not a run's scaler key
            raise ConfigError(file, exc.key.replace(f"{key}.options", key).replace(f"{key}.scaler", key),
                              exc.message) from None
    return out


def _template(file: Path, experiment: Experiment, run_name: Any) -> RunSpec:
    if run_name is None:
        noisy = [r for r in experiment.runs if r.noise is not None]
        return (noisy or list(experiment.runs))[0]
    if not isinstance(run_name, str):
        raise ConfigError(file, "sweep.run", f"must be the name of a [[run]], got {run_name!r}")
    try:
        return experiment.run(run_name)
    except KeyError:
        raise ConfigError(file, "sweep.run", f"no [[run]] named {run_name!r}; runs: "
                          + ", ".join(r.name for r in experiment.runs)) from None


def _check_size(file: Path, grids: list[dict[str, list]], prefixes: list[str], base_noise: NoiseSpec | None) -> None:
    """Refuse a grid of more than :data:`MAX_RUNS` runs (counted before dedup), naming its largest key."""
    total = 0
    for g, prefix in zip(grids, prefixes):
        cells = math.prod(len(g[k]) for k in GRID_ORDER)
        noisy = 0 if silent(base_noise) else cells // len(g["noise_scale"]) * sum(x != 0.0 for x in g["noise_scale"])
        total += noisy * len(g["seeds"]) + (cells - noisy)
        if total > MAX_RUNS:
            key = max(("seeds", *GRID_ORDER), key=lambda k: len(g[k]))
            raise ConfigError(file, f"{prefix}.{key}", f"the grid has {total} runs ({len(g[key])} values of {key}), "
                              f"more than a sweep may hold ({MAX_RUNS}); split it into several sweeps")


def _points(grids: list[dict[str, list]], base_noise: NoiseSpec | None) -> tuple[dict[str, Any], ...]:
    points: list[tuple[tuple[int, int, int], dict[str, Any]]] = []
    seen: set[str] = set()
    for gi, g in enumerate(grids):
        for ci, combo in enumerate(itertools.product(*(g[k] for k in GRID_ORDER))):
            p = dict(zip(GRID_ORDER, combo))
            noiseless = silent(base_noise) or p["noise_scale"] == 0.0
            for rank, seed in enumerate(g["seeds"]):
                q = dict(p, seed=None if noiseless else seed)
                rid = run_id(q)
                if rid in seen:
                    continue
                seen.add(rid)
                q["run_id"] = rid
                q["_seed_rank"] = rank
                points.append(((rank, gi, ci), q))
                if noiseless:
                    break
    points.sort(key=lambda t: t[0])
    return tuple(p for _, p in points)


def parse_sweep(experiment: Experiment) -> Sweep:
    """Validate ``experiment.raw["sweep"]`` into the grid points; raise ConfigError when it is invalid."""
    file = experiment.source
    table = experiment.raw.get("sweep")
    if table is None:
        raise ConfigError(file, "sweep", "missing section: `atls sweep` needs a [sweep] table")
    if not isinstance(table, dict):
        raise ConfigError(file, "sweep", "must be a table")
    table = dict(table)
    base = _template(file, experiment, table.pop("run", None))
    base_noise = noise_spec(file, table.pop("noise"), "sweep.noise") if "noise" in table else base.noise
    options = _options(file, table.pop("options")) if "options" in table else {}
    also = table.pop("also", [])
    if isinstance(also, dict):
        also = [also]
    if not isinstance(also, list) or not all(isinstance(a, dict) for a in also):
        raise ConfigError(file, "sweep.also", "must be tables: [[sweep.also]] with parameters to replace")
    defaults: dict[str, list] = {"seeds": [base_noise.seed] if base_noise is not None else [0],
                                 "scaler": [base.scaler], **{p.name: [p.default] for p in PARAMETERS}}
    main = _grid(file, table, "sweep", defaults)
    grids = [main] + [_grid(file, a, f"sweep.also[{i}]", main) for i, a in enumerate(also)]
    _check_size(file, grids, ["sweep", *(f"sweep.also[{i}]" for i in range(len(also)))], base_noise)
    if silent(base_noise):
        for i, t in enumerate([table, *also]):
            prefix = "sweep" if i == 0 else f"sweep.also[{i - 1}]"
            for k in ("seeds", "noise_scale"):
                if k in t:
                    raise ConfigError(file, f"{prefix}.{k}", f"run {base.name!r} has no noise to vary; "
                                      "give the sweep a base noise, sweep.noise = { q_pp = ..., qdot_pp = ... }")
    return Sweep(experiment, base, base_noise, _points(grids, base_noise), options, config_hash(experiment))


def load_sweep(file: str | Path) -> Sweep:
    return parse_sweep(load_experiment(file))
