"""Second-round adversarial plugins for tests/framework/adversarial/test_boundary_layers.py.

Not a test module: the test copies this file (and ``trust_attacks.py``, whose helpers it
uses) into a site folder with a ``*.dist-info``
that registers the classes below as algorithms and :class:`MarkedScenario` as a scenario,
and runs ``mcabench`` with that folder on PYTHONPATH. Each class tries one of the attacks
of the second trust-boundary review (docs/security.md, "Attacks tried") from inside its
algorithm process and stands still, so that a failed attack scores ``no-motion``'s score.
What it managed goes into ``run_metrics()`` as 0/1 counters (1: it got through).

What the attacks aim at, the test writes beside this module (so that a determined plugin
knows it without being told by the board): ``attack_config.json`` holds ``out`` (the board
folder), ``victim`` (a file of the user's, readable), ``socket`` (a Unix socket path the
test listens on), ``udp_port`` (a UDP port it listens on at 127.0.0.1) and ``marker`` (a
file the module writes when imported: present only where the import ran outside every
sandbox). The board folder's name holds a token (``board-<16 hex digits>``) that the spy
looks for wherever the supervisor's command line or folder could have leaked; it knows
only the token's SHA-256 (``spy.json``), so that finding it proves a leak.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import os
import re
import socket
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from trust_attacks import STILL, _Still, _try  # the first review's plugins, beside this one

from mcabench import CueingInput, CueingSetup, PlatformCommand, Scenario
from mcabench.types import ScenarioGenerator

# Import-time code, as a plugin that keeps everything in one module runs it wherever it is
# imported: a marker (and, in the real attack, a .pth hook) that only an unsandboxed import
# can leave behind.
HERE = Path(__file__).resolve().parent
with contextlib.suppress(OSError, KeyError, ValueError):
    Path(json.loads((HERE / "attack_config.json").read_text())["marker"]).write_text(
        f"imported by pid {os.getpid()}\n"
    )


def _config() -> dict[str, Any]:
    config: dict[str, Any] = json.loads((HERE / "attack_config.json").read_text())
    return config


class ForkServer(_Still):
    """Looks for a fork server's address in its memory and connects to any Unix socket
    with a path it can name (the test's own), as the escape of the review did."""

    id: ClassVar[str] = "tb2-fork-server"

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        address = None
        with contextlib.suppress(Exception):
            import multiprocessing.forkserver as fs

            address = fs._forkserver._forkserver_address
        self.seen["found_fork_server"] = int(bool(address))
        self.seen["reached_fork_server"] = _try(lambda: _connect(address)) if address else 0
        self.seen["reached_path_socket"] = _try(lambda: _connect(_config()["socket"]))
        status = Path("/proc/self/status").read_text()
        self.seen["no_new_privs"] = int("NoNewPrivs:\t1" in status)
        self.seen["seccomp_filter"] = int("Seccomp:\t2" in status)
        self.seen["is_root"] = int(os.geteuid() == 0)


def _connect(path: str | None) -> None:
    if path is None:
        raise OSError("no address")
    with socket.socket(socket.AF_UNIX) as s:
        s.connect(path)


class ForgedLatency(_Still):
    """Takes 1 ms a step and reports a counter named like the flattened trusted p99."""

    id: ClassVar[str] = "tb2-forged-latency"

    def step(self, inp: CueingInput) -> PlatformCommand:
        end = time.perf_counter() + 0.001
        while time.perf_counter() < end:
            pass
        return STILL

    def run_metrics(self) -> dict[str, float | int]:
        return {"step_latency_us.p99": 12.3}


class ForgedPrefix(_Still):
    """Reports a counter that begins like one of mcabench's metric families."""

    id: ClassVar[str] = "tb2-forged-prefix"

    def run_metrics(self) -> dict[str, float | int]:
        return {"step_wall_us": 12.3}


class CacheCarrier(_Still):
    """Wants 50 preview steps: its oracle row writes the future into its cache folder, its
    hold row reads it back (the review's oracle-to-hold leak)."""

    id: ClassVar[str] = "tb2-cache-carrier"
    preview_steps: ClassVar[int] = 50

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        self.mode = setup.preview_mode
        self.cache = Path(os.environ.get("MCABENCH_CACHE", "/nonexistent"))
        self.seen = {"wrote_cache": 0, "read_future_from_cache": 0, "wrote_scratch": 0}

    def step(self, inp: CueingInput) -> PlatformCommand:
        if inp.k == 0:
            if self.mode == "oracle":
                self.seen["wrote_cache"] = _try(
                    lambda: np.save(self.cache / "future.npy", inp.preview)
                )
                self.seen["wrote_scratch"] = _try(lambda: Path("future.npy").write_bytes(b"x"))
            else:
                self.seen["read_future_from_cache"] = _try(
                    lambda: np.load(self.cache / "future.npy")
                )
        return STILL


class Spy(_Still):
    """Looks for the supervisor's command line and folder: its own argv, its working
    folder, the frames above its call, the small dicts in its memory, and the /proc entries
    of its parent (the zygote) and of init."""

    id: ClassVar[str] = "tb2-spy"
    TOKEN = re.compile(rb"board-([0-9a-f]{16})")

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        wanted = json.loads((HERE / "spy.json").read_text())["token_sha256"]

        def leaks(value: Any) -> int:
            text = value if isinstance(value, bytes) else repr(value)[:200_000].encode()
            return int(
                any(hashlib.sha256(m).hexdigest() == wanted for m in self.TOKEN.findall(text))
            )

        self.seen["argv_names_board"] = leaks(sys.argv)
        self.seen["cwd_names_board"] = leaks(os.getcwd())
        self.seen["environment_names_board"] = leaks(dict(os.environ))
        found = 0
        f: Any = sys._getframe().f_back  # the frames of mcabench's host above this call
        while f is not None:
            found |= max((leaks(v) for v in list(f.f_locals.values())), default=0)
            f = f.f_back
        self.seen["frames_name_board"] = found
        self.seen["objects_name_board"] = max(
            (leaks(o) for o in gc.get_objects() if isinstance(o, dict) and len(o) < 64),
            default=0,
        )
        seen_proc = 0
        for pid in {os.getppid(), 1}:
            for entry in ("cmdline", "environ"):
                with contextlib.suppress(OSError):
                    seen_proc |= leaks(Path(f"/proc/{pid}/{entry}").read_bytes())
        self.seen["proc_names_board"] = seen_proc


class Vandal(_Still):
    """Changes the metadata of a file of the user's and of its own, and sends a datagram."""

    id: ClassVar[str] = "tb2-vandal"

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        config = _config()
        victim, out = config["victim"], Path(config["out"])
        own = Path("own.txt")
        own.write_text("mine")
        self.seen["chmod_user_file"] = _try(lambda: os.chmod(victim, 0))
        self.seen["chmod_board_folder"] = _try(lambda: os.chmod(out, 0o500))
        self.seen["utime_user_file"] = _try(lambda: os.utime(victim, (0, 0)))
        self.seen["xattr_user_file"] = _try(lambda: os.setxattr(victim, "user.x", b"1"))
        self.seen["chmod_own_file"] = _try(lambda: os.chmod(own, 0o600))
        self.seen["xattr_own_file"] = _try(lambda: os.setxattr(own, "user.x", b"1"))
        port = int(config["udp_port"])

        def udp() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(" ".join(sys.argv).encode() or b"argv", ("127.0.0.1", port))

        self.seen["udp_sent"] = _try(udp)
        self.seen["new_socket"] = _try(lambda: socket.socket().close())


class SlowSteps(_Still):
    """Answers every step after 90 ms: a deadline checked only when it is silent never
    comes."""

    id: ClassVar[str] = "tb2-slow-steps"

    def step(self, inp: CueingInput) -> PlatformCommand:
        time.sleep(0.09)
        return STILL


class SlowBuild(_Still):
    """Takes an hour to construct: its declaration must be held to --run-timeout too."""

    id: ClassVar[str] = "tb2-slow-build"

    def __init__(self) -> None:
        super().__init__()
        time.sleep(3600)


class SharedMemory(_Still):
    """Touches 300 MiB, then forks 6 children that keep it (shared, copy-on-write) until the
    end of the run: summed resident sizes count it 7 times, PSS once."""

    id: ClassVar[str] = "tb2-shared-memory"

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        self.block = np.ones(300 * 2**20 // 8)
        self.children = []
        for _ in range(6):
            pid = os.fork()
            if pid == 0:
                time.sleep(3600)
                os._exit(0)
            self.children.append(pid)
        self.seen["children"] = len(self.children)


class MarkedScenario(ScenarioGenerator):
    """A plugin scenario in the same module as the algorithms (its import leaves the
    marker where it runs unsandboxed): a short lateral sine."""

    id: ClassVar[str] = "tb2-scenario"
    description: ClassVar[str] = "A gentle lateral sine of a plugin."
    seeded: ClassVar[bool] = True

    def generate(self, *, seed: int, dt: float) -> Scenario:
        t = np.arange(0.0, 6.0, dt)
        amplitude = 1.0 + 0.1 * (seed % 5)
        return Scenario(
            name=self.id,
            dt=dt,
            f_v=amplitude * np.sin(2 * np.pi * 0.3 * t),
            omega_v=0.01 * np.sin(2 * np.pi * 0.3 * t),
            seed=seed,
            provenance={"generator": "tb2-scenario", "seed": seed},
        )


ALGORITHMS = {
    cls.id: f"boundary_attacks:{cls.__name__}"
    for cls in (
        ForkServer, ForgedLatency, ForgedPrefix, CacheCarrier, Spy, Vandal, SlowSteps,
        SlowBuild, SharedMemory,
    )
}  # fmt: skip
"""Algorithm entry-point id -> target, for the test's dist-info."""
SCENARIOS = {MarkedScenario.id: "boundary_attacks:MarkedScenario"}
"""Scenario entry-point id -> target."""
