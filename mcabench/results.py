"""A board's files and their schema: results.json (schema 2) and the row trajectories.

Every file is written atomically: to a temporary name in the same folder, then renamed over
the target, so a crash or a signal never leaves a half-written file behind, and signed
(:mod:`mcabench.signing`). A results.json is read only when it parses and holds the
schema (:mod:`mcabench.schema`) and, for a board to build on it, carries this user's
signature; every file name derived from it is made safe first (:func:`safe_name`), so
nothing read from a board folder can name a file outside it. A row of an earlier board is
reused only when its trajectory is signed, follows from its commands by the platform model
and scores what the row says (:func:`reuse_refusal`). The report formats live in
:mod:`mcabench.leaderboard`, the machine description in :mod:`mcabench.machine_record`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mcabench import signing
from mcabench.channels import LEGACY_GROUP
from mcabench.compat import workspace_record
from mcabench.machine_record import CpuTimes, git_sha, machine_info
from mcabench.metrics import TIMING_METRICS, compute_metrics
from mcabench.records import RunConfig, RunResult
from mcabench.sandbox.supervised import expected_layers, missing_layers
from mcabench.schema import SCHEMA, ResultsError, parse_results
from mcabench.summary import summarise
from mcabench.trajectory import Trajectory, replay
from mcabench.types import Scenario
from mcabench.version import __version__
from mcabench.vestibular import VestibularModel
from mcabench.workspace import AxisBox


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
        # An algorithm's sandboxed process may not chmod (docs/security.md): there its
        # files keep mkstemp's 0600, which no one else needs to read anyway.
        with contextlib.suppress(PermissionError):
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
    # Per-axis limits as they were always written; any other workspace says its kind.
    plain = isinstance(ws, AxisBox) and not ws.per_pair
    return {
        "dt": config.dt,
        "g": config.g,
        "vestibular": config.vestibular,
        "warmup_steps": config.warmup_steps,
        "workspace": workspace_record(ws.for_pair(LEGACY_GROUP)) if plain else ws.to_json(),
    }


def results_document(
    rows: Sequence[RunResult],
    config: RunConfig,
    host_since: CpuTimes | None = None,
    *,
    summary: bool = True,
    held_out: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The whole results.json content (``host_since``: :func:`cpu_times` at the start;
    ``summary`` False leaves the multi-seed summary empty, for a board still running;
    ``held_out``: the held-out board's record, :func:`mcabench.held_out.record`)."""
    return {
        "schema": SCHEMA,
        "mcabench_version": __version__,
        "git_sha": git_sha(),
        "machine": machine_info(host_since) | {"sandbox": sandbox_record()},
        "settings": run_config_json(config),
        "runs": [r.to_json() for r in rows],
        "summary": [g.to_json() for g in summarise(rows)] if summary else [],
        "held_out": held_out,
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


_SAFE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+=@,\[\]-]{0,99}")
"""A name that is a file name as it stands (every id, variant and scenario of mcabench's)."""


def safe_name(name: str) -> str:
    """``name`` (an algorithm, scenario or preview read from a board) as part of a file
    name: itself when it is one already (letters, digits, ``._+=@,[]-``, not starting with a
    dot, at most 100 characters); otherwise its safe characters with ``_`` for the others
    and 12 hex digits of its SHA-256, so that no ``/``, ``..``, NUL or control character
    reaches a path and two names stay two files."""
    if _SAFE.fullmatch(name):
        return name
    kept = re.sub(r"[^A-Za-z0-9._+=@,\[\]-]", "_", name)[:60].lstrip(".")
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:12]
    return f"{kept}-{digest}" if kept else digest


def sandbox_record() -> dict[str, Any]:
    """The layers the board's algorithm processes run under (docs/security.md), and those
    this machine lacks (``missing``, in words; empty: all of them)."""
    layers = expected_layers()
    return {"layers": layers, "missing": missing_layers(layers)}


def run_name(algorithm: str, scenario: str, seed: int, preview: str) -> str:
    """Name of a row's files (trajectory, log), unique within a board; every part made
    safe (:func:`safe_name`)."""
    parts = [safe_name(str(p)) for p in (algorithm, scenario, f"seed{seed}", preview)]
    return "__".join(parts)


def inside(folder: str | Path, path: str | Path) -> Path:
    """``path``, checked to lie in the board folder ``folder`` once links are followed;
    PermissionError otherwise (a link planted in the folder must not carry a write out of
    it)."""
    root = Path(os.path.realpath(folder))
    real = Path(os.path.realpath(path))
    if real != root and root not in real.parents:
        raise PermissionError(f"{path} lies outside the board folder {folder}")
    return Path(path)


