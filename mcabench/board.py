"""The run matrix of a board: algorithms x scenarios x seeds x previews, run locally.

Each cell is a :class:`RunTask`, small and picklable, so a process pool can run them; the
worker resolves ids through the registry itself. Rows come back in the order of the tasks.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from mcabench.registry import RegistryError, make_algorithm, scenario_generator
from mcabench.runner import RunConfig, RunResult, run
from mcabench.types import PreviewMode, Scenario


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


def resolve_scenario(task: RunTask) -> Scenario:
    """The task's scenario data, generated at the board's dt when it is an id."""
    if isinstance(task.scenario, Scenario):
        return task.scenario
    return scenario_generator(task.scenario).generate(seed=task.seed, dt=task.config.dt)


def _failed(task: RunTask, message: str, tb: str | None = None) -> RunResult:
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


def execute(task: RunTask) -> RunResult:
    """Run one task; any failure becomes a ``failed`` row, never an exception."""
    try:
        algorithm = make_algorithm(task.algorithm)
    except RegistryError as exc:
        return _failed(task, str(exc))
    except Exception as exc:  # a plugin's constructor
        return _failed(
            task, f"constructing it raised {type(exc).__name__}: {exc}", traceback.format_exc()
        )
    try:
        scenario = resolve_scenario(task)
    except Exception as exc:
        return _failed(task, f"scenario: {type(exc).__name__}: {exc}", traceback.format_exc())
    try:
        return run(algorithm, scenario, preview=task.preview, config=task.config, seed=task.seed)
    except Exception as exc:  # set-up errors outside step(): reset(), metrics on odd data
        return _failed(task, f"{type(exc).__name__}: {exc}", traceback.format_exc())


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
    from mcabench.registry import algorithm_class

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
    on_result: Callable[[RunResult], None] | None = None,
) -> list[RunResult]:
    """Run ``tasks`` (in a pool of ``jobs`` processes when > 1); rows in task order."""
    rows: list[RunResult] = []
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            rows.append(execute(task))
            if on_result:
                on_result(rows[-1])
        return rows
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for row in pool.map(execute, tasks):
            rows.append(row)
            if on_result:
                on_result(row)
    return rows
