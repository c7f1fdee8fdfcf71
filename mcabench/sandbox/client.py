"""The trusted side of the channel: start an algorithm process, step it, time it, end it.

:class:`AlgorithmProcess` is what the runner talks to instead of an algorithm object. It
measures every step with clocks the algorithm cannot reach: the wall time from sending the
input to receiving the command (this process's ``perf_counter_ns``), and the CPU time of
the algorithm process's main thread as the kernel counts it
(``/proc/<pid>/task/<pid>/schedstat``). The algorithm's own timing of ``step()`` comes
back in every command too, kept only as a labelled secondary figure.

Containment: the process runs in its own session; at the end it is killed together with
every process it started (found through the zygote, which reaps orphans); the summed
resident memory of all of them is held to a limit; its output reaches the row's log
through a pipe, capped in size.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import select
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from mcabench.cache import user_cache_dir
from mcabench.sandbox import protocol
from mcabench.sandbox.processes import (
    LogDrain,
    ZygoteGone,
    clean_environment,
    descendants,
    kill_tree,
    memory_bytes,
    running_pid,
    zygote,
)

POLL_S = 0.1
"""How often a wait for the algorithm looks at its memory, its life and the clock, s."""
MEMORY_CHECK_S = 0.5
"""How often memory is checked while the algorithm answers promptly, s."""


class SandboxError(RuntimeError):
    """The algorithm process failed: it raised, sent bad data, died, hung or grew too big.

    ``step`` is the step it failed at (-1: in reset(), -2: while being built)."""

    def __init__(self, message: str, step: int = -2, traceback: str | None = None) -> None:
        super().__init__(message)
        self.step = step
        self.traceback = traceback


@dataclass(frozen=True)
class HostLimits:
    """What an algorithm process may use: wall time from its start to the end of its row,
    memory (with its children), log bytes."""

    timeout_s: float = 600.0
    memory_mb: float = 4096.0
    log_bytes: int = 1 << 20


@dataclass(frozen=True)
class Declaration:
    """What an algorithm says of itself, as plain data (the supervisor imports no plugin)."""

    id: str
    version: str
    preview_steps: int
    sees_whole_run: bool
    describe: dict[str, Any]
    landlock_abi: int | None
    description: str = ""
    axis_pairs: tuple[str, ...] = ("lateral",)
    cues_jointly: bool = False
    parameters: tuple[dict[str, Any], ...] = ()
    """Its parameters' schema (:func:`mcabench.parameters.parameter_schema`)."""
    params: dict[str, Any] = field(default_factory=dict)
    """The parameters it was built with, beyond its defaults (a variant's)."""
    offline: dict[str, str] = field(default_factory=dict)
    """Its offline steps (``tune``, ``train``) with their one-line summaries."""
    sandbox: dict[str, Any] = field(default_factory=dict)
    """The layers its process runs under (:func:`missing_layers` says which are absent)."""

    @classmethod
    def from_json(cls, doc: dict[str, Any], requested: str) -> Declaration:
        """Checked declaration; ProtocolError when a field has the wrong type."""
        n = doc.get("preview_steps")
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise protocol.ProtocolError(f"preview_steps must be an int >= 0, got {n!r}")
        if n > 100_000:
            raise protocol.ProtocolError(f"preview_steps {n} is more than 100000")
        for name in ("id", "version"):
            if not isinstance(doc.get(name), str):
                raise protocol.ProtocolError(f"{name} must be a string")
        if doc["id"] != requested:
            raise protocol.ProtocolError(f"declares id {doc['id']!r}, registered as {requested!r}")
        if not isinstance(doc.get("describe"), dict):
            raise protocol.ProtocolError("describe() must return a dict")
        if doc.get("sees_whole_run") is True and n:
            raise protocol.ProtocolError("sees the whole run: it needs no preview steps")
        abi = doc.get("landlock_abi")
        pairs = doc.get("axis_pairs", ["lateral"])
        if (
            not isinstance(pairs, list)
            or not pairs
            or not all(p in ("lateral", "longitudinal") for p in pairs)
        ):
            raise protocol.ProtocolError(
                f"axis_pairs must name 'lateral' and/or 'longitudinal', got {pairs!r}"
            )
        return cls(
            id=doc["id"],
            version=doc["version"],
            preview_steps=n,
            sees_whole_run=doc.get("sees_whole_run") is True,
            describe=doc["describe"],
            landlock_abi=abi if isinstance(abi, int) else None,
            description=str(doc.get("description") or "")[:500],
            axis_pairs=tuple(dict.fromkeys(pairs)),
            cues_jointly=doc.get("cues_jointly") is True,
            sandbox=_layers(doc.get("sandbox")),
            **_settings(doc),
        )


