"""The job types every executor shares: what to run, its limits, and how it failed.

An executor runs a *job function* ``fn(payload, progress) -> result`` over many payloads.
``fn`` must be a module-level function and payloads and results picklable, so that the
same job runs in this process, in a supervised worker process or as a Ray task. A job
may set ``progress.value`` (an int) as it goes, so that a failure can say where it was: a
board row sets the step index, a training run its update count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

P = TypeVar("P")
R = TypeVar("R")


class Progress(Protocol):
    """Where a running job is, as an int it sets itself (shared memory across processes)."""

    value: int


class LocalProgress:
    """A :class:`Progress` for a job that runs in this process."""

    def __init__(self, value: int = 0) -> None:
        self.value = value


JobFn = Callable[[P, Progress], R]
"""A job function: module-level, so that it pickles by reference."""


@dataclass(frozen=True)
class Limits:
    """Per-job limits of the process and Ray executors.

    Attributes
    ----------
    timeout_s : float
        Wall time one job may take, from its start in the worker to its result, s.
    memory_mb : float
        Resident memory a worker may use while running a job, MiB (process executor).
    """

    timeout_s: float = 300.0
    memory_mb: float = 4096.0


@dataclass(frozen=True)
class Job(Generic[P]):
    """One unit of work.

    Attributes
    ----------
    payload
        The job function's first argument.
    log : str or None
        File that receives what the job prints, C code included (the process executor
        redirects the worker's stdout and stderr there; an empty log is removed).
    progress : int
        Value of ``progress.value`` when the job starts.
    """

    payload: P
    log: str | None = None
    progress: int = 0


@dataclass(frozen=True)
class JobFailed:
    """What an executor returns for a job that gave no result.

    Attributes
    ----------
    reason : str
        One line: ``timed out after 300 s``, ``the worker process crashed (SIGSEGV)``,
        ``raised ValueError: ...``.
    progress : int
        The job's last ``progress.value``.
    traceback : str or None
        The Python traceback, when the job raised.
    """

    reason: str
    progress: int
    traceback: str | None = None


def call_job(fn: JobFn[P, R], job: Job[P], progress: Progress) -> R | JobFailed:
    """Run ``fn`` on ``job`` in this process; an exception becomes :class:`JobFailed`."""
    import traceback

    progress.value = job.progress
    try:
        return fn(job.payload, progress)
    except Exception as exc:
        return JobFailed(
            f"raised {type(exc).__name__}: {exc}", int(progress.value), traceback.format_exc()
        )
