"""The plain-data channel between the trusted side and an algorithm process.

Every message is a frame: a 4-byte little-endian length, one type byte, then the payload.
Payloads are JSON (UTF-8) or packed float64 values; nothing is ever unpickled. The
trusted side checks every frame it receives: its type, its length, that numbers are finite
numbers and that JSON has the fields it should, and turns anything else into a
:class:`ProtocolError` that fails the row with its reason.

Frames, trusted side -> algorithm:

- ``R`` reset (JSON: the setup, see :func:`setup_document`), answered by ``K`` or ``E``;
- ``S`` step: ``k`` (int64), ``f_v``, ``omega_v``, the platform state ``y, v, a, phi,
  omega`` and the preview rows (float64), answered by ``C`` or ``E``;
- on a joint run (``R`` with ``"joint": true`` and one setup per pair), the pairs' ``S``
  frames of a step in the order of the setup's pairs, answered, once the last is in, by
  one ``C`` per pair in the same order (the algorithm's own timing on the first);
- ``F`` finish, answered by ``M`` (JSON: ``describe`` and ``run_metrics``) or ``E``.

A plugin scenario generator's process (:mod:`mcabench.sandbox.scenarios`) answers ``G``
(JSON: ``seed``, ``dt``, ``variation``: a seed for :meth:`generate_varied`'s generator, or
null) with ``V`` (JSON: :func:`scenario_document`).

Algorithm -> trusted side: ``D`` declaration (JSON, sent unasked once the algorithm is
built: id, version, preview_steps, sees_whole_run, describe), ``K`` ready, ``C`` command
(``a``, ``omega`` float64 and the algorithm's own timing of ``step()``, int64 ns), ``M``,
and ``E`` error (JSON: ``error``, ``traceback``).

The steps of a row that is not joint go through the step slot instead where the trusted
side created one (:mod:`mcabench.sandbox.channel`): its ``R`` carries ``"channel":
"shared-memory"``, and a process that takes the slot answers ``K`` with the payload
``shared-memory``. The ``S`` payloads and the commands then travel through shared memory
(the command checked by :func:`unpack_slot_command`) until the trusted side sends the
process back to the socket, before its next ``R`` or ``F``; an ``E`` frame and the end of
the process still come through the socket.
"""

from __future__ import annotations

import json
import math
import socket
import struct
from typing import Any

HEADER = struct.Struct("<IB")
STEP = struct.Struct("<q7d")
COMMAND = struct.Struct("<2dq")
MAX_JSON = 1 << 20
"""Largest JSON frame accepted from an algorithm (1 MiB): a declaration or its metrics."""
MAX_FRAME = 1 << 28
"""Largest frame either side sends (a whole run for an algorithm that sees it)."""


class ProtocolError(RuntimeError):
    """The algorithm process sent something that is not a valid frame, or closed the channel."""


class ChannelClosed(ProtocolError):
    """The other end closed the channel (the algorithm process ended)."""


def frame(kind: bytes, payload: bytes = b"") -> bytes:
    """One frame's bytes (to send several with one system call)."""
    return HEADER.pack(len(payload), kind[0]) + payload


def send(sock: socket.socket, kind: bytes, payload: bytes = b"") -> None:
    """Send one frame."""
    sock.sendall(frame(kind, payload))


class FrameReader:
    """Reads frames from a stream socket with as few system calls as it can (one ``recv``
    usually brings a whole frame). A socket with ``SO_RCVTIMEO`` set raises
    ``BlockingIOError`` out of :meth:`read` when nothing came in that time; the frame read
    so far is kept, so calling :meth:`read` again goes on where it stopped."""

    def __init__(self, sock: socket.socket, *, limit: int = MAX_FRAME) -> None:
        self.sock = sock
        self.limit = limit
        self.buf = bytearray()

    def read(self) -> tuple[bytes, bytes]:
        """The next frame: ``(type byte, payload)``."""
        buf = self.buf
        while True:
            if len(buf) >= HEADER.size:
                length, kind = HEADER.unpack_from(buf)
                if length > self.limit:
                    raise ProtocolError(f"sent a frame of {length} bytes (at most {self.limit})")
                end = HEADER.size + length
                if len(buf) >= end:
                    payload = bytes(buf[HEADER.size : end])
                    del buf[:end]
                    return bytes([kind]), payload
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ChannelClosed("the algorithm process closed the channel")
            buf += chunk


