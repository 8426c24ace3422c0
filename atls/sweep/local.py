"""The local backend: a spawn-context process pool on this machine, surviving crashed workers.

At most ``workers`` runs are in flight.  A worker process that dies (a crash
in native code) breaks the pool: a new pool is started and the runs that were
in flight are tried again; a run in flight at two such breaks is recorded as
failed.  On an interrupt (or when the consumer stops) the pool's processes are
terminated at once, and a worker whose parent is gone (killed) exits by itself.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Iterator

from atls.sweep.backend import single_threaded_env
from atls.sweep.worker import Job, Jobs, as_jobs, execute_point, failed_point

__all__ = ["LocalBackend"]

_WORKER_JOBS: dict[str, Job] | None = None
_DIED = "the worker process died while running it"


def _exit_with_parent() -> None:
    """A worker whose parent is gone (killed) exits, instead of waiting for work forever."""
    import os
    from multiprocessing.connection import wait as wait_for

    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        wait_for([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="atls-parent-watch", daemon=True).start()


def _forget_prepared() -> None:
    """At the worker's exit: drop what it prepared before the interpreter shuts down, so that
    extension objects (Ruckig's) are freed in order instead of reported as leaked."""
    import gc

    from atls.sweep import worker

    worker.forget_prepared()
    gc.collect()


def _init(jobs: dict[str, Job]) -> None:
    global _WORKER_JOBS
    import atexit

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    _exit_with_parent()
    atexit.register(_forget_prepared)
    _WORKER_JOBS = jobs
    import atls.run  # noqa: F401  (imports before the first run, not during it)


def _execute(p: dict[str, Any]) -> dict[str, Any]:
    assert _WORKER_JOBS is not None
    return execute_point(_WORKER_JOBS, p)


class LocalBackend:
    """Runs on ``workers`` processes of this machine."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._strikes: dict[str, int] = {}

    def describe(self) -> str:
        return f"{self.workers} worker process{'es' if self.workers != 1 else ''}"

    def rows(self, jobs: Jobs, points: list[dict]) -> Iterator[dict]:
        by_name = as_jobs(jobs)  # every worker gets every job once, when it starts
        todo = list(reversed(points))
        with single_threaded_env():  # held while the pool runs: it starts its processes as work arrives
            while todo:
                yield from self._one_pool(by_name, todo)

    def _strike(self, jobs: dict[str, Job], p: dict, todo: list[dict]) -> dict | None:
        """A run lost with its worker: tried again once, then a failed row."""
        n = self._strikes[p["run_id"]] = self._strikes.get(p["run_id"], 0) + 1
        if n >= 2:
            return failed_point(jobs, p, _DIED)
        todo.append(p)
        return None

    def _one_pool(self, jobs: dict[str, Job], todo: list[dict]) -> Iterator[dict]:
        """Runs ``todo`` on one pool until it is done or the pool breaks."""
        before = set(mp.active_children())
        pool = ProcessPoolExecutor(max_workers=max(1, min(self.workers, len(todo))),
                                   mp_context=mp.get_context("spawn"), initializer=_init, initargs=(jobs,))
        inflight: dict[Any, dict] = {}
        try:
            while todo or inflight:
                while todo and len(inflight) < self.workers:
                    p = todo.pop()
                    inflight[pool.submit(_execute, p)] = p
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                broken = False
                for f in done:
                    p = inflight.pop(f)
                    try:
                        yield f.result()
                    except BrokenProcessPool:
                        broken = True
                        row = self._strike(jobs, p, todo)
                        if row is not None:
                            yield row
                    except Exception as exc:  # e.g. a result that would not unpickle
                        yield failed_point(jobs, p, f"{type(exc).__name__}: {exc}")
                if broken:  # the rest of the broken pool's runs: try again on a new one
                    for p in inflight.values():
                        row = self._strike(jobs, p, todo)
                        if row is not None:
                            yield row
                    inflight.clear()
                    pool.shutdown(wait=False, cancel_futures=True)
                    return
        except BaseException:  # interrupted (Ctrl-C, SIGTERM) or the consumer stopped: stop the workers now
            for proc in set(mp.active_children()) - before:
                with contextlib.suppress(Exception):
                    proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)  # joined: its queues' semaphores are released
            raise
        pool.shutdown(wait=True, cancel_futures=True)
