"""Writing a board: results.json (schema 1), leaderboard.md, trajectories; all atomic.

A file is written to a temporary name in the same folder and renamed over the target, so a
crash or a signal never leaves a half-written file behind.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import mcabench
from mcabench.runner import RunConfig, RunResult
from mcabench.summary import GroupSummary, summarise

SCHEMA = 1

# Columns of the printed table: (metric, header, format).
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("tuning_cost", "J", "{:.4f}"),
    ("sensed_f_rmse", "f RMSE m/s2", "{:.3f}"),
    ("sensed_omega_rmse_deg_s", "w RMSE deg/s", "{:.3f}"),
    ("sensed_f_pearson", "f r", "{:.3f}"),
    ("sensed_omega_pearson", "w r", "{:.3f}"),
    ("false_cue_fraction", "false cues", "{:.3f}"),
    ("max_abs_y", "max|y| m", "{:.3f}"),
    ("workspace_violations", "viol.", "{:d}"),
)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def git_sha() -> str | None:
    """Commit of the mcabench source tree, when it is a git checkout."""
    root = Path(mcabench.__file__).resolve().parent.parent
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


def cpu_times(stat: str | Path = "/proc/stat") -> tuple[int, int] | None:
    """``(steal, total)`` CPU time of the whole machine so far, in clock ticks, or ``None``
    where there is no Linux ``/proc/stat``.

    Steal is time a virtual machine's CPUs were ready to run but the hypervisor ran
    something else: on a shared host it stretches ``step()`` wall times without any process
    of this machine being busy, so a board records its share (:func:`machine_info`).
    """
    try:
        with open(stat, encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    # user nice system idle iowait irq softirq steal [guest guest_nice: already in user]
    ticks = [int(x) for x in fields[1:9]]
    return ticks[7], sum(ticks)


def steal_share(since: tuple[int, int] | None, now: tuple[int, int] | None) -> float | None:
    """Share of the machine's CPU time the hypervisor took between two :func:`cpu_times`."""
    if since is None or now is None or now[1] <= since[1]:
        return None
    return round((now[0] - since[0]) / (now[1] - since[1]), 4)


def machine_info(since: tuple[int, int] | None = None) -> dict[str, Any]:
    """What the latency numbers were measured on; with ``since`` (:func:`cpu_times` at the
    start of the board) also ``steal_share``, the hypervisor's share of the CPU time since."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "system": platform.system(),
        "machine": platform.machine(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        **({"steal_share": steal_share(since, cpu_times())} if since is not None else {}),
    }


def run_config_json(config: RunConfig) -> dict[str, Any]:
    """The board settings as recorded in results.json."""
    ws = config.workspace
    return {
        "dt": config.dt,
        "g": config.g,
        "vestibular": config.vestibular,
        "warmup_steps": config.warmup_steps,
        "workspace": {
            "y_max": ws.y_max,
            "phi_max": ws.phi_max,
            "v_max": ws.v_max,
            "a_max": ws.a_max,
            "omega_max": ws.omega_max,
        },
    }


def results_document(
    rows: Sequence[RunResult], config: RunConfig, host_since: tuple[int, int] | None = None
) -> dict[str, Any]:
    """The whole results.json content (``host_since``: :func:`cpu_times` at the start)."""
    return {
        "schema": SCHEMA,
        "mcabench_version": mcabench.__version__,
        "git_sha": git_sha(),
        "machine": machine_info(host_since),
        "settings": run_config_json(config),
        "runs": [r.to_json() for r in rows],
        "summary": [g.to_json() for g in summarise(rows)],
    }


def _clean(value: Any) -> Any:
    # JSON has no NaN/inf: write them as null rather than invalid JSON.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def run_name(algorithm: str, scenario: str, seed: int, preview: str) -> str:
    """Name of a row's files (trajectory, log), unique within a board."""
    return f"{algorithm}__{scenario}__seed{seed}__{preview}"


def trajectory_path(out: str | Path, row: RunResult) -> Path:
    """Where a row's trajectory lives in a board folder."""
    name = run_name(row.algorithm, row.scenario, row.seed, row.preview)
    return Path(out) / "trajectories" / f"{name}.npz"


