"""How many workers a machine has, and the one BLAS/OpenMP thread each worker gets (what every
backend of :mod:`atls.sweep.backend` shares)."""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

__all__ = ["THREAD_VARS", "default_workers", "single_threaded_env"]

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def single_threaded_env() -> Iterator[None]:
    """Workers started inside inherit one BLAS/OpenMP thread each (no oversubscription)."""
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    for k in THREAD_VARS:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
