"""The zygote: a clean interpreter that forks one algorithm process per request.

The trusted side starts it once (``python -m mcabench.sandbox.zygote FD``) with one end of
a socket pair, before it holds any scenario. It imports the heavy libraries every algorithm
process needs (numpy, scipy, python-control, the interface) and mcabench's own modules with
those of its built-in algorithms (never a plugin's), so that a fork costs milliseconds
instead of seconds and a row's process imports only what its own algorithm adds; it never
runs an algorithm itself. It is a child
subreaper: a process the algorithm starts and orphans (``setsid`` and double fork
included) is re-parented to it, where the trusted side finds and kills it.

Requests are JSON with two file descriptors attached (the algorithm's channel and its log
pipe; a board row's algorithm has a third, its step slot, :mod:`mcabench.sandbox.channel`):
``{"op": "spawn", ...}`` answers ``{"pid": N}``; ``{"op": "status", "pid": N}`` answers
``{"status": exit code or null}`` (negative: killed by that signal).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import os
import select
import signal
import socket
import sys

PRELOAD = (
    "numpy",
    "scipy.signal",
    "scipy.linalg",
    "control",
    "mcabench.types",
    "mcabench.vestibular",
    "mcabench.registry",
    "mcabench.sandbox.host",
    "mcabench.runner",
    "casadi",
    "osqp",
)
"""Modules imported once in the zygote (those not installed are skipped)."""

_PR_SET_CHILD_SUBREAPER = 36


def set_subreaper() -> bool:
    """Make this process the reaper of its orphaned descendants (Linux); False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0


def main(fd: int) -> None:
    """Serve spawn and status requests on socket ``fd`` until it closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    _import_builtin_algorithms()
    _warm_vestibular()
    set_subreaper()
    sock = socket.socket(fileno=fd)
    statuses: dict[int, int] = {}
    from mcabench.sandbox.host import serve

    # A child's end wakes the loop at once (through this pipe), so that it is reaped at
    # once: the trusted side waits for that at the end of every row.
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    while True:
        ready, _, _ = select.select([sock.fileno(), wake_r], [], [], 1.0)
        if wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 4096)
        _reap(statuses)
        if sock.fileno() not in ready:
            continue
        try:
            msg, fds, _, _ = socket.recv_fds(sock, 1 << 16, 3)
        except OSError:
            msg, fds = b"", []
        if not msg:
            _kill_descendants()  # the trusted side is gone: so is every algorithm process
            return
        request = json.loads(msg)
        if request["op"] == "status":
            _reap(statuses)
            sock.send(json.dumps({"status": statuses.get(request["pid"])}).encode())
            continue
        pid = os.fork()
        if pid == 0:
            sock.close()
            signal.set_wakeup_fd(-1)
            for f in (wake_r, wake_w):
                os.close(f)
            serve(fds[0], fds[1], request, fds[2] if len(fds) > 2 else None)  # never returns
        for f in fds:
            os.close(f)
        sock.send(json.dumps({"pid": pid}).encode())


def _import_builtin_algorithms() -> None:
    """Import the modules of the built-in algorithms (the built-in package's table, never an
    entry point): 50-150 ms less for each row's process of a built-in. One that fails to
    import is left to the row, which reports it."""
    from mcabench.registry import ALGORITHM_GROUP, ALGORITHMS_TABLE, builtin_table

    for target in builtin_table(ALGORITHM_GROUP, ALGORITHMS_TABLE).values():
        try:
            importlib.import_module(target.split(":")[0])
        except Exception:  # the row's own import says what went wrong
            pass


def _warm_vestibular() -> None:
    """Build the default vestibular models once here, so that every forked process finds
    them in its module cache instead of spending tens of ms on each at its reset."""
    from mcabench.channels import GROUPS
    from mcabench.constants import DEFAULT_DT
    from mcabench.vestibular import DEFAULT_PRESET, VestibularModel

    for group in GROUPS:
        VestibularModel(DEFAULT_PRESET, DEFAULT_DT, group)


def _kill_descendants() -> None:
    import psutil

    for _ in range(20):
        children = psutil.Process().children(recursive=True)
        if not children:
            return
        for child in children:
            try:
                child.kill()
            except psutil.Error:
                pass
        psutil.wait_procs(children, timeout=0.5)


def _reap(statuses: dict[int, int]) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        statuses[pid] = os.waitstatus_to_exitcode(status)
        if len(statuses) > 10_000:  # a long board: forget the oldest
            statuses.pop(next(iter(statuses)))


if __name__ == "__main__":
    main(int(sys.argv[1]))