def trajectory_path(out: str | Path, row: RunResult) -> Path:
    """Where a row's trajectory lives in a board folder (:func:`run_name`)."""
    name = run_name(row.algorithm, row.scenario, row.seed, row.preview)
    return Path(out) / "trajectories" / f"{name}.npz"


def board_files(out: str | Path) -> list[str]:
    """The signed files of the board folder ``out`` that its results.json names:
    results.json and the trajectory of every row that has one (names relative to ``out``;
    only results.json when it cannot be read)."""
    try:
        doc = read_results(out)
    except ResultsError:
        return ["results.json"]
    rows = [RunResult.from_json(r) for r in doc["runs"] if r["trajectory_sha256"]]
    return ["results.json", *(trajectory_path(".", r).as_posix() for r in rows)]


def save_trajectory(out: str | Path, row: RunResult) -> Path:
    """Write ``row.trajectory`` into the board folder ``out``, atomically, and sign it."""
    if row.trajectory is None:
        raise ValueError(f"row {row.algorithm} on {row.scenario} has no trajectory")
    target = inside(out, trajectory_path(out, row))
    with atomic_path(target) as tmp:
        row.trajectory.save(tmp)
    signing.sign_file(out, target)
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
    held_out: dict[str, Any] | None = None,
) -> Path:
    """Write results.json (atomically) with ``rows``; ``complete`` False for a partial board.
    ``host_since``: :func:`cpu_times` when the board started (for ``machine.steal_share``);
    ``summary`` False for the writes after each row (the bootstrap intervals take seconds on
    a whole board: they are computed once, when it ends or is interrupted). Those writes are
    compact JSON: the indented form, for people, goes through Python's own encoder, and
    rewriting a board's every row after each row in it took seconds of the board's CPU."""
    doc = results_document(rows, config, host_since, summary=summary, held_out=held_out)
    doc["complete"] = complete
    doc["interrupted"] = interrupted
    path = Path(out) / "results.json"
    layout: dict[str, Any] = {"indent": 2} if summary else {"separators": (",", ":")}
    data = (json.dumps(_clean(doc), **layout) + "\n").encode("utf-8")
    atomic_write_bytes(path, data)
    signing.sign_file(out, path, data)
    return path


