"""A board's files and their schema: results.json (schema 2) and the row trajectories.

Every file is written atomically: to a temporary name in the same folder, then renamed over
the target, so a crash or a signal never leaves a half-written file behind. The report
formats live in :mod:`mcabench.leaderboard`, the machine description in
:mod:`mcabench.machine`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mcabench.machine import CpuTimes, git_sha, machine_info
from mcabench.metrics import TIMING_METRICS, compute_metrics
from mcabench.runner import RunConfig, RunResult
from mcabench.summary import summarise
from mcabench.trajectory import Trajectory
from mcabench.types import Workspace
from mcabench.version import __version__
from mcabench.vestibular import VestibularModel

SCHEMA = 2
"""2: per-channel metric names (``sensed_f_y_rmse``), axis pairs, ``unsupported`` rows
(docs/results-schema.md); rows of schema 1 are not reused."""


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed over ``path`` on success.

    Readers see the old file or the new one, never half of one; the new file gets the
    permissions the umask gives any new file (not ``mkstemp``'s 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`), synced to disk."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def run_config_json(config: RunConfig) -> dict[str, Any]:
    """The board settings as recorded in results.json."""
    ws = config.workspace
    return {
        "dt": config.dt,
        "g": config.g,
        "vestibular": config.vestibular,
        "warmup_steps": config.warmup_steps,
        # Per-axis limits as they were always written; any other workspace says its kind.
        "workspace": asdict(ws) if isinstance(ws, Workspace) else ws.to_json(),
    }


def results_document(
    rows: Sequence[RunResult],
    config: RunConfig,
    host_since: CpuTimes | None = None,
    *,
    summary: bool = True,
) -> dict[str, Any]:
    """The whole results.json content (``host_since``: :func:`cpu_times` at the start;
    ``summary`` False leaves the multi-seed summary empty, for a board still running)."""
    return {
        "schema": SCHEMA,
        "mcabench_version": __version__,
        "git_sha": git_sha(),
        "machine": machine_info(host_since),
        "settings": run_config_json(config),
        "runs": [r.to_json() for r in rows],
        "summary": [g.to_json() for g in summarise(rows)] if summary else [],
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
    with atomic_path(target) as tmp:
        row.trajectory.save(tmp)
    return target


def write_results(
    out: str | Path,
    rows: Sequence[RunResult],
    config: RunConfig,
    *,
    complete: bool = True,
    interrupted: str | None = None,
    host_since: CpuTimes | None = None,
    summary: bool = True,
) -> Path:
    """Write results.json (atomically) with ``rows``; ``complete`` False for a partial board.
    ``host_since``: :func:`cpu_times` when the board started (for ``machine.steal_share``);
    ``summary`` False for the writes after each row (the bootstrap intervals take seconds on
    a whole board: they are computed once, when it ends or is interrupted)."""
    doc = results_document(rows, config, host_since, summary=summary)
    doc["complete"] = complete
    doc["interrupted"] = interrupted
    path = Path(out) / "results.json"
    atomic_write_text(path, json.dumps(_clean(doc), indent=2) + "\n")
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


def read_rows(out: str | Path) -> tuple[dict[str, Any] | None, list[RunResult]]:
    """The settings and rows of the board in folder ``out``: ``(None, [])`` when it holds
    none, or a results.json that this version cannot read (it is then replaced)."""
    try:
        doc = read_results(out)
        rows = [RunResult.from_json(run) for run in doc.get("runs", [])]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None, []
    settings = doc.get("settings")
    return (settings if isinstance(settings, dict) else None), rows


RESCORE_RTOL = 1e-9
"""Relative tolerance of a re-scored metric (trajectories are stored in float64: scoring
one again repeats the row's arithmetic; the tolerance only absorbs a library's rounding)."""


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def trustworthy(out: str | Path, row: RunResult, config: RunConfig) -> bool:
    """Whether an earlier row can be reused as it stands: finished, its trajectory file the
    one it was saved with (SHA-256), and every score of mcabench's own (the timing aside)
    what that trajectory scores now. The algorithm's own counters are its own report."""
    if not (row.key and row.status in ("ok", "violated") and row.trajectory_sha256):
        return False
    path = trajectory_path(out, row)
    try:
        if file_sha256(path) != row.trajectory_sha256:
            return False
        traj = Trajectory.load(path)
        vestibular = VestibularModel(config.vestibular, config.dt)
        again = compute_metrics(traj, vestibular, config.workspace)
    except (OSError, ValueError, KeyError):
        return False
    stored = row.metrics or {}
    for name in again:
        if name in TIMING_METRICS:
            continue
        a, b = stored.get(name), again[name]
        if a is None or b is None:
            if a is not b:
                return False
            continue
        if not isinstance(a, int | float) or isinstance(a, bool):
            return False
        if not math.isclose(a, b, rel_tol=RESCORE_RTOL, abs_tol=1e-12):
            return False
    return True


def reusable(out: str | Path, rows: Sequence[RunResult], config: RunConfig) -> dict[str, RunResult]:
    """Rows of an earlier board that can be reused, by key (:func:`trustworthy` ones)."""
    return {row.key: row for row in rows if row.key and trustworthy(out, row, config)}
