"""Run a board's matrix as Ray tasks: the same rows, on a local Ray instance or a cluster.

Each row is one Ray task running :func:`mcabench.board.execute`, the code the local
workers run, so the metrics are identical (latency aside). Trajectories come back to the
driver with the row and are written there, so a cluster needs no shared file system.
Ray's own isolation replaces the local supervisor's: a task past the run timeout is
cancelled (force-killed), a crashed or out-of-memory worker fails its row only.
Needs the optional extra ``ray`` (``pip install -c constraints.txt -e ".[ray]"``).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mcabench.board import CachedRow, RunTask, execute, failed_row
from mcabench.results import save_trajectory
from mcabench.runner import RunResult
from mcabench.workers import Limits


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError(
            "--executor ray needs Ray: pip install -c constraints.txt -e '.[ray]'"
        ) from None
    return ray


def _execute_remote(task: RunTask, cached: frozenset[str]) -> RunResult | CachedRow:
    row = execute(task, cached=cached)
    if isinstance(row, RunResult):
        row.traceback = None
    return row


def run_on_ray(
    tasks: Sequence[RunTask],
    *,
    address: str | None = None,
    jobs: int | None = None,
    limits: Limits | None = None,
    out: str | Path | None = None,
    cached: dict[str, RunResult] | None = None,
    on_result: Callable[[int, RunResult], None] | None = None,
) -> list[RunResult]:
    """Run every task as a Ray task; rows in task order.

    Parameters
    ----------
    address
        Address of a running Ray cluster (``ray start --head`` prints it); None starts a
        local instance for this board.
    jobs
        CPUs of a local instance (None: all cores); ignored when joining a cluster.
    limits, out, cached, on_result
        As for :func:`mcabench.workers.run_isolated` (memory is Ray's to police).
    """
    ray = _import_ray()
    limits = limits or Limits()
    cached = cached or {}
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
            kwargs["num_cpus"] = jobs or os.cpu_count() or 1
        ray.init(**kwargs)
    remote = ray.remote(max_retries=0, num_cpus=1)(_execute_remote)
    keys = frozenset(cached)
    results: list[RunResult | None] = [None] * len(tasks)
    # Submit no more tasks than there are CPUs, so that a task's clock for the timeout
    # starts when it starts running, not when it joins Ray's queue.
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    pending = deque(enumerate(tasks))
    in_flight: dict[Any, tuple[int, float]] = {}

    def finish(i: int, row: RunResult) -> None:
        if out is not None and row.trajectory is not None:
            save_trajectory(out, row)
        row.trajectory = None
        results[i] = row
        if on_result:
            on_result(i, row)

    try:
        while pending or in_flight:
            while pending and len(in_flight) < slots:
                i, task = pending.popleft()
                in_flight[remote.remote(task, keys)] = (i, time.monotonic())
            done, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.2)
            for ref in done:
                i, _ = in_flight.pop(ref)
                try:
                    got = ray.get(ref)
                except Exception as exc:  # a crashed worker, out of memory
                    finish(i, failed_row(tasks[i], f"the Ray task failed: {type(exc).__name__}"))
                    continue
                finish(i, cached[got.key] if isinstance(got, CachedRow) else got)
            now = time.monotonic()
            for ref, (i, start) in list(in_flight.items()):
                if now - start > limits.timeout_s:
                    ray.cancel(ref, force=True)
                    del in_flight[ref]
                    finish(i, failed_row(tasks[i], f"timed out after {limits.timeout_s:g} s"))
    finally:
        if started_here:
            ray.shutdown()
    return [r for r in results if r is not None]
