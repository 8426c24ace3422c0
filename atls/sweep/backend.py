"""Where a sweep's runs go: one small interface, two implementations (a local pool, Ray).

A backend takes the jobs (one :class:`~atls.sweep.worker.Job`, or a mapping of
jobs by name whose points each name their own: :data:`~atls.sweep.worker.JOB_KEY`)
and the points to run, and yields one table row per point as runs finish, in any
order; the points of several experiments go through one invocation, so the workers
stay busy until the last run; it never raises
for a failed run (that is a row with ``status = "failed"``), and it stops its
workers when the consumer stops iterating or an interrupt arrives.
"""

from __future__ import annotations

import warnings
from typing import Iterator, Protocol

from atls.core.errors import AtlsWarning, UsageError
from atls.sweep.local import InProcessBackend, LocalBackend, main_module_problem
from atls.sweep.raycluster import RayBackend
from atls.sweep.threads import THREAD_VARS, default_workers, single_threaded_env
from atls.sweep.worker import Jobs

__all__ = ["Backend", "make_backend", "default_workers", "single_threaded_env", "THREAD_VARS"]

class Backend(Protocol):
    name: str

    def describe(self) -> str:
        """Where the runs go, for the sweep's first line."""
        ...

    def rows(self, jobs: Jobs, points: list[dict]) -> Iterator[dict]:
        """One row per point, as runs finish (each point run with its own job)."""
        ...


def make_backend(name: str, workers: int | None, address: str | None, command: str = "atls.api.sweep") -> Backend:
    """``local`` (a process pool of ``workers``, default all cores) or ``ray`` (Ray tasks on a
    local instance or the cluster at ``address``).

    Where spawned workers cannot start from this process's main module
    (:func:`atls.sweep.local.main_module_problem`), ``local`` runs in this process, one run at a
    time: always for a main module without a file (a script read from stdin; with a warning where
    ``workers`` asked for more), and for a script that starts the runs at its top level without
    ``if __name__ == "__main__":`` only where ``workers`` is 1; otherwise that is a UsageError of
    ``command`` (a script calls the Python API) naming ``workers``, raised before any run."""
    if name == "local":
        problem = main_module_problem()
        if problem is None:
            return LocalBackend(workers or default_workers())
        if problem.unguarded and workers != 1:
            raise UsageError(command, "workers", f"{problem.text}: every worker process would run the script again "
                             'and fail; put the call under `if __name__ == "__main__":` (or pass workers=1 to run '
                             "in this process, one run at a time)")
        if workers not in (None, 1):
            warnings.warn(f"{problem.text}: the {workers} workers asked for cannot start; the runs go one at a "
                          "time in this process", AtlsWarning, stacklevel=3)
        return InProcessBackend("workers=1" if problem.unguarded else "a main module without a file")
    return RayBackend(workers, address)
