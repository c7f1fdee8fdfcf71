"""Executors: one small protocol to run independent jobs serially, in supervised processes
or on Ray.

Board rows, the seeds of a PPO training and the runs of a washout tuning all go through
it::

    from mcabench.executors import Job, make_executor

    executor = make_executor("process", jobs=2)
    results = executor.map(job_function, [Job(payload) for payload in payloads])

Each result is the job function's return value or a :class:`JobFailed` (never an
exception). The job types live in :mod:`mcabench.executors.jobs`, below every executor.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal, Protocol

from mcabench.executors.jobs import (
    Job,
    JobFailed,
    JobFn,
    Limits,
    LocalProgress,
    P,
    Progress,
    R,
    call_job,
)
from mcabench.executors.process import ProcessExecutor
from mcabench.executors.serial import SerialExecutor

ExecutorKind = Literal["serial", "process", "ray"]
EXECUTOR_KINDS: tuple[ExecutorKind, ...] = ("serial", "process", "ray")


class Executor(Protocol):
    """Anything that runs a job function over jobs and returns one result per job."""

    name: str

    def map(
        self,
        fn: JobFn[P, R],
        jobs: Sequence[Job[P]],
        *,
        on_result: Callable[[int, R | JobFailed], None] | None = None,
    ) -> list[R | JobFailed]:
        """Results in job order; ``on_result(index, result)`` as each job finishes."""
        ...


def make_executor(
    kind: ExecutorKind,
    *,
    jobs: int = 1,
    limits: Limits | None = None,
    ray_address: str | None = None,
    initializer: str | None = None,
) -> Executor:
    """The executor ``kind`` with ``jobs`` parallel workers and per-job ``limits``.

    ``serial`` runs in this process (limits do not apply); ``process`` in supervised worker
    processes, each calling ``initializer`` (``"module:function"``) once before its first
    job; ``ray`` as Ray tasks, on a local instance of ``jobs`` CPUs or the cluster at
    ``ray_address`` (needs the extra ``ray``).
    """
    if kind == "serial":
        return SerialExecutor()
    if kind == "process":
        return ProcessExecutor(jobs=jobs, limits=limits, initializer=initializer)
    if kind == "ray":
        from mcabench.executors.ray import RayExecutor, import_ray

        import_ray()  # fail here, with the install hint, rather than mid-board
        return RayExecutor(address=ray_address, jobs=jobs, limits=limits)
    raise ValueError(f"unknown executor {kind!r}: one of {', '.join(EXECUTOR_KINDS)}")


__all__ = [
    "EXECUTOR_KINDS",
    "Executor",
    "ExecutorKind",
    "Job",
    "JobFailed",
    "JobFn",
    "Limits",
    "LocalProgress",
    "ProcessExecutor",
    "Progress",
    "SerialExecutor",
    "call_job",
    "make_executor",
]
