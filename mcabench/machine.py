"""What a board was measured on: the machine, the source revision, the hypervisor's steal.

Latency figures mean nothing without the machine they came from, so every results.json
records :func:`machine_info`.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import psutil

CpuTimes = tuple[float, float]
"""``(steal, total)`` CPU time of the whole machine so far, s."""


@functools.cache
def git_sha() -> str | None:
    """Commit of the mcabench source tree, when it is a git checkout."""
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and sha else None


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo, else py-cpuinfo), or the platform's
    processor string."""
    try:  # py-cpuinfo reads the same line on Linux, after seconds of probing the CPU
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    try:
        import cpuinfo

        brand = str(cpuinfo.get_cpu_info().get("brand_raw") or "")
    except Exception:  # py-cpuinfo probes the CPU in ways that can fail on odd hosts
        brand = ""
    return brand or platform.processor() or ""


def cpu_times() -> CpuTimes | None:
    """``(steal, total)`` CPU time of the whole machine so far, s; None where the system
    reports no steal (not Linux).

    Steal is time a virtual machine's CPUs were ready to run but the hypervisor ran
    something else: on a shared host it stretches ``step()`` wall times without any process
    of this machine being busy, so a board records its share (:func:`machine_info`).
    """
    times = psutil.cpu_times()
    steal = getattr(times, "steal", None)
    if steal is None:
        return None
    # guest and guest_nice are already counted in user and nice.
    total = sum(v for k, v in times._asdict().items() if k not in ("guest", "guest_nice"))
    return float(steal), float(total)


def steal_share(since: CpuTimes | None, now: CpuTimes | None) -> float | None:
    """Share of the machine's CPU time the hypervisor took between two :func:`cpu_times`."""
    if since is None or now is None or now[1] <= since[1]:
        return None
    return round((now[0] - since[0]) / (now[1] - since[1]), 4)


def machine_info(since: CpuTimes | None = None) -> dict[str, Any]:
    """What the latency numbers were measured on; with ``since`` (:func:`cpu_times` at the
    start of the board) also ``steal_share``, the hypervisor's share of the CPU time since."""
    return {
        "system": platform.system(),
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        **({"steal_share": steal_share(since, cpu_times())} if since is not None else {}),
    }
