"""The Ray backend: each run a Ray task, on a local Ray instance or the cluster at ``address``.

Workers resolve scaler, path and time-law names as the driver does
(:mod:`atls.core.registry`), and read built-in models and experiments from the
installed package, so the nodes need atls (and any plugin a config names)
installed; nothing is shipped from the source tree.

Each task runs in a Ray worker process of its own, so a run that kills its worker
(a plugin calling ``os._exit``) takes no other run with it; Ray runs it once more
(``max_retries=1``), then it is a failed row ("Ray: WorkerCrashedError: ...") that a
resumed sweep does not retry.  A task Ray lost for a reason of its own (a node that
died, an object lost) is a failed row with ``retry`` set: a resumed sweep runs it again.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Any, Iterator

from atls.core.errors import UsageError
from atls.sweep.threads import THREAD_VARS, default_workers, single_threaded_env
from atls.sweep.worker import Job, Jobs, as_jobs, execute_point, failed_point

__all__ = ["RayBackend", "RAY_INSTALL", "import_ray", "ray_session"]

RAY_INSTALL = "Ray is not installed: pip install 'atls[ray]' (from a checkout: pip install -e '.[ray]')"


def import_ray():
    try:
        import ray
    except ImportError:
        raise UsageError("atls sweep", "--backend ray", RAY_INSTALL) from None
    return ray


@contextlib.contextmanager
def ray_session(workers: int | None, address: str | None):
    """A local Ray instance with ``workers`` CPUs, or a connection to the cluster at ``address``."""
    ray = import_ray()
    owned = not ray.is_initialized()
    if owned:
        if address:
            ray.init(address=address, runtime_env={"env_vars": {k: "1" for k in THREAD_VARS}},
                     logging_level=logging.WARNING, log_to_driver=False)
        else:
            with single_threaded_env():
                ray.init(address="local", num_cpus=workers or default_workers(), include_dashboard=False,
                         logging_level=logging.WARNING, log_to_driver=False)
    try:
        yield ray
    finally:
        if owned:
            ray.shutdown()


def _ray_execute(jobs: dict[str, Job], p: dict[str, Any]) -> dict[str, Any]:
    return execute_point(jobs, p)


def _own_failure(ray, exc: BaseException) -> bool:
    """Whether Ray failed the task for the run's own doing (its worker crashed on each try, or the task
    raised), not for the cluster's."""
    own = tuple(t for t in (getattr(ray.exceptions, n, None) for n in ("WorkerCrashedError", "RayTaskError"))
                if isinstance(t, type))
    return isinstance(exc, own)


class RayBackend:
    """Ray tasks, ``workers`` in flight (default: the cluster's CPUs)."""

    name = "ray"

    def __init__(self, workers: int | None, address: str | None) -> None:
        import_ray()
        self.workers, self.address = workers, address

    def describe(self) -> str:
        return f"Ray at {self.address}" if self.address else f"a local Ray instance ({self.workers or default_workers()} CPUs)"

    def rows(self, jobs: Jobs, points: list[dict]) -> Iterator[dict]:
        by_name = as_jobs(jobs)
        with ray_session(self.workers, self.address) as ray:
            slots = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            remote = ray.remote(num_cpus=1, max_retries=1)(_ray_execute)
            jobs_ref = ray.put(by_name)  # every job, put once in the object store
            todo = list(reversed(points))
            inflight: dict[Any, dict] = {}
            try:
                while todo or inflight:
                    while todo and len(inflight) < 2 * slots:  # a queue ahead of the workers hides the round trip
                        p = todo.pop()
                        inflight[remote.remote(jobs_ref, p)] = p
                    done, _ = ray.wait(list(inflight), num_returns=1)
                    for ref in done:
                        p = inflight.pop(ref)
                        try:
                            yield ray.get(ref)
                        except Exception as exc:  # the task's worker died, or Ray failed it
                            first = str(exc).splitlines()[0] if str(exc) else ""
                            yield failed_point(by_name, p, f"Ray: {type(exc).__name__}: {first}",
                                               retry=not _own_failure(ray, exc))
            finally:
                for ref in inflight:
                    with contextlib.suppress(Exception):
                        ray.cancel(ref, force=True)
