"""The local backend: a spawn-context process pool on this machine, surviving crashed workers.

At most ``workers`` runs are in flight.  A worker process that dies (a crash
in native code, a plugin calling ``os._exit``) breaks the pool and every run in
flight with it: those runs are then run again one at a time, each alone in a
fresh one-worker pool, so that the run that kills its worker is found exactly.
That run is recorded as failed ("the worker process died while running it"; it
would kill its worker again, so a resumed sweep does not retry it); the others
give their rows as usual and are never marked failed.  Then the pool goes on with
the rest.  On an interrupt (or when the consumer stops) the pool's processes are
terminated at once, and a worker whose parent is gone (killed) exits by itself.

:class:`InProcessBackend` runs the points one after the other in this process: for a
main module that the spawned workers cannot import (see :func:`main_module_problem`).
"""

from __future__ import annotations

import ast
import atexit
import contextlib
import gc
import multiprocessing as mp
import os
import signal
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for
from typing import Any, Generator, Iterator

from atls.sweep import worker
from atls.sweep.threads import single_threaded_env
from atls.sweep.worker import Job, Jobs, as_jobs, execute_point, failed_point

__all__ = ["LocalBackend", "InProcessBackend", "MainProblem", "main_module_problem"]

_WORKER_JOBS: dict[str, Job] | None = None
_DIED = "the worker process died while running it"


@dataclass(frozen=True)
class MainProblem:
    """Why spawned workers cannot start from this process's main module: ``unguarded`` (the call
    runs at the top level of the main script, outside ``if __name__ == "__main__":``, so every worker
    would run the script, and the call, again) or not (the main module has no file to import: a
    script read from stdin)."""

    text: str
    unguarded: bool


def _is_main_guard(node: ast.AST) -> bool:
    """``if __name__ == "__main__":`` (either way round)."""
    if not (isinstance(node, ast.If) and isinstance(node.test, ast.Compare) and len(node.test.ops) == 1
            and isinstance(node.test.ops[0], ast.Eq)):
        return False
    sides = [node.test.left, *node.test.comparators]
    return (any(isinstance(x, ast.Name) and x.id == "__name__" for x in sides)
            and any(isinstance(x, ast.Constant) and x.value == "__main__" for x in sides))


def _guarded(source: str, line: int) -> bool:
    """Whether ``line`` of the module ``source`` lies inside an ``if __name__ == "__main__":`` block."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return True  # not a file we can read as Python: assume the usual guard
    return any(_is_main_guard(n) and n.lineno <= line <= (n.end_lineno or n.lineno) for n in ast.walk(tree))


def _main_frame_line(main) -> int | None:
    """The line of the main module's top-level code that is running now (``None``: none is; the
    call comes from a function called later, a thread, an interactive prompt)."""
    frame = sys._getframe(1)
    found = None
    while frame is not None:
        if frame.f_code.co_name == "<module>" and frame.f_globals is vars(main):
            found = frame.f_lineno
        frame = frame.f_back
    return found


def main_module_problem() -> MainProblem | None:
    """What keeps a spawned worker from starting in this process (see :class:`MainProblem`), found
    before any worker starts; ``None`` where nothing does (a guarded script, ``python -c``, a
    notebook, the ``atls`` command)."""
    main = sys.modules.get("__main__")
    file = getattr(main, "__file__", None)
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    if main is None or file is None or name == "__main__" or name.endswith(".__main__"):
        return None  # nothing spawn runs again: python -c, a notebook, python -m of a package
    if not os.path.isfile(file):
        return MainProblem(f"the main module ({file}) is no file the worker processes could import", False)
    line = _main_frame_line(main)
    if line is None:
        return None
    try:
        source = open(file, encoding="utf-8").read()
    except (OSError, UnicodeDecodeError):
        return None
    if _guarded(source, line):
        return None
    return MainProblem(f"{file}, line {line}, starts the runs at the top level of the main script, outside "
                       '`if __name__ == "__main__":`', True)


def _exit_with_parent() -> None:
    """A worker whose parent is gone (killed) exits, instead of waiting for work forever."""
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

    worker.forget_prepared()
    gc.collect()


def _init(jobs: dict[str, Job]) -> None:
    global _WORKER_JOBS
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    _exit_with_parent()
    atexit.register(_forget_prepared)
    _WORKER_JOBS = jobs
    import atls.experiment.run  # noqa: F401  (imports before the first run, not during it)


def _execute(p: dict[str, Any]) -> dict[str, Any]:
    assert _WORKER_JOBS is not None
    return execute_point(_WORKER_JOBS, p)


class LocalBackend:
    """Runs on ``workers`` processes of this machine."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def describe(self) -> str:
        return f"{self.workers} worker process{'es' if self.workers != 1 else ''}"

    def rows(self, jobs: Jobs, points: list[dict]) -> Iterator[dict]:
        by_name = as_jobs(jobs)  # every worker gets every job once, when it starts
        todo = list(reversed(points))
        with single_threaded_env():  # held while the pool runs: it starts its processes as work arrives
            while todo:
                lost = yield from self._one_pool(by_name, todo, self.workers)
                yield from self._isolate(by_name, lost)

    def _isolate(self, jobs: dict[str, Job], suspects: list[dict]) -> Iterator[dict]:
        """The runs of a broken pool, each alone in a one-worker pool: one whose pool breaks again
        killed its worker itself (a failed row); the others are rows as usual."""
        todo = list(reversed(suspects))
        while todo:
            for p in (yield from self._one_pool(jobs, todo, 1)):
                yield failed_point(jobs, p, _DIED)

    def _one_pool(self, jobs: dict[str, Job], todo: list[dict], width: int) -> Generator[dict, None, list[dict]]:
        """Runs ``todo`` on one pool of ``width`` workers until it is done or the pool breaks; returns
        the runs that were in flight when it broke (none when it did not)."""
        before = set(mp.active_children())
        pool = ProcessPoolExecutor(max_workers=max(1, min(width, len(todo))),
                                   mp_context=mp.get_context("spawn"), initializer=_init, initargs=(jobs,))
        inflight: dict[Any, dict] = {}
        try:
            while todo or inflight:
                while todo and len(inflight) < width:
                    p = todo.pop()
                    inflight[pool.submit(_execute, p)] = p
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                lost: list[dict] = []
                for f in done:
                    p = inflight.pop(f)
                    try:
                        yield f.result()
                    except BrokenProcessPool:
                        lost.append(p)
                    except Exception as exc:  # e.g. a result that would not unpickle
                        yield failed_point(jobs, p, f"{type(exc).__name__}: {exc}")
                if lost:  # every run still in flight went down with the pool
                    lost += inflight.values()
                    inflight.clear()
                    pool.shutdown(wait=True, cancel_futures=True)
                    return lost
        except BaseException:  # interrupted (Ctrl-C, SIGTERM) or the consumer stopped: stop the workers now
            for proc in set(mp.active_children()) - before:
                with contextlib.suppress(Exception):
                    proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)  # joined: its queues' semaphores are released
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        return []


class InProcessBackend:
    """Runs the points one after the other in this process (``why``: for the sweep's first line)."""

    name = "local"

    def __init__(self, why: str) -> None:
        self.why = why

    def describe(self) -> str:
        return f"this process, one run at a time ({self.why})"

    def rows(self, jobs: Jobs, points: list[dict]) -> Iterator[dict]:
        try:
            for p in points:
                yield execute_point(jobs, p)
        finally:
            worker.forget_prepared()  # the robots and scalers of the runs: not kept in the caller's process