def _layers(doc: Any) -> dict[str, Any]:
    """The sandbox record of a declaration, as plain data of known keys (the algorithm's
    process writes it before the algorithm's code runs, so it is mcabench's own)."""
    if not isinstance(doc, dict):
        return {}
    landlock = doc.get("landlock")
    return {
        "uid": doc["uid"] if isinstance(doc.get("uid"), int) else None,
        "landlock": {str(k): v for k, v in landlock.items() if isinstance(v, bool | int)}
        if isinstance(landlock, dict)
        else None,
        "seccomp": doc.get("seccomp") is True,
        "no_new_privs": doc.get("no_new_privs") is True,
    }


def missing_layers(layers: dict[str, Any]) -> list[str]:
    """The layers of docs/security.md a process ran without, in words (empty: all of them).
    An unprivileged user is a layer only where the board runs as root."""
    missing = []
    landlock = layers.get("landlock")
    if not landlock:
        missing.append("Landlock")
    else:
        for key, what in (("pathname_unix_sockets", "Landlock's Unix socket right"),
                          ("tcp", "Landlock's TCP rights"), ("udp", "Landlock's UDP rights"),
                          ("abstract_unix_sockets", "Landlock's abstract socket scope"),
                          ("signals", "Landlock's signal scope")):  # fmt: skip
            if not landlock.get(key):
                missing.append(what)
    if not layers.get("seccomp"):
        missing.append("the seccomp filter")
    if not layers.get("no_new_privs"):
        missing.append("no new privileges")
    if os.geteuid() == 0 and layers.get("uid") in (None, 0):
        missing.append("an unprivileged user")
    return missing


def algorithm_import_path(algorithm_id: str) -> list[str]:
    """The import path an algorithm's process gets: this process's, without the folder
    the board was started from (boards and scenario files are usually there, and its name
    is the supervisor's), unless the algorithm's own module lies there."""
    started_in = os.path.realpath(os.getcwd())
    keep_start = False
    from mcabench.registry import RegistryError, algorithm_entries

    try:
        target = algorithm_entries()[algorithm_id].target
        spec = importlib.util.find_spec(target.split(":")[0].split(".")[0])
        origin = spec.origin if spec is not None else None
        keep_start = bool(origin) and os.path.realpath(os.path.dirname(str(origin))) == started_in
    except (KeyError, RegistryError, ImportError, ValueError):
        pass
    return [p for p in sys.path if keep_start or (p and os.path.realpath(p) != started_in)]


def _settings(doc: dict[str, Any]) -> dict[str, Any]:
    """The parameters, the variant's values and the offline steps of a declaration,
    checked as plain data; ProtocolError when one has the wrong shape."""
    schema, params, offline = (doc.get(k) for k in ("parameters", "params", "offline"))
    if not isinstance(schema, list | type(None)) or not all(
        isinstance(p, dict) and isinstance(p.get("name"), str) and isinstance(p.get("type"), str)
        for p in schema or []
    ):
        raise protocol.ProtocolError("parameters must be a list of {name, type, ...}")
    if not isinstance(params, dict | type(None)):
        raise protocol.ProtocolError("params must be a dict")
    if not isinstance(offline, list | type(None)) or not all(
        isinstance(c, dict) and isinstance(c.get("step"), str) for c in offline or []
    ):
        raise protocol.ProtocolError("offline must be a list of {step, summary}")
    return {
        "parameters": tuple(schema or ()),
        "params": dict(params or {}),
        "offline": {c["step"]: str(c.get("summary") or "")[:300] for c in offline or []},
    }


