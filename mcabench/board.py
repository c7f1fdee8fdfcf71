"""The run matrix of a board: algorithms x scenarios x seeds x previews.

Each cell is a :class:`RunTask`, small and picklable; :func:`execute` runs one in the
current process and never raises. :func:`run_matrix` runs a whole matrix, by default each
row isolated in a supervised worker process (:mod:`mcabench.workers`).

Every row has a key: a hash of the algorithm id, version and configuration, the scenario's
content, the seed, the preview and the board settings. A board folder that already holds
a finished row with the same key reuses it instead of running it again (resume).
"""

from __future__ import annotations

import hashlib
import json
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcabench.registry import RegistryError, algorithm_class, make_algorithm, scenario_generator
from mcabench.results import run_config_json, run_name, save_trajectory
from mcabench.runner import RunConfig, RunResult, run
from mcabench.types import CueingAlgorithm, PreviewMode, Scenario

if TYPE_CHECKING:
    from mcabench.workers import Limits


@dataclass(frozen=True)
class RunTask:
    """One row to run: an algorithm id on a scenario (an id, or data from a file)."""

    algorithm: str
    scenario: str | Scenario
    seed: int
    preview: PreviewMode
    config: RunConfig

    @property
    def scenario_name(self) -> str:
        """The scenario's id or file name."""
        return self.scenario if isinstance(self.scenario, str) else self.scenario.name


@dataclass(frozen=True)
class CachedRow:
    """What :func:`execute` returns for a task whose finished row can be reused."""

    key: str


def row_filename(task: RunTask) -> str:
    """Stem of the task's files (trajectory, log) in a board folder."""
    return run_name(task.algorithm, task.scenario_name, task.seed, task.preview)


def resolve_scenario(task: RunTask) -> Scenario:
    """The task's scenario data, generated at the board's dt when it is an id."""
    if isinstance(task.scenario, Scenario):
        return task.scenario
    return scenario_generator(task.scenario).generate(seed=task.seed, dt=task.config.dt)


def row_key(algorithm: CueingAlgorithm, scenario: Scenario, task: RunTask) -> str:
    """Identity of a row's result: same key, same numbers (latency aside)."""
    ident = {
        "algorithm": algorithm.id,
        "version": str(getattr(algorithm, "version", "1")),
        "config": algorithm.describe(),
        "scenario": scenario.content_hash(),
        "seed": task.seed,
        "preview": task.preview,
        "settings": run_config_json(task.config),
    }
    blob = json.dumps(ident, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:32]


def failed_row(task: RunTask, message: str, tb: str | None = None) -> RunResult:
    """A ``failed`` row for ``task`` that never produced a result of its own."""
    return RunResult(
        algorithm=task.algorithm,
        algorithm_version="unknown",
        scenario=task.scenario_name,
        scenario_hash="",
        seed=task.seed,
        preview=task.preview,
        status="failed",
        error=message,
        traceback=tb,
    )


def execute(
    task: RunTask, *, progress: Any = None, cached: frozenset[str] = frozenset()
) -> RunResult | CachedRow:
    """Run one task in this process; any failure becomes a ``failed`` row, never an exception.

    Returns :class:`CachedRow` instead when the row's key is in ``cached``.
    """
    try:
        algorithm = make_algorithm(task.algorithm)
    except RegistryError as exc:
        return failed_row(task, str(exc))
    except Exception as exc:  # a plugin's constructor
        msg = f"constructing it raised {type(exc).__name__}: {exc}"
        return failed_row(task, msg, traceback.format_exc())
    try:
        scenario = resolve_scenario(task)
    except Exception as exc:
        return failed_row(task, f"scenario: {type(exc).__name__}: {exc}", traceback.format_exc())
    try:
        key = row_key(algorithm, scenario, task)
    except Exception as exc:  # describe() of a plugin
        return failed_row(task, f"describe() raised {type(exc).__name__}: {exc}")
    if key in cached:
        return CachedRow(key)
    try:
        row = run(
            algorithm,
            scenario,
            preview=task.preview,
            config=task.config,
            seed=task.seed,
            progress=progress,
        )
    except Exception as exc:  # set-up errors outside step(): reset(), metrics of odd data
        where = "" if progress is None else f" (step {int(progress.value)})"
        row = failed_row(task, f"{type(exc).__name__}: {exc}{where}", traceback.format_exc())
        if progress is not None and progress.value == -1:
            row.error = f"reset() raised {type(exc).__name__}: {exc}"
    row.key = key
    return row


def build_matrix(
    algorithms: Sequence[str],
    scenarios: Sequence[str | Scenario],
    *,
    seeds: int,
    previews: Sequence[PreviewMode],
    config: RunConfig,
) -> list[RunTask]:
    """Every task of a board.

    A deterministic scenario (a file, or a generator with ``seeded = False``) runs once, as
    seed 0. An algorithm that wants no preview runs once, whatever ``previews`` says.
    """
    tasks = []
    for alg in algorithms:
        try:
            wants_preview = algorithm_class(alg).preview_steps > 0
        except (RegistryError, AttributeError, TypeError):
            wants_preview = False  # the row fails in execute() with the reason
        modes: Sequence[PreviewMode] = previews if wants_preview else ("none",)
        for sc in scenarios:
            seeded = isinstance(sc, str) and _is_seeded(sc)
            for seed in range(seeds if seeded else 1):
                for mode in modes:
                    tasks.append(RunTask(alg, sc, seed, mode, config))
    return tasks


def _is_seeded(scenario_id: str) -> bool:
    try:
        return bool(scenario_generator(scenario_id).seeded)
    except RegistryError:
        return False


def run_matrix(
    tasks: Sequence[RunTask],
    *,
    jobs: int = 1,
    isolate: bool = True,
    executor: str = "local",
    ray_address: str | None = None,
    limits: Limits | None = None,
    out: str | Path | None = None,
    cached: dict[str, RunResult] | None = None,
    on_result: Callable[[int, RunResult], None] | None = None,
) -> list[RunResult]:
    """Run ``tasks``; rows come back in task order.

    ``executor="local"`` with ``isolate`` (the default, and what the CLI does) runs each row
    in one of ``jobs`` supervised worker processes with ``limits``; without ``isolate`` rows
    run one after the other in this process (no protection against hangs or crashes; for
    tests and notebooks). ``executor="ray"`` runs each row as a Ray task, on a local
    instance or the cluster at ``ray_address``. Rows' trajectories are written under
    ``out`` as they finish; ``cached`` rows (by key) are reused, not rerun.
    """
    if executor == "ray":
        from mcabench.ray_executor import run_on_ray

        return run_on_ray(
            tasks, address=ray_address, jobs=jobs, limits=limits, out=out, cached=cached,
            on_result=on_result,
        )  # fmt: skip
    if executor != "local":
        raise ValueError(f"unknown executor {executor!r}: local or ray")
    if isolate:
        from mcabench.workers import run_isolated

        return run_isolated(
            tasks, jobs=jobs, limits=limits, out=out, cached=cached, on_result=on_result
        )
    cached = cached or {}
    rows: list[RunResult] = []
    for index, task in enumerate(tasks):
        got = execute(task, cached=frozenset(cached))
        row = cached[got.key] if isinstance(got, CachedRow) else got
        if out is not None and row.trajectory is not None:
            save_trajectory(out, row)
        rows.append(row)
        if on_result:
            on_result(index, row)
    return rows