def read_results(path: str | Path) -> dict[str, Any]:
    """Load a results.json (or the one inside a folder) and check its schema.

    Raises
    ------
    ResultsError
        When it cannot be read, does not parse or fails the schema
        (:func:`mcabench.schema.check_results`).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ResultsError(f"{path}: cannot be read: {exc.strerror}") from None
    return parse_results(path, data)


def read_rows(out: str | Path) -> tuple[dict[str, Any] | None, list[RunResult]]:
    """The settings and rows of the board in folder ``out``, for a board to build on:
    ``(None, [])`` when it holds no results.json.

    Raises
    ------
    ResultsError
        When its results.json cannot be read, does not parse, fails the schema, or does not
        carry this user's signature (:mod:`mcabench.signing`): the message names the file
        and the defect.
    signing.SigningError
        When the user's signing key cannot be read or made.
    """
    path = Path(out) / "results.json"
    signing.signing_key()  # made now, before a board runs, when it cannot be
    if not path.exists():
        return None, []
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ResultsError(f"{path}: cannot be read: {exc.strerror}") from None
    doc = parse_results(path, data)
    why = signing.check_file(out, path, data)
    if why is not None:
        raise ResultsError(f"{path}: {why}")
    return doc["settings"], [RunResult.from_json(run) for run in doc["runs"]]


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


def physics_defect(traj: Trajectory, scenario: Scenario, config: RunConfig) -> str | None:
    """Where a stored run is not what the platform model makes of its commands on
    ``scenario`` (the supervisor's own), in a few words; None when it is, to the last bit:
    the same axis pairs, steps, dt and gravity, each pair's reference the scenario's, and
    each pair's platform states those that integrating its commands (the states' ``a`` and
    ``omega``) gives (:func:`mcabench.trajectory.replay`, the closed loop's own step)."""
    if traj.axis_pairs != scenario.axis_pairs:
        return f"its axis pairs are {', '.join(traj.axis_pairs)}, the scenario's are " + ", ".join(
            scenario.axis_pairs
        )
    if traj.n_steps != scenario.n_steps:
        return f"it has {traj.n_steps} steps, the scenario {scenario.n_steps}"
    if traj.dt != config.dt or traj.g != config.g:
        return "its dt or g is not the board's"
    if traj.head_offset != config.workspace.head_offset:
        return "its driver's head is not where the board's platform has it"
    for pair, track in traj.tracks.items():
        f_v, omega_v = scenario.frame_reference(pair)
        if not (np.array_equal(track.f_v, f_v) and np.array_equal(track.omega_v, omega_v)):
            return f"its {pair} reference is not the scenario's"
        a, omega = track.platform.a, track.platform.omega  # each step's commands
        if len(a) != traj.n_steps or len(omega) != traj.n_steps:
            return f"its {pair} commands do not cover the run"
        again = replay(a, omega, config.dt)
        first: tuple[int, str] | None = None  # the earliest step any state departs at
        for name in ("y", "v", "phi"):
            stored, integrated = getattr(track.platform, name), getattr(again, name)
            if stored.shape != integrated.shape:
                return f"its {pair} platform {name} does not cover the run"
            if not np.array_equal(stored, integrated):
                k = int(np.argmax(stored != integrated))  # NaN != NaN: a NaN departs too
                if first is None or k < first[0]:
                    first = (k, name)
        if first is not None:
            k, name = first
            return f"its {pair} platform {name} is not what its commands give (from step {k} on)"
    return None


def reuse_refusal(
    out: str | Path, row: RunResult, config: RunConfig, scenario: Scenario | None
) -> str | None:
    """Why an earlier finished row cannot be reused as it stands, or None when it can: its
    trajectory file is signed with this user's key and has the SHA-256 the row was saved
    with, it follows from its commands on the supervisor's own ``scenario`` by the platform
    model (:func:`physics_defect`), and every score of mcabench's own (the timing aside) is
    what the trajectory scores now. The algorithm's own counters are its own report."""
    if not (row.key and row.status in ("ok", "violated") and row.trajectory_sha256):
        return "it did not finish"
    if scenario is None:
        return "its scenario is not part of this board"
    path = trajectory_path(out, row)
    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"its trajectory file cannot be read ({exc.strerror})"
    why = signing.check_file(out, path, data)
    if why is not None:
        return f"its trajectory file: {why}"
    if hashlib.sha256(data).hexdigest() != row.trajectory_sha256:
        return "its trajectory file is not the one the row was saved with (SHA-256)"
    try:
        traj = Trajectory.load(path)
        defect = physics_defect(traj, scenario, config)
        if defect is not None:
            return f"its trajectory does not follow from its commands: {defect}"
        vestibular = VestibularModel(config.vestibular, config.dt)
        again = compute_metrics(traj, vestibular, config.workspace)
    except Exception as exc:  # a file the key holder crafted: whatever it raises, no reuse
        return f"its trajectory cannot be scored ({type(exc).__name__}: {exc})"
    stored = row.metrics or {}
    for name in again:
        if name in TIMING_METRICS:
            continue
        a, b = stored.get(name), again[name]
        if a is None or b is None:
            if a is not b:
                return f"its {name} is not what its trajectory scores"
            continue
        if not isinstance(a, int | float) or isinstance(a, bool):
            return f"its {name} is not a number"
        if not math.isclose(a, b, rel_tol=RESCORE_RTOL, abs_tol=1e-12):
            return f"its {name} is not what its trajectory scores"
    return None


def trustworthy(
    out: str | Path, row: RunResult, config: RunConfig, scenario: Scenario | None
) -> bool:
    """Whether an earlier row can be reused as it stands (:func:`reuse_refusal`)."""
    return reuse_refusal(out, row, config, scenario) is None


def reusable(
    out: str | Path,
    rows: Sequence[RunResult],
    config: RunConfig,
    scenario_of: Callable[[RunResult], Scenario | None],
) -> tuple[dict[str, RunResult], list[str]]:
    """Rows of an earlier board that can be reused, by key, and a note for each finished
    row that cannot (:func:`reuse_refusal`; ``scenario_of`` gives a row's scenario as the
    supervisor builds it, None for one outside the board)."""
    cached, notes = {}, []
    for row in rows:
        if not (row.key and row.status in ("ok", "violated") and row.trajectory_sha256):
            continue  # unfinished rows run again as a matter of course
        why = reuse_refusal(out, row, config, scenario_of(row))
        if why is None:
            cached[row.key] = row
        else:
            notes.append(
                f"{row.algorithm} on {row.scenario} seed {row.seed} preview {row.preview}: "
                f"not reused, {why}; it runs again"
            )
    return cached, notes
