"""Isolated worker processes for board rows: one misbehaving algorithm costs only its row.

Each row runs in a worker process supervised by the board. An exception, a hang (past the
run timeout), a crash of the interpreter or of a C extension, or memory growth past the
limit marks that row ``failed`` with the reason and the step it was at; the worker is
replaced and the rest of the board goes on. Workers are reused between rows (a fresh
process per row would cost more than most rows), forked from a server that has already
imported mcabench, numpy and scipy.

A worker writes its row's trajectory itself and sends back the row without it; whatever
the row prints, and its traceback, goes to ``logs/<row>.log`` next to results.json.
"""

from __future__ import annotations

import faulthandler
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcabench.board import CachedRow, RunTask, execute, failed_row, row_filename
from mcabench.results import save_trajectory
from mcabench.runner import RunResult

POLL_S = 0.5
"""How often the supervisor looks at busy workers (timeout, memory, death), s."""


@dataclass(frozen=True)
class Limits:
    """Per-row limits of an isolated run.

    Attributes
    ----------
    timeout_s : float
        Wall time one row may take, from its start in the worker to its result, s.
    memory_mb : float
        Resident memory a worker may use while running a row, MiB.
    """

    timeout_s: float = 300.0
    memory_mb: float = 4096.0


def _rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MiB (Linux /proc), or None where unavailable."""
    try:
        with open(f"/proc/{pid}/statm") as fh:
            pages = int(fh.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _where(step: int) -> str:
    if step == -2:
        return "while setting up (constructing the algorithm or the scenario)"
    if step == -1:
        return "in reset()"
    return f"at step {step}"


class _Redirect:
    """Point this process's stdout and stderr (the file descriptors, so C code too) at a file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> _Redirect:
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = (os.dup(1), os.dup(2))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(self._fd, 1)
        os.dup2(self._fd, 2)
        return self

    def __exit__(self, *exc: object) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        for fd in (*self._saved, self._fd):
            os.close(fd)


def _worker_main(
    conn: multiprocessing.connection.Connection,
    progress: Any,
    out: str | None,
    cached: frozenset[str],
) -> None:
    # Ctrl-C reaches the whole process group: the supervisor decides, not each worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.enable()  # a segfault prints the Python stack into the row's log
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        index, task = msg
        progress.value = -2
        log = Path(out) / "logs" / f"{row_filename(task)}.log" if out else None
        if log is not None:
            log.parent.mkdir(parents=True, exist_ok=True)
            with _Redirect(log):
                row = execute(task, progress=progress, cached=cached)
                if isinstance(row, RunResult) and row.traceback:
                    print(row.traceback, file=sys.stderr)
            if log.stat().st_size == 0:
                log.unlink()
            elif isinstance(row, RunResult) and out is not None:
                row.log = str(log.relative_to(out))
        else:
            row = execute(task, progress=progress, cached=cached)
        if isinstance(row, RunResult):
            if row.trajectory is not None and out is not None:
                try:
                    save_trajectory(Path(out), row)
                except OSError as exc:
                    row.status, row.error = "failed", f"could not save the trajectory: {exc}"
            row.trajectory = None  # written by the worker; not worth pickling back
            row.traceback = None  # in the log
        conn.send((index, row))


class _Worker:
    def __init__(self, ctx: Any, out: str | None, cached: frozenset[str]) -> None:
        self.progress = ctx.RawValue("q", -2)
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main, args=(child, self.progress, out, cached), daemon=True
        )
        self.process.start()
        child.close()
        self.index: int | None = None
        self.task: RunTask | None = None
        self.started = 0.0

    def assign(self, index: int, task: RunTask) -> None:
        self.index, self.task, self.started = index, task, time.monotonic()
        self.progress.value = -2
        self.conn.send((index, task))

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout=5)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.process.join(timeout=2)
        self.kill()


# One compute thread per worker: rows run side by side, one per core, and an idle BLAS
# thread pool that spins between calls would steal the other workers' cores mid-step.
SINGLE_THREAD_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def _context() -> Any:
    # Read by the libraries as the worker server imports them; this process has loaded
    # its own copies already, so setting them here changes nothing else.
    for name, value in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(name, value)
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["mcabench.workers", "numpy", "scipy.signal"])
        return ctx
    return multiprocessing.get_context("spawn")


def _death_reason(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"the worker process crashed ({name})"
    return f"the worker process exited with status {exitcode}"


def run_isolated(
    tasks: Sequence[RunTask],
    *,
    jobs: int = 1,
    limits: Limits | None = None,
    out: str | Path | None = None,
    cached: dict[str, RunResult] | None = None,
    on_result: Callable[[int, RunResult], None] | None = None,
) -> list[RunResult]:
    """Run every task in ``jobs`` supervised worker processes; rows in task order.

    Parameters
    ----------
    tasks
        The board's rows.
    jobs
        Number of worker processes.
    limits
        Per-row timeout and memory limit.
    out
        Board folder: trajectories and logs are written under it (None: nothing written).
    cached
        Finished rows by key: a task whose key is here is not run again (resume).
    on_result
        Called with ``(task index, row)`` as each row finishes, in completion order.
    """
    limits = limits or Limits()
    cached = cached or {}
    out_s = str(out) if out is not None else None
    keys = frozenset(cached)
    results: list[RunResult | None] = [None] * len(tasks)
    pending = deque(enumerate(tasks))
    ctx = _context()
    workers: list[_Worker] = []

    def finish(index: int, got: RunResult | CachedRow) -> None:
        row = cached[got.key] if isinstance(got, CachedRow) else got
        results[index] = row
        if on_result is not None:
            on_result(index, row)

    try:
        workers = [_Worker(ctx, out_s, keys) for _ in range(max(1, min(jobs, len(tasks))))]
        while pending or any(w.index is not None for w in workers):
            for w in workers:
                if w.index is None and pending:
                    w.assign(*pending.popleft())
            busy = [w for w in workers if w.index is not None]
            multiprocessing.connection.wait(
                [w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=POLL_S
            )
            for i, w in enumerate(workers):
                if w.index is None or w.task is None:
                    continue
                index, task = w.index, w.task
                failure = None
                if w.conn.poll():
                    try:
                        got, row = w.conn.recv()
                    except (EOFError, OSError):  # it died: its pipe closed
                        w.process.join(timeout=5)
                        failure = _death_reason(w.process.exitcode)
                    else:
                        w.index = w.task = None
                        finish(got, row)
                        continue
                elapsed = time.monotonic() - w.started
                rss = _rss_mb(w.process.pid) if w.process.pid else None
                if failure is None and not w.process.is_alive():
                    w.process.join(timeout=1)
                    failure = _death_reason(w.process.exitcode)
                elif failure is None and elapsed > limits.timeout_s:
                    failure = f"timed out after {limits.timeout_s:g} s"
                elif failure is None and rss is not None and rss > limits.memory_mb:
                    failure = f"used {rss:.0f} MiB, more than the {limits.memory_mb:g} MiB limit"
                if failure is None:
                    continue
                where = _where(int(w.progress.value))
                w.kill()
                log = Path(out_s) / "logs" / f"{row_filename(task)}.log" if out_s else None
                row = failed_row(task, f"{failure} {where}")
                if log is not None and out_s is not None and log.exists() and log.stat().st_size:
                    row.log = str(log.relative_to(out_s))
                workers[i] = _Worker(ctx, out_s, keys)
                finish(index, row)
    finally:
        for w in workers:
            w.stop()
    return [r for r in results if r is not None]
