"""A suite as sweep grids: per experiment one grid, every experiment's points in one list.

For each experiment the grid is a ``[sweep]`` section in the language of
:mod:`atls.sweep.grid`, validated by :func:`atls.sweep.grid.parse_sweep`:

* ``scaler`` = the suite's scalers;
* where the experiment has a noisy run, that run is the template and
  ``noise_scale = [0, 1]`` with ``seeds`` = the suite's seeds: each scaler's
  noise-free run (scale 0, run once) and its noisy runs at the template's amplitude,
  one per seed; without a noisy run, the first run without model mismatch is the
  template and each scaler runs once, noise-free;
* ``options.<scaler>``: the options of the experiment's own noise-free run of that
  scaler without model mismatch, as :func:`atls.experiment.compare.compare_specs` takes them.

Each point names its experiment (:data:`atls.sweep.worker.JOB_KEY`), its run id is the
grid's prefixed with ``experiment=<name>|``, and the noise-free points ask for the
benchmark's figures (``_figures``: :func:`atls.bench.runfigures.run_figures`).  The
points are ordered by seed rank first, then by experiment, so that the noise-free runs
of every experiment come first and a partial bench covers every cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from atls.bench.suite import Suite
from atls.experiment.compare import own_options
from atls.experiment.spec import Experiment
from atls.sim.noise import silent
from atls.sweep.grid import Sweep, parse_sweep
from atls.sweep.worker import JOB_KEY, Job

__all__ = ["Plan", "plan", "grid_table", "FIGURES"]

FIGURES = "atls.bench.runfigures:run_figures"
"""The figures function of the benchmark's jobs (see :class:`atls.sweep.worker.Job`)."""


def _plain(r) -> bool:
    return r.mass_scale == 1.0 and r.friction_scale == 1.0


def grid_table(e: Experiment, scalers: tuple[str, ...], seeds: tuple[int, ...]) -> dict[str, Any]:
    """The ``[sweep]`` table of experiment ``e`` in the suite (see the module text)."""
    options = {name: own for name in scalers if (own := own_options(e, name)) is not None}
    noisy = [r for r in e.runs if not silent(r.noise)]
    table: dict[str, Any] = {"scaler": list(scalers)}
    if options:
        table["options"] = options
    if noisy:
        table.update(run=noisy[0].name, noise_scale=[0.0, 1.0], seeds=list(seeds))
    else:
        table["run"] = next((r for r in e.runs if _plain(r)), e.runs[0]).name
    return table


@dataclass(frozen=True)
class Plan:
    """The suite's grids (by experiment), their jobs, and every point in run order."""

    suite: Suite
    sweeps: dict[str, Sweep]
    jobs: dict[str, Job]
    points: tuple[dict[str, Any], ...]

    def nominal(self, experiment: str) -> list[dict[str, Any]]:
        """The noise-free points of ``experiment``, in the suite's scaler order."""
        pts = {p["scaler"]: p for p in self.points if p[JOB_KEY] == experiment and p["seed"] is None}
        return [pts[s] for s in self.suite.scalers if s in pts]

    def noisy(self, experiment: str) -> bool:
        """Whether ``experiment`` has noisy runs in the grid."""
        return any(p[JOB_KEY] == experiment and p["seed"] is not None for p in self.points)


def plan(suite: Suite) -> Plan:
    """The grids of ``suite`` (errors in a grid are the experiment's ConfigError)."""
    sweeps, jobs = {}, {}
    ordered: list[tuple[tuple, dict]] = []
    for xi, e in enumerate(suite.experiments):
        s = parse_sweep(e.replace(raw={**e.raw, "sweep": grid_table(e, suite.scalers, suite.seeds)}))
        sweeps[e.name] = s
        jobs[e.name] = Job.of(s, figures=FIGURES)
        for pi, p in enumerate(s.points):
            q = dict(p, run_id=f"{JOB_KEY}={e.name}|{p['run_id']}", _figures=p["seed"] is None)
            q[JOB_KEY] = e.name
            ordered.append(((p["_seed_rank"], xi, pi), q))
    ordered.sort(key=lambda t: t[0])
    return Plan(suite, sweeps, jobs, tuple(p for _, p in ordered))
