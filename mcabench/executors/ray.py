"""The Ray executor: each job a Ray task, on a local Ray instance or a cluster.

Results come back to the driver, so a cluster needs no shared file system. Ray's own
isolation replaces the process executor's supervisor: a task past the timeout is cancelled
(force-killed), a crashed or out-of-memory worker fails its job only. Memory is Ray's to
police, and a job's progress is not reported back (a failure carries the job's starting
progress). Needs the optional extra ``ray``.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from mcabench.executors.jobs import Job, JobFailed, JobFn, Limits, LocalProgress, P, R, call_job

RAY_INSTALL = "pip install -c constraints.txt -e '.[ray]'"


def import_ray() -> Any:
    """The ``ray`` module, or ImportError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ImportError(f"the Ray executor needs Ray: {RAY_INSTALL}") from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, initialised for the duration: joins ``address`` or starts a local instance with
    ``num_cpus`` CPUs (None: all cores); an instance already running is used as it is."""
    ray = import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
        ray.init(**kwargs)
    try:
        yield ray
    finally:
        if started_here:
            ray.shutdown()


def _remote_call(fn: Any, job: Job[Any]) -> Any:
    return call_job(fn, job, LocalProgress(job.progress))


class RayExecutor:
    """Run jobs as Ray tasks, one CPU each."""

    name = "ray"

    def __init__(
        self, address: str | None = None, jobs: int | None = None, limits: Limits | None = None
    ) -> None:
        self.address = address
        self.jobs = jobs
        self.limits = limits or Limits()

    def map(
        self,
        fn: JobFn[P, R],
        jobs: Sequence[Job[P]],
        *,
        on_result: Callable[[int, R | JobFailed], None] | None = None,
    ) -> list[R | JobFailed]:
        """Results in job order; ``on_result(index, result)`` in completion order."""
        results: list[R | JobFailed | None] = [None] * len(jobs)

        def finish(i: int, got: R | JobFailed) -> None:
            results[i] = got
            if on_result is not None:
                on_result(i, got)

        with ray_session(self.address, self.jobs) as ray:
            remote = ray.remote(max_retries=0, num_cpus=1)(_remote_call)
            # Submit no more tasks than there are CPUs, so that a task's clock for the
            # timeout starts when it starts running, not when it joins Ray's queue.
            slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
            pending = deque(enumerate(jobs))
            in_flight: dict[Any, tuple[int, float]] = {}
            while pending or in_flight:
                while pending and len(in_flight) < slots:
                    i, job = pending.popleft()
                    in_flight[remote.remote(fn, job)] = (i, time.monotonic())
                done, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.2)
                for ref in done:
                    i, _ = in_flight.pop(ref)
                    try:
                        got = ray.get(ref)
                    except Exception as exc:  # a crashed worker, out of memory
                        got = JobFailed(
                            f"the Ray task failed: {type(exc).__name__}", jobs[i].progress
                        )
                    finish(i, got)
                now = time.monotonic()
                for ref, (i, start) in list(in_flight.items()):
                    if now - start > self.limits.timeout_s:
                        ray.cancel(ref, force=True)
                        del in_flight[ref]
                        reason = f"timed out after {self.limits.timeout_s:g} s"
                        finish(i, JobFailed(reason, jobs[i].progress))
        return [r for r in results if r is not None]
