"""The trusted side's own processes: the zygote handle, ending a process tree, the log drain.

Used by :mod:`mcabench.sandbox.client`; nothing here talks the channel's protocol.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import psutil


class ZygoteGone(RuntimeError):
    """The zygote process ended (it should live as long as this process)."""


class Zygote:
    """This process's zygote (:mod:`mcabench.sandbox.zygote`).

    Started as a fresh interpreter (seconds: it imports numpy, scipy and python-control),
    or, with ``fork=True``, as a fork of this process (milliseconds), which is safe only
    while this process holds no data an algorithm must not see: a board worker before its
    first row (:func:`fork_zygote`).
    """

    def __init__(self, *, fork: bool = False) -> None:
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.process: subprocess.Popen[bytes] | None = None
        if fork:
            pid = os.fork()
            if pid == 0:  # the zygote: keep only its socket and the standard streams
                try:
                    keep = child.fileno()
                    os.closerange(3, keep)
                    os.closerange(keep + 1, _max_fd())
                    from mcabench.sandbox.zygote import main

                    main(keep)
                finally:
                    os._exit(0)
            self.pid = pid
        else:
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                       MKL_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")  # fmt: skip
            self.process = subprocess.Popen(
                [sys.executable, "-m", "mcabench.sandbox.zygote", str(child.fileno())],
                pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL,
                env=env,
            )
            self.pid = self.process.pid
        child.close()
        self.sock = parent
        self.owner = os.getpid()
        self.lock = threading.Lock()
        self.live: set[int] = set()
        # Held from a spawn request until its pid is in ``live``, and while orphans are
        # looked for: a process being spawned is never mistaken for an orphan.
        self.live_lock = threading.Lock()

    def request(self, doc: dict[str, Any], fds: list[int] | None = None) -> dict[str, Any]:
        with self.lock:
            socket.send_fds(self.sock, [json.dumps(doc).encode()], fds or [])
            reply = self.sock.recv(1 << 16)
        if not reply:
            raise ZygoteGone("the zygote process ended")
        answer: dict[str, Any] = json.loads(reply)
        return answer

    def spawn(self, doc: dict[str, Any], fds: list[int]) -> dict[str, Any]:
        """A ``spawn`` request; the new process's pid is in :attr:`live` when it returns."""
        with self.live_lock:
            reply = self.request(doc, fds)
            if "pid" in reply:
                self.live.add(int(reply["pid"]))
        return reply

    def orphans(self) -> list[psutil.Process]:
        """Processes left by ended algorithm processes: the zygote's own children that are
        not a live algorithm process (a child subreaper, it inherits every orphan), with
        their descendants. A live algorithm's own children are not among them."""
        out: list[psutil.Process] = []
        with self.live_lock:
            try:
                children = psutil.Process(self.pid).children()
            except psutil.Error:
                return out
            for p in children:
                if p.pid in self.live:
                    continue
                out.append(p)
                with contextlib.suppress(psutil.Error):
                    out += p.children(recursive=True)
        return out

    def alive(self) -> bool:
        if self.process is not None:
            return self.process.poll() is None
        try:
            return os.waitpid(self.pid, os.WNOHANG)[0] == 0
        except ChildProcessError:
            return False

    def stop(self) -> None:
        self.sock.close()  # the zygote ends every algorithm process, then itself
        if self.process is not None:
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
            return
        deadline = time.monotonic() + 5
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        with contextlib.suppress(OSError):
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)


def _max_fd() -> int:
    try:
        return int(os.sysconf("SC_OPEN_MAX"))
    except (ValueError, OSError):
        return 1 << 16


_zygote: Zygote | None = None
_zygote_lock = threading.Lock()


def zygote(*, fork: bool = False) -> Zygote:
    """This process's zygote, started on first use (a forked child starts its own)."""
    global _zygote
    with _zygote_lock:
        if _zygote is None or _zygote.owner != os.getpid() or not _zygote.alive():
            _zygote = Zygote(fork=fork)
            atexit.register(_zygote.stop)
        return _zygote


def fork_zygote() -> None:
    """Start this process's zygote now as a fork of it: for a board worker before its first
    row, whose memory holds no scenario yet (a worker initializer)."""
    zygote(fork=True)


def kill_tree(root: int, zyg: Zygote) -> None:
    """SIGKILL ``root``, its process group, its descendants and the zygote's orphans."""
    for _ in range(20):  # a fork bomb keeps adding: sweep until nothing is left
        victims: list[psutil.Process] = []
        try:
            victims.append(psutil.Process(root))
            victims += victims[0].children(recursive=True)
        except psutil.Error:
            pass
        seen = {v.pid for v in victims}
        victims += [p for p in zyg.orphans() if p.pid not in seen]
        victims = [v for v in victims if _running(v)]
        with contextlib.suppress(OSError, psutil.Error):
            os.killpg(root, signal.SIGKILL)
        if not victims:
            return
        for v in victims:
            with contextlib.suppress(OSError, psutil.Error):
                v.kill()
        deadline = time.monotonic() + 0.5  # until each is gone or a zombie (dead)
        while any(_running(v) for v in victims) and time.monotonic() < deadline:
            time.sleep(0.002)


def _running(p: psutil.Process) -> bool:
    try:
        return p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


class LogDrain(threading.Thread):
    """Copies the algorithm's output into the row's log, up to ``cap`` bytes."""

    def __init__(self, read_fd: int, write_fd: int | None, cap: int) -> None:
        super().__init__(daemon=True)
        self.read_fd, self.write_fd, self.cap = read_fd, write_fd, cap
        self.written = self.dropped = 0

    def run(self) -> None:
        while True:
            try:
                chunk = os.read(self.read_fd, 1 << 16)
            except OSError:
                break
            if not chunk:
                break
            room = self.cap - self.written
            keep = chunk[: max(room, 0)]
            self.dropped += len(chunk) - len(keep)
            if keep and self.write_fd is not None:
                try:
                    os.write(self.write_fd, keep)
                except OSError:
                    pass
            self.written += len(keep)
        os.close(self.read_fd)
        if self.dropped and self.write_fd is not None:
            note = f"\n[mcabench: log capped at {self.cap} bytes; {self.dropped} more dropped]\n"
            with contextlib.suppress(OSError, psutil.Error):
                os.write(self.write_fd, note.encode())


def running_pid(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False