def save_trajectory(out: str | Path, row: RunResult) -> Path:
    """Write ``row.trajectory`` into the board folder ``out``, atomically."""
    if row.trajectory is None:
        raise ValueError(f"row {row.algorithm} on {row.scenario} has no trajectory")
    target = trajectory_path(out, row)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=".npz")
    os.close(fd)
    try:
        row.trajectory.save(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def rank(groups: Iterable[GroupSummary]) -> list[GroupSummary]:
    """Groups by scenario, then mean J (lower is better); groups with a violated row come
    after those without, groups without metrics last."""

    def key(g: GroupSummary) -> tuple[str, int, float, str, str]:
        j = g.metrics.get("tuning_cost")
        mean = j.mean if j is not None and j.mean is not None else None
        # A score bought by leaving the workspace does not outrank one that stayed inside.
        tier = 2 if mean is None else (1 if g.statuses.get("violated") else 0)
        return (g.scenario, tier, mean or 0.0, g.algorithm, g.preview)

    return sorted(groups, key=key)


def _cell(g: GroupSummary, metric: str, fmt: str, interval: bool = False) -> str:
    m = g.metrics.get(metric)
    if m is None:
        return "-"
    if m.mean is None:
        return "null"
    text = fmt.format(round(m.mean) if fmt == "{:d}" else m.mean)
    if interval and m.n > 1 and m.ci95 is not None:
        lo, hi = m.ci95
        text += f" [{fmt.format(lo)}, {fmt.format(hi)}]"
    return text


def _one_line(text: str, limit: int = 300) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def format_table(rows: Sequence[RunResult], markdown: bool = False) -> str:
    """The leaderboard as a text (or Markdown) table: one line per algorithm, scenario and
    preview; over several seeds each value is the mean, and J has its 95% interval."""
    headers = ["scenario", "algorithm", "preview", "seeds", "status"]
    headers += [h for _, h, _ in TABLE_COLUMNS] + ["p99 us"]
    body = []
    for g in rank(summarise(rows)):
        body.append(
            [g.scenario, g.algorithm, g.preview, str(len(g.seeds)), g.status]
            + [_cell(g, m, f, interval=(m == "tuning_cost")) for m, _, f in TABLE_COLUMNS]
            + [_cell(g, "step_latency_us.p99", "{:.1f}")]
        )
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(headers)
    ]
    fmt_row = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt_row.format(*headers), fmt_row.format(*("-" * w for w in widths))]
    lines += [fmt_row.format(*b) for b in body]
    errors = [
        f"  {r.algorithm} on {r.scenario} (seed {r.seed}): {_one_line(r.error)}"
        + (f" [log: {r.log}]" if r.log else "")
        for r in rows
        if r.error
    ]
    if errors:
        lines += ["", "notes:", *errors]
    return "\n".join(lines)


def leaderboard_markdown(
    rows: Sequence[RunResult], config: RunConfig, host_since: tuple[int, int] | None = None
) -> str:
    """leaderboard.md: the ranked table, every metric, the settings and the machine."""
    info = machine_info(host_since)
    steal = info.get("steal_share")
    parts = [
        "# mcabench leaderboard",
        "",
        f"mcabench {mcabench.__version__}, commit {git_sha() or 'unknown'}; "
        f"dt {config.dt} s, vestibular model `{config.vestibular}`, "
        f"workspace |y| <= {config.workspace.y_max} m, "
        f"|phi| <= {config.workspace.phi_max:.4f} rad.",
        f"Machine: {info['cpu'] or info['machine']}, {info['cores']} cores, "
        f"Python {info['python']}"
        + (
            f"; the hypervisor took {100 * steal:.1f}% of its CPU time during the board "
            "(steal: it stretches wall latency, docs/leaderboard.md)."
            if steal is not None
            else "."
        ),
        "",
        "Ranked per scenario by J = 1.0 * MSE(sensed f) + 20.0 * MSE(sensed omega, rad/s) "
        "(lower is better). Over several seeds a value is the mean over seeds and [lo, hi] its "
        "95% bootstrap interval. docs/leaderboard.md explains every column and how to compare "
        "rows fairly.",
        "",
        format_table(rows, markdown=True),
        "",
        "## All metrics",
        "",
    ]
    for g in rank(summarise(rows)):
        seeds = ", ".join(map(str, g.seeds))
        parts += [f"### {g.algorithm} · {g.scenario} · preview {g.preview} · seeds {seeds}", ""]
        parts += [f"status: {g.status}", ""]
        for r in rows:
            if (r.algorithm, r.scenario, r.preview) == (g.algorithm, g.scenario, g.preview):
                if r.error:
                    parts += [f"- seed {r.seed}: {_one_line(r.error)}"]
        if any(m.n for m in g.metrics.values()):
            parts += ["", "| metric | mean | 95% interval | seeds |", "|---|---|---|---|"]
            for name, m in g.metrics.items():
                if m.mean is None:
                    parts.append(f"| {name} | null | | 0 |")
                    continue
                ci = f"{m.ci95[0]:.6g} .. {m.ci95[1]:.6g}" if m.ci95 and m.n > 1 else ""
                parts.append(f"| {name} | {m.mean:.6g} | {ci} | {m.n} |")
        parts.append("")
    return "\n".join(parts) + "\n"


def write_results(
    out: str | Path,
    rows: Sequence[RunResult],
    config: RunConfig,
    *,
    complete: bool = True,
    interrupted: str | None = None,
    host_since: tuple[int, int] | None = None,
) -> Path:
    """Write results.json (atomically) with ``rows``; ``complete`` False for a partial board.
    ``host_since``: :func:`cpu_times` when the board started (for ``machine.steal_share``)."""
    doc = results_document(rows, config, host_since)
    doc["complete"] = complete
    doc["interrupted"] = interrupted
    path = Path(out) / "results.json"
    atomic_write_text(path, json.dumps(_clean(doc), indent=2) + "\n")
    return path


def write_board(
    out: str | Path,
    rows: Sequence[RunResult],
    config: RunConfig,
    *,
    complete: bool = True,
    interrupted: str | None = None,
    host_since: tuple[int, int] | None = None,
) -> Path:
    """Write results.json and leaderboard.md under ``out``; rows' trajectories are saved
    as the rows finish (:func:`save_trajectory`)."""
    path = write_results(
        out, rows, config, complete=complete, interrupted=interrupted, host_since=host_since
    )
    atomic_write_text(Path(out) / "leaderboard.md", leaderboard_markdown(rows, config, host_since))
    return path


def read_results(path: str | Path) -> dict[str, Any]:
    """Load a results.json (or the one inside a folder) and check its schema."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    doc: dict[str, Any] = json.loads(path.read_text())
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"{path}: schema {doc.get('schema')!r}, this mcabench reads {SCHEMA}")
    return doc
