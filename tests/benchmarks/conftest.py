"""Prints the p99 step times the latency suite records (pytest-benchmark shows min to max)."""

from __future__ import annotations

from typing import Any

import pytest


@pytest.hookimpl(trylast=True)  # after pytest-benchmark's own table
def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: Any) -> None:
    session = getattr(config, "_benchmarksession", None)
    rows = [
        (b.name, b.extra_info["p99_us"])
        for b in (session.benchmarks if session is not None else [])
        if "p99_us" in b.extra_info
    ]
    if not rows:
        return
    terminalreporter.write_sep("-", "step time p99 over the rounds (us)")
    for name, p99 in rows:
        terminalreporter.write_line(f"{name:<44}{p99:>14.3f}")