def set_receive_timeout(sock: socket.socket, seconds: float) -> None:
    """Make a blocking ``recv`` on ``sock`` give up after ``seconds`` (``BlockingIOError``):
    the kernel's timeout, one system call per ``recv``."""
    sock.settimeout(None)
    whole = int(seconds)
    sock.setsockopt(
        socket.SOL_SOCKET, socket.SO_RCVTIMEO,
        struct.pack("ll", whole, int((seconds - whole) * 1e6)),
    )  # fmt: skip


def send_json(sock: socket.socket, kind: bytes, doc: Any) -> None:
    """Send a JSON frame."""
    send(sock, kind, json.dumps(doc, allow_nan=False).encode())


def load_json(payload: bytes, what: str, *, limit: int = MAX_JSON) -> dict[str, Any]:
    """Decode a JSON object from the algorithm, size-capped (``limit`` bytes); ProtocolError
    otherwise."""
    if len(payload) > limit:
        raise ProtocolError(f"sent {what} of {len(payload)} bytes (at most {limit})")
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"sent {what} that is not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ProtocolError(f"sent {what} that is not a JSON object")
    return doc


def step_input_size(preview_steps: int, preview_mode: str) -> int:
    """Bytes of one group's ``S`` payload: the step, its preview rows (16 bytes each) and,
    on a row of preview ``driver``, the step's ``[steer, pedal]``."""
    return STEP.size + 16 * preview_steps + 16 * (preview_mode == "driver")


def pack_step(k: int, f_v: float, omega_v: float, state: tuple[float, ...], preview: Any) -> bytes:
    """The payload of an ``S`` frame (``preview``: a float64 array of shape (n, 2))."""
    return STEP.pack(k, f_v, omega_v, *state) + preview.tobytes()


def unpack_command(payload: bytes) -> tuple[float, float, int]:
    """``(a, omega, self-timed ns)`` of a ``C`` frame; ProtocolError when malformed."""
    if len(payload) != COMMAND.size:
        raise ProtocolError(f"sent a command of {len(payload)} bytes ({COMMAND.size} expected)")
    a, omega, self_ns = COMMAND.unpack(payload)
    for name, value in (("acceleration", a), ("tilt_rate", omega)):
        if not math.isfinite(value):
            raise ProtocolError(f"command.{name} is {value}")
    return a, omega, self_ns


def unpack_slot_command(raw: bytes, count: int, k: int) -> tuple[float, float, int] | None:
    """``(a, omega, self-timed ns)`` of a step slot's out-record (``raw``: the counter and
    the record, copied once from shared memory, :data:`~mcabench.sandbox.channel.OUT_RECORD`)
    answering message ``count``, step ``k``; None when it says an ``E`` frame waits on the
    socket; ProtocolError when it is malformed, answers another step or holds a number that
    is not finite (the same words as :func:`unpack_command`)."""
    got = unpack_slot_commands(raw, count, k, 1)
    return None if got is None else (*got[0][0], got[1])


