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
from typing import Any

import psutil


class ZygoteGone(RuntimeError):
    """The zygote process ended (it should live as long as this process)."""


class Zygote:
    """This process's zygote (:mod:`mcabench.sandbox.zygote`), started on first use."""

    def __init__(self) -> None:
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                   MKL_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")  # fmt: skip
        self.process = subprocess.Popen(
            [sys.executable, "-m", "mcabench.sandbox.zygote", str(child.fileno())],
            pass_fds=(child.fileno(),),
            stdin=subprocess.DEVNULL,
            env=env,
        )
        child.close()
        self.sock = parent
        self.owner = os.getpid()
        self.lock = threading.Lock()
        self.live: set[int] = set()

    def request(self, doc: dict[str, Any], fds: list[int] | None = None) -> dict[str, Any]:
        with self.lock:
            socket.send_fds(self.sock, [json.dumps(doc).encode()], fds or [])
            reply = self.sock.recv(1 << 16)
        if not reply:
            raise ZygoteGone("the zygote process ended")
        answer: dict[str, Any] = json.loads(reply)
        return answer

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        self.sock.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()


_zygote: Zygote | None = None
_zygote_lock = threading.Lock()


def zygote() -> Zygote:
    """This process's zygote (a forked child starts its own)."""
    global _zygote
    with _zygote_lock:
        if _zygote is None or _zygote.owner != os.getpid() or not _zygote.alive():
            _zygote = Zygote()
            atexit.register(_zygote.stop)
        return _zygote


def kill_tree(root: int, zyg: Zygote) -> None:
    """SIGKILL ``root``, its process group, its descendants and the zygote's orphans."""
    for _ in range(20):  # a fork bomb keeps adding: sweep until nothing is left
        victims: list[psutil.Process] = []
        try:
            victims.append(psutil.Process(root))
            victims += victims[0].children(recursive=True)
        except psutil.Error:
            pass
        try:
            for p in psutil.Process(zyg.process.pid).children(recursive=True):
                if p.pid not in zyg.live and all(p.pid != v.pid for v in victims):
                    victims.append(p)
        except psutil.Error:
            pass
        victims = [v for v in victims if _running(v)]
        with contextlib.suppress(OSError, psutil.Error):
            os.killpg(root, signal.SIGKILL)
        if not victims:
            return
        for v in victims:
            with contextlib.suppress(OSError, psutil.Error):
                v.kill()
        psutil.wait_procs(victims, timeout=0.5)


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