def algorithm_cache_dir(algorithm_id: str) -> Path:
    """The one folder an algorithm may keep files in between runs, ``<cache>/algorithms/<id>``:
    its board rows get it as ``$MCABENCH_CACHE`` (the only place they may write besides
    their working folder), and so do its offline commands (``mcabench tune ID``)."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in algorithm_id)
    return user_cache_dir() / "algorithms" / (safe or "_")


class AlgorithmProcess:
    """One algorithm in its own process, for one row (or only for its declaration).

    ``log_fd``: where its stdout and stderr go (capped at ``limits.log_bytes``; None:
    discarded).
    """

    def __init__(self, algorithm_id: str, *, limits: HostLimits | None = None,
                 log_fd: int | None = None,
                 params: Mapping[str, Any] | None = None) -> None:  # fmt: skip
        self.limits = limits or HostLimits()
        self.algorithm_id = algorithm_id
        self.params = dict(params or {})
        self._zyg = zygote()
        self.workdir = tempfile.mkdtemp(prefix="mcabench-algorithm-")
        cache = algorithm_cache_dir(algorithm_id)
        cache.mkdir(parents=True, exist_ok=True)
        self.sock, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        read_fd, write_fd = os.pipe()
        try:
            reply = self._zyg.spawn(
                {"op": "spawn", "algorithm": algorithm_id, "workdir": self.workdir,
                 "cache": str(cache), "sys_path": algorithm_import_path(algorithm_id),
                 "env": clean_environment(), "params": self.params},
                [child.fileno(), write_fd],
            )  # fmt: skip
        except (ZygoteGone, OSError) as exc:
            os.close(read_fd)
            self.sock.close()
            shutil.rmtree(self.workdir, ignore_errors=True)
            raise SandboxError(f"could not start the algorithm's process: {exc}") from None
        finally:
            child.close()
            os.close(write_fd)
        self.pid = int(reply["pid"])
        # The row's time runs from here: the zygote is up, the algorithm is being built.
        self._deadline = time.monotonic() + self.limits.timeout_s
        self._drain = LogDrain(read_fd, log_fd, self.limits.log_bytes)
        self._drain.start()
        protocol.set_receive_timeout(self.sock, POLL_S)
        self._reader = protocol.FrameReader(self.sock)
        self._poll = select.poll()
        self._poll.register(self.sock.fileno(), select.POLLIN)
        self._last_memory_check = time.monotonic()
        self._memory_interval = MEMORY_CHECK_S
        self._closed = False
        self._sched_fd: int | None = None
        try:
            self._sched_fd = os.open(f"/proc/{self.pid}/task/{self.pid}/schedstat", os.O_RDONLY)
        except OSError:
            pass  # not Linux: CPU time is then not measured
        kind, payload = self._recv(step=-2)
        if kind != b"D":
            raise SandboxError(f"sent a {kind!r} frame instead of its declaration")
        try:
            self.declaration = Declaration.from_json(
                protocol.load_json(payload, "its declaration"), algorithm_id
            )
        except protocol.ProtocolError as exc:
            self.close()
            raise SandboxError(str(exc)) from None

    # -- waiting with checks ------------------------------------------------------------

    def _recv(self, step: int) -> tuple[bytes, bytes]:
        """The next frame; SandboxError on an ``E`` frame, death, timeout or memory."""
        deadline = self._deadline
        gone = False
        while True:
            try:
                kind, payload = self._reader.read()
            except BlockingIOError:  # nothing for POLL_S: look at the process
                if self._check(step, deadline):
                    # It may have sent its error and exited after this read timed out: read
                    # once more before calling it dead without a word.
                    if gone:
                        raise self._failure(step, None) from None
                    gone = True
                continue
            except protocol.ChannelClosed:
                raise self._failure(step, None) from None
            except protocol.ProtocolError as exc:
                raise self._failure(step, str(exc)) from None
            except OSError as exc:
                raise self._failure(step, f"the channel broke ({exc})") from None
            if kind == b"E":
                doc = protocol.load_json(payload, "an error")
                tb = doc.get("traceback") if isinstance(doc.get("traceback"), str) else None
                raise SandboxError(str(doc.get("error", "failed"))[:2000], step, tb)
            return kind, payload

    def _check_memory_now_and_then(self, step: int) -> None:
        """The checks of a process that keeps answering, after a command's arrival is timed
        (so that they never count in a step's latency): the row's wall-clock deadline every
        step, however the algorithm paces its answers, and its memory now and then (every
        MEMORY_CHECK_S, or less often where a check costs more, so that counting a tree of
        many processes takes at most ~5% of the row)."""
        now = time.monotonic()
        if now > self._deadline:
            self.close()
            raise SandboxError(f"timed out after {self.limits.timeout_s:g} s{where(step)}", step)
        if now - self._last_memory_check > self._memory_interval:
            self._check_memory(step)
            took = time.monotonic() - now
            self._last_memory_check = now + took
            self._memory_interval = max(MEMORY_CHECK_S, 20 * took)

    def _check(self, step: int, deadline: float) -> bool:
        """Memory and time limits (SandboxError past one); True when the process is gone."""
        self._check_memory(step)
        if time.monotonic() > deadline:
            self.close()
            raise SandboxError(f"timed out after {self.limits.timeout_s:g} s{where(step)}", step)
        return not running_pid(self.pid)

    def tree_memory_mb(self) -> float:
        """Memory of the algorithm process and every process it started (the zygote's
        orphans included), each page counted once (:func:`memory_bytes`), MiB."""
        pids = {self.pid, *descendants(self.pid), *self._zyg.orphans()}
        return sum(memory_bytes(p) for p in pids) / 2**20

    def _check_memory(self, step: int) -> None:
        used = self.tree_memory_mb()
        if used > self.limits.memory_mb:
            self.close()
            raise SandboxError(
                f"used {used:.0f} MiB (with the processes it started), more than the "
                f"{self.limits.memory_mb:g} MiB limit{where(step)}", step,
            )  # fmt: skip

    def _failure(self, step: int, reason: str | None) -> SandboxError:
        """Why the process is gone (its exit status from the zygote), and end it."""
        status = None
        for _ in range(20):
            try:
                status = self._zyg.request({"op": "status", "pid": self.pid}).get("status")
            except (ZygoteGone, OSError):
                break
            if status is not None:
                break
            time.sleep(0.05)
        self.close()
        if reason is None:
            reason = death_reason(status)
        return SandboxError(reason + where(step), step)

    # -- the calls ----------------------------------------------------------------------

    def reset(self, setup: dict[str, Any]) -> None:
        """Send the setup (:func:`setup_document`) and wait for ``reset()`` to finish."""
        protocol.send_json(self.sock, b"R", setup)
        kind, _ = self._recv(step=-1)
        if kind != b"K":
            raise SandboxError(f"answered reset with a {kind!r} frame", -1)

    def cpu_ns(self) -> int:
        """CPU time of the algorithm's main thread so far (kernel schedstat), ns; -1 unknown."""
        if self._sched_fd is None:
            return -1
        try:
            return int(os.pread(self._sched_fd, 64, 0).split()[0])
        except (OSError, ValueError, IndexError):
            return -1

    def _nothing_pending(self, step: int) -> None:
        """Fail the row when the algorithm sent something it was not asked for: an answer
        written ahead of its question would hide how long the step takes."""
        pending = bool(self._reader.buf)
        if not pending:
            # poll() with no wait is one system call and no exception when nothing is there
            # (the usual case, every step); only a readable channel is peeked at, to tell
            # data from a closed end.
            if not self._poll.poll(0):
                return
            try:
                pending = bool(self.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT))
            except BlockingIOError:
                return
            except OSError:
                return  # a closed channel shows on the next read, with its reason
        if pending:
            self.close()
            raise SandboxError(f"sent data before it was asked for it{where(step)}", step)

    def step(self, payload: bytes, k: int) -> tuple[float, float, int, int]:
        """One step: ``(a, omega, wall ns, self-timed ns)``."""
        t0 = self.send_step(payload, k)
        a, omega, t1, self_ns = self.receive_command(k)
        return a, omega, t1 - t0, self_ns

    def send_step(self, payload: bytes, k: int) -> int:
        """Send step ``k``'s input (an ``S`` payload) without waiting for the command;
        returns when it was sent (``perf_counter_ns``). :meth:`receive_command` reads the
        answer: in between, the processes of a combined run's other pairs can be sent
        theirs, so that they all step side by side."""
        self._nothing_pending(k)
        t0 = time.perf_counter_ns()
        protocol.send(self.sock, b"S", payload)
        return t0

    def receive_command(self, k: int) -> tuple[float, float, int, int]:
        """The command of step ``k``, sent with :meth:`send_step`: ``(a, omega, the time
        it arrived (perf_counter_ns), self-timed ns)``."""
        kind, reply = self._recv(step=k)
        t1 = time.perf_counter_ns()
        self._check_memory_now_and_then(k)
        if kind != b"C":
            raise SandboxError(f"answered step {k} with a {kind!r} frame", k)
        try:
            a, omega, self_ns = protocol.unpack_command(reply)
        except protocol.ProtocolError as exc:
            raise SandboxError(f"step {k}: {exc}", k) from None
        return a, omega, t1, self_ns

    def finish(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(describe, run_metrics)`` after the run, as checked plain data."""
        self._nothing_pending(-3)
        protocol.send(self.sock, b"F")
        kind, payload = self._recv(step=-3)
        if kind != b"M":
            raise SandboxError(f"answered finish with a {kind!r} frame", -3)
        doc = protocol.load_json(payload, "its metrics")
        config, counters = doc.get("describe"), doc.get("run_metrics")
        if not isinstance(config, dict):
            raise SandboxError(f"{self.algorithm_id}.describe() must return a dict", -3)
        if not isinstance(counters, dict):
            raise SandboxError(f"{self.algorithm_id}.run_metrics() must return a dict", -3)
        return config, counters

    def close(self) -> None:
        """Kill the process and all it started; remove its folder. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        kill_tree(self.pid, self._zyg)
        self._zyg.live.discard(self.pid)
        with contextlib.suppress(OSError, psutil.Error):
            self.sock.close()
        if self._sched_fd is not None:
            with contextlib.suppress(OSError, psutil.Error):
                os.close(self._sched_fd)
        self._drain.join(timeout=5)
        shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> AlgorithmProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def where(step: int) -> str:
    """Where an algorithm process was when it failed, as the end of a sentence."""
    if step == -2:
        return " while it was being built"
    if step == -1:
        return " in reset()"
    if step == -3:
        return " after the run (describe(), run_metrics())"
    return f" at step {step}"


def death_reason(status: int | None) -> str:
    """Why an algorithm process ended, from its exit code."""
    if status is not None and status < 0:
        try:
            name = signal.Signals(-status).name
        except ValueError:
            name = f"signal {-status}"
        return f"the algorithm process crashed ({name})"
    if status is None:
        return "the algorithm process ended"
    return f"the algorithm process exited with status {status}"


def declare(
    algorithm_id: str, *, limits: HostLimits | None = None, params: Mapping[str, Any] | None = None
) -> Declaration:
    """An algorithm's declaration, read from a process of its own (then ended), built with
    ``params`` (a variant's) where given."""
    with AlgorithmProcess(algorithm_id, limits=limits, params=params) as proc:
        return proc.declaration


def declare_all(
    algorithm_ids: Sequence[str], *, limits: HostLimits | None = None
) -> dict[str, Declaration | SandboxError]:
    """Declarations of several algorithms, read side by side (one process each): a
    :class:`SandboxError` in place of each one that could not be built or declared. An id
    may carry a variant's parameters (``ID[name=json,...]``,
    :func:`mcabench.parameters.build_text`)."""
    from concurrent.futures import ThreadPoolExecutor

    from mcabench.parameters import parse_build

    def one(alg: str) -> Declaration | SandboxError:
        try:
            algorithm_id, params = parse_build(alg)
            return declare(algorithm_id, limits=limits, params=params)
        except ValueError as exc:
            return SandboxError(str(exc))
        except SandboxError as exc:
            return exc

    unique = list(dict.fromkeys(algorithm_ids))
    with ThreadPoolExecutor(max_workers=max(1, min(len(unique), os.cpu_count() or 1))) as pool:
        return dict(zip(unique, pool.map(one, unique), strict=True))


def setup_document(
    *,
    dt: float,
    workspace: dict[str, Any],
    vestibular: str,
    g: float,
    preview_steps: int,
    preview_mode: str,
    seed: int,
    n_steps: int,
    run: Any = None,
    axis_pair: str = "lateral",
) -> dict[str, Any]:
    """The ``R`` frame: a :class:`CueingSetup` as plain data (``workspace``: the pair's
    per-axis limits; ``run``: a Scenario, only for an algorithm that sees the whole run)."""
    doc: dict[str, Any] = {
        "dt": dt, "workspace": workspace, "vestibular": vestibular, "g": g,
        "preview_steps": preview_steps, "preview_mode": preview_mode, "seed": seed,
        "n_steps": n_steps, "run": None, "axis_pair": axis_pair,
    }  # fmt: skip
    if run is not None:
        signals = {"f_v": run.f_v, "omega_v": run.omega_v, "f_x": run.f_x, "omega_y": run.omega_y}
        doc["run"] = {
            "name": run.name,
            "seed": run.seed,
            "provenance": json.loads(json.dumps(run.provenance, default=str)),
            **{
                k: np.asarray(v, dtype="<f8").tobytes().hex()
                for k, v in signals.items()
                if v is not None
            },
        }
    return doc


def joint_setup_document(
    pairs: dict[str, dict[str, Any]], workspace: dict[str, Any]
) -> dict[str, Any]:
    """The ``R`` frame of a joint run: each pair's :func:`setup_document` (canonical order,
    the order its ``S`` frames come in) and the whole workspace
    (:class:`~mcabench.types.JointSetup`)."""
    return {"joint": True, "pairs": pairs, "workspace": workspace}


__all__ = [
    "AlgorithmProcess",
    "Declaration",
    "HostLimits",
    "SandboxError",
    "death_reason",
    "declare",
    "declare_all",
    "joint_setup_document",
    "setup_document",
]