def unpack_slot_commands(
    raw: bytes, count: int, k: int, n: int
) -> tuple[list[tuple[float, float]], int] | None:
    """The ``n`` groups' ``(a, omega)`` of a joint row's out-record and its self-timed ns
    (the record, then ``n - 1`` :data:`~mcabench.sandbox.channel.OUT_MORE`); None and
    ProtocolError as :func:`unpack_slot_command`."""
    from mcabench.sandbox.channel import COMMAND, OUT_MORE, OUT_RECORD, SEE_SOCKET

    size = OUT_RECORD.size + OUT_MORE.size * (n - 1)
    if len(raw) != size:
        raise ProtocolError(f"sent a command of {len(raw)} bytes ({size} expected)")
    got_count, kind, got_k, a, omega, self_ns = OUT_RECORD.unpack_from(raw)
    if kind == SEE_SOCKET and got_count == count:
        return None
    if kind != COMMAND:
        raise ProtocolError(f"sent a command record of kind {kind}")
    if got_count != count or got_k != k:
        raise ProtocolError(f"sent a command for step {got_k} (message {got_count}), not "
                            f"for step {k} (message {count})")  # fmt: skip
    commands = [(a, omega)]
    commands += OUT_MORE.iter_unpack(raw[OUT_RECORD.size :]) if n > 1 else []
    for a, omega in commands:
        for name, value in (("acceleration", a), ("tilt_rate", omega)):
            if not math.isfinite(value):
                raise ProtocolError(f"command.{name} is {value}")
    return commands, self_ns


MAX_SCENARIO_SAMPLES = 2_000_000
"""Longest scenario a plugin generator may send (about 6.7 hours at 12 ms)."""


def scenario_document(run: Any) -> dict[str, Any]:
    """A :class:`~mcabench.types.Scenario` as plain data: its name, dt, seed, provenance,
    ``signals`` and ``inputs`` (the driver's), each channel or input it carries as
    little-endian float64 bytes in hex (exact)."""
    return {
        "name": run.name,
        "dt": run.dt,
        "seed": run.seed,
        "provenance": json.loads(json.dumps(run.provenance, default=str)),
        "signals": {c: bytes(memoryview(_float64(v))).hex() for c, v in run.signals.items()},
        "inputs": {c: bytes(memoryview(_float64(v))).hex() for c, v in run.inputs.items()},
    }


def _float64(values: Any) -> Any:
    import numpy as np

    return np.ascontiguousarray(values, dtype="<f8")


def scenario_from_document(doc: Any) -> Any:
    """The Scenario of :func:`scenario_document`; ProtocolError naming the defect when
    ``doc`` is not one (this is how the trusted side reads a plugin generator's scenario)."""
    import numpy as np

    from mcabench.types import Scenario

    if not isinstance(doc, dict):
        raise ProtocolError("a scenario must be a JSON object")
    name, dt, seed = doc.get("name"), doc.get("dt"), doc.get("seed")
    if not isinstance(name, str) or not 0 < len(name) <= 200:
        raise ProtocolError("a scenario's name must be a string of 1-200 characters")
    if not isinstance(dt, float | int) or isinstance(dt, bool):
        raise ProtocolError("a scenario's dt must be a number")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise ProtocolError("a scenario's seed must be an int or null")
    provenance = doc.get("provenance")
    arrays: dict[str, dict[str, Any]] = {"signals": {}, "inputs": {}}
    for part, what in (("signals", "channels"), ("inputs", "driver inputs")):
        given = doc.get(part, {} if part == "inputs" else None)  # a document without inputs
        if not isinstance(given, dict) or len(given) > 64:
            raise ProtocolError(f"a scenario's {part} must be an object of {what}")
        for k, text in given.items():
            if not isinstance(text, str) or len(text) > 16 * MAX_SCENARIO_SAMPLES:
                raise ProtocolError(f"a scenario's {k} must be hex float64 bytes, at most "
                                    f"{MAX_SCENARIO_SAMPLES} samples")  # fmt: skip
            try:
                raw = bytes.fromhex(text)
            except ValueError:
                raise ProtocolError(f"a scenario's {k} is not hex") from None
            if len(raw) % 8:
                raise ProtocolError(f"a scenario's {k} is not a whole number of float64 values")
            arrays[part][k] = np.frombuffer(raw, dtype="<f8")
    try:
        return Scenario(
            name=name,
            dt=float(dt),
            seed=seed,
            provenance=provenance if isinstance(provenance, dict) else {},
            signals=arrays["signals"],
            inputs=arrays["inputs"],
        )
    except ValueError as exc:
        raise ProtocolError(str(exc)) from None
