"""The serial executor: every job in this process, one after the other.

No protection against a hang or a crash, and what a job prints reaches this terminal:
for tests, notebooks and debugging (a breakpoint in a job works here).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mcabench.executors.jobs import Job, JobFailed, JobFn, LocalProgress, P, R, call_job


class SerialExecutor:
    """Run jobs in this process, in order."""

    name = "serial"

    def map(
        self,
        fn: JobFn[P, R],
        jobs: Sequence[Job[P]],
        *,
        on_result: Callable[[int, R | JobFailed], None] | None = None,
    ) -> list[R | JobFailed]:
        """Results in job order; ``on_result(index, result)`` as each one finishes."""
        results: list[R | JobFailed] = []
        for index, job in enumerate(jobs):
            got = call_job(fn, job, LocalProgress(job.progress))
            results.append(got)
            if on_result is not None:
                on_result(index, got)
        return results
