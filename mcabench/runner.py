"""Closed-loop simulation of one algorithm on one scenario, the same way for every row.

The runner steps the algorithm one ``dt`` at a time, gives it the reference of the step and
its preview (oracle: the true future; hold: the present value held), times ``step()`` alone
with ``perf_counter_ns``, checks the command, applies it to the shared platform model and,
at the end, scores the run with the shared vestibular model and metrics.

A scenario of several axis pairs (a combined run) has one algorithm instance per pair, each
seeing its pair in the pair's cueing frame (:mod:`mcabench.axes`); a step's time is the sum
of the pairs' ``step()`` calls. Where the workspace couples the pairs (a disc) and the
algorithm cues them jointly (``CueingAlgorithm.cues_jointly``), one instance cues them all
through ``reset_joint`` / ``step_joint``, and a step's time is that call's.

The run's records (:class:`RunConfig`, :class:`RunResult`, :class:`StepError`, ...) live in
:mod:`mcabench.records`; they are re-exported here, so ``from mcabench.runner import
RunConfig, RunResult`` keeps working.
"""

from __future__ import annotations

import copy
import math
import numbers
import time
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mcabench.metrics import compute_metrics
from mcabench.platform import Platform
from mcabench.records import (
    RunConfig,
    RunResult,
    Status,
    StepError,
    describe_breach,
    pairing_name,
    unsupported_reason,
)
from mcabench.trajectory import Trajectory
from mcabench.types import (
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    JointSetup,
    PlatformCommand,
    PreviewMode,
    Scenario,
    Workspace,
)
from mcabench.vestibular import VestibularModel
from mcabench.workspace import PlatformWorkspace, as_platform_workspace

__all__ = [
    "RunConfig",
    "RunResult",
    "Status",
    "StepError",
    "describe_breach",
    "joint_instance",
    "make_setup",
    "pairing_name",
    "per_pair",
    "run",
    "runs_jointly",
    "simulate",
    "unsupported_reason",
]


def _preview_mode(algorithm: CueingAlgorithm, requested: PreviewMode) -> tuple[int, PreviewMode]:
    n = algorithm.preview_steps
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"{type(algorithm).__name__}.preview_steps must be an int >= 0, got {n!r}")
    if algorithm.sees_whole_run is True:
        if n:
            raise ValueError(f"{algorithm.id} sees the whole run: it needs no preview steps")
        return 0, "whole-run"
    if n == 0:
        return 0, "none"
    if requested == "none":
        raise ValueError(f"{algorithm.id} wants {n} preview steps: choose preview oracle or hold")
    return n, requested


def _as_float(value: object, name: str, k: int) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        shape = getattr(value, "shape", None)
        what = type(value).__name__ + (f" of shape {shape}" if shape is not None else "")
        raise StepError(k, f"command.{name} must be a real number, got {what}")
    x = float(value)
    if not math.isfinite(x):
        raise StepError(k, f"command.{name} is {x}")
    return x


def make_setup(
    algorithm: CueingAlgorithm,
    scenario: Scenario,
    *,
    preview: PreviewMode = "oracle",
    config: RunConfig | None = None,
    seed: int = 0,
    vestibular: VestibularModel | None = None,
    pair: str | None = None,
) -> CueingSetup:
    """The :class:`CueingSetup` the runner gives ``algorithm`` for axis pair ``pair`` of
    ``scenario`` (default: the scenario's only pair)."""
    config = config or RunConfig()
    if pair is None:
        if len(scenario.axis_pairs) != 1:
            raise ValueError(f"scenario {scenario.name!r} is combined: name the axis pair")
        pair = scenario.axis_pairs[0]
    if abs(scenario.dt - config.dt) > 1e-12:
        raise ValueError(
            f"scenario {scenario.name!r} has dt={scenario.dt}, the run needs {config.dt}"
        )
    n, mode = _preview_mode(algorithm, preview)
    vestibular = vestibular or VestibularModel(config.vestibular, config.dt, pair)
    return CueingSetup(
        dt=config.dt,
        workspace=as_platform_workspace(config.workspace).for_pair(pair),
        vestibular=vestibular.for_pair(pair),
        g=config.g,
        preview_steps=n,
        preview_mode=mode,
        seed=seed,
        n_steps=scenario.n_steps,
        run=scenario if mode == "whole-run" else None,
        axis_pair=pair,
    )


Cueing = CueingAlgorithm | Mapping[str, CueingAlgorithm]
"""One algorithm (a run of one axis pair), or one per axis pair of the scenario."""


def per_pair(algorithm: Cueing, scenario: Scenario) -> dict[str, CueingAlgorithm]:
    """One algorithm instance per axis pair of ``scenario``, canonical order. A single
    instance on a combined scenario cues the first pair, and copies of it (made before any
    reset) the others."""
    pairs = scenario.axis_pairs
    if isinstance(algorithm, CueingAlgorithm):
        return {p: algorithm if i == 0 else copy.deepcopy(algorithm) for i, p in enumerate(pairs)}
    missing = [p for p in pairs if p not in algorithm]
    if missing:
        raise ValueError(f"scenario {scenario.name!r} needs an algorithm for {', '.join(missing)}")
    return {p: algorithm[p] for p in pairs}


def joint_instance(
    algorithm: Cueing, scenario: Scenario, workspace: Workspace | PlatformWorkspace
) -> CueingAlgorithm | None:
    """The one instance that cues every pair of ``scenario`` together, or None: a single
    algorithm that :attr:`~mcabench.types.CueingAlgorithm.cues_jointly`, on a combined
    scenario whose workspace couples the pairs."""
    if not isinstance(algorithm, CueingAlgorithm):
        return None
    return algorithm if runs_jointly(algorithm.cues_jointly, scenario, workspace) else None


def runs_jointly(
    cues_jointly: bool, scenario: Scenario, workspace: Workspace | PlatformWorkspace
) -> bool:
    """True when an algorithm that declares ``cues_jointly`` cues every pair of ``scenario``
    in one instance: the scenario is combined and the workspace couples the pairs (a disc).
    The in-process runner and the board's processes decide it here alike."""
    return (
        cues_jointly is True
        and len(scenario.axis_pairs) > 1
        and as_platform_workspace(workspace).couples_pairs
    )


def unsupported_pairs(algorithms: Mapping[str, CueingAlgorithm]) -> list[str]:
    """Pairs whose algorithm does not declare it cues them."""
    return [p for p, alg in algorithms.items() if p not in getattr(alg, "axis_pairs", ("lateral",))]


class _PairLoop:
    """What the loop holds for one axis pair: its algorithm, reference, preview, platform."""

    def __init__(self, algorithm: CueingAlgorithm, scenario: Scenario, setup: CueingSetup) -> None:
        self.algorithm = algorithm
        f_v, omega_v = scenario.frame_reference(setup.axis_pair)
        self.reference = (f_v, omega_v)
        self.ref = np.column_stack((f_v, omega_v))
        self.m = setup.preview_steps
        self.oracle = setup.preview_mode == "oracle"
        if self.oracle:
            # Past the end of the scenario the last value is held.
            self.padded = np.vstack((self.ref, np.repeat(self.ref[-1:], self.m, axis=0)))
            self.padded.setflags(write=False)
        self.f_list = f_v.tolist()
        self.w_list = omega_v.tolist()
        self.platform = Platform(setup.dt)
        self.out = np.empty((5, scenario.n_steps))  # y, v, a, phi, omega after each step

    def preview(self, k: int, empty: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.m == 0:
            return empty
        if self.oracle:
            return self.padded[k + 1 : k + 1 + self.m]
        return np.broadcast_to(self.ref[k], (self.m, 2))


def simulate(
    algorithm: Cueing,
    scenario: Scenario,
    setup: CueingSetup | Mapping[str, CueingSetup],
    *,
    warmup_steps: int = 0,
    progress: Any = None,
    joint: JointSetup | None = None,
) -> Trajectory:
    """Run ``algorithm`` (one per axis pair on a combined scenario) through ``scenario`` in
    closed loop with the platform; ``setup`` per pair likewise (:func:`make_setup`).
    With ``joint``, ``algorithm`` is one instance that cues every pair together
    (``reset_joint`` / ``step_joint``).

    ``progress``, when given, is an object whose ``value`` is set to the index of the step
    about to run (a shared-memory integer lets a supervisor name the step of a hang).

    Raises
    ------
    StepError
        If ``step`` raises or returns something that is not a finite
        :class:`PlatformCommand`; the error names the step.
    """
    one: CueingAlgorithm | None = None  # the instance of a joint run
    if joint is not None:
        if not isinstance(algorithm, CueingAlgorithm):
            raise TypeError("a joint run takes one algorithm instance for every pair")
        one = algorithm
        algorithms = dict.fromkeys(scenario.axis_pairs, one)
        setups = dict(joint.pairs)
    else:
        algorithms = per_pair(algorithm, scenario)
        setups = {p: setup for p in algorithms} if isinstance(setup, CueingSetup) else dict(setup)
    loops = [_PairLoop(alg, scenario, setups[p]) for p, alg in algorithms.items()]
    n = scenario.n_steps
    empty = np.zeros((0, 2))
    empty.setflags(write=False)
    latency = np.zeros(n, dtype=np.int64)
    cpu = np.zeros(n, dtype=np.int64)
    if progress is not None:
        progress.value = -1  # -1: in reset()
    if one is not None and joint is not None:
        one.reset_joint(setup=joint)
    else:
        for loop, s in zip(loops, setups.values(), strict=True):
            loop.algorithm.reset(setup=s)
    for k in range(n):
        if progress is not None:
            progress.value = k
        if one is not None:
            _joint_step(one, loops, list(algorithms), k, empty, latency, cpu)
            continue
        for loop in loops:
            inp = CueingInput(
                k=k, f_v=loop.f_list[k], omega_v=loop.w_list[k], preview=loop.preview(k, empty),
                platform=loop.platform.state,
            )  # fmt: skip
            cmd = _timed_step(loop.algorithm.step, inp, k, latency, cpu)
            if not isinstance(cmd, PlatformCommand):
                raise StepError(
                    k, f"step() must return a PlatformCommand, got {type(cmd).__name__}"
                )
            _apply(loop, cmd, k)
    return Trajectory.of_run(
        {p: loop.reference for p, loop in zip(algorithms, loops, strict=True)},
        {p: loop.out for p, loop in zip(algorithms, loops, strict=True)},
        dt=setups[next(iter(algorithms))].dt, g=setups[next(iter(algorithms))].g,
        latency_ns=latency, cpu_ns=cpu, warmup_steps=warmup_steps,
    )  # fmt: skip


def _timed_step(
    call: Any, arg: Any, k: int, latency: NDArray[np.int64], cpu: NDArray[np.int64]
) -> Any:
    """``call(arg)`` (a step), its wall and CPU time added to step ``k``'s; a StepError
    naming the step when it raises."""
    c0 = time.thread_time_ns()  # CPU time: what the step cost, preemption excluded
    t0 = time.perf_counter_ns()
    try:
        out = call(arg)
    except Exception as exc:  # the algorithm's fault: report it with its step
        raise StepError(k, f"{type(exc).__name__}: {exc}") from exc
    latency[k] += time.perf_counter_ns() - t0
    cpu[k] += time.thread_time_ns() - c0
    return out


def _apply(loop: _PairLoop, cmd: PlatformCommand, k: int) -> None:
    """Integrate step ``k``'s command (checked to be two finite numbers) on ``loop``'s pair."""
    st = loop.platform.apply(
        PlatformCommand(a=_as_float(cmd.a, "a", k), omega=_as_float(cmd.omega, "omega", k))
    )
    loop.out[:, k] = (st.y, st.v, st.a, st.phi, st.omega)


def _joint_step(
    algorithm: CueingAlgorithm,
    loops: list[_PairLoop],
    pairs: list[str],
    k: int,
    empty: NDArray[np.float64],
    latency: NDArray[np.int64],
    cpu: NDArray[np.int64],
) -> None:
    """Step ``k`` of a joint run: one ``step_joint`` call for every pair, timed as one."""
    inputs = {
        p: CueingInput(
            k=k, f_v=loop.f_list[k], omega_v=loop.w_list[k], preview=loop.preview(k, empty),
            platform=loop.platform.state,
        )
        for p, loop in zip(pairs, loops, strict=True)
    }  # fmt: skip
    commands = _timed_step(algorithm.step_joint, inputs, k, latency, cpu)
    if not isinstance(commands, Mapping) or set(commands) != set(pairs):
        raise StepError(
            k, f"step_joint() must return a PlatformCommand for each of {', '.join(pairs)}"
        )
    for p, loop in zip(pairs, loops, strict=True):
        cmd = commands[p]
        if not isinstance(cmd, PlatformCommand):
            raise StepError(
                k, f"step_joint()[{p!r}] must be a PlatformCommand, got {type(cmd).__name__}"
            )
        _apply(loop, cmd, k)


def run(
    algorithm: Cueing,
    scenario: Scenario,
    *,
    preview: PreviewMode = "oracle",
    config: RunConfig | None = None,
    seed: int = 0,
    progress: Any = None,
) -> RunResult:
    """Simulate and score one (algorithm, scenario, seed, preview) row.

    ``algorithm`` is one instance, or one per axis pair of the scenario (``{"lateral": a,
    "longitudinal": b}``); one instance on a combined scenario cues every pair, a copy of it
    each. An algorithm that raises or returns an invalid command gives a ``failed`` row with
    the step and the reason; one that leaves the workspace gives a ``violated`` row, still
    scored; a scenario with a pair the algorithm does not cue gives an ``unsupported`` row.
    """
    config = config or RunConfig()
    joint_alg = joint_instance(algorithm, scenario, config.workspace)
    algorithms = (
        dict.fromkeys(scenario.axis_pairs, joint_alg)
        if joint_alg is not None
        else per_pair(algorithm, scenario)
    )
    vestibular = VestibularModel(config.vestibular, config.dt)
    row = RunResult(
        algorithm=pairing_name({p: alg.id for p, alg in algorithms.items()}),
        algorithm_version="+".join(
            dict.fromkeys(str(getattr(a, "version", "1")) for a in algorithms.values())
        ),
        scenario=scenario.name,
        scenario_hash=scenario.content_hash(),
        seed=seed,
        preview="none",
        status="ok",
    )
    missing = unsupported_pairs(algorithms)
    if missing:
        row.status = "unsupported"
        row.error = unsupported_reason(
            scenario.name, {p: alg.id for p, alg in algorithms.items()}, missing
        )
        return row
    setups = {
        p: make_setup(
            alg, scenario, preview=preview, config=config, seed=seed, vestibular=vestibular, pair=p
        )
        for p, alg in algorithms.items()
    }
    modes = set(s.preview_mode for s in setups.values())
    row.preview = modes.pop() if len(modes) == 1 else preview
    row.config = _configs(algorithms)
    joint = None
    if joint_alg is not None:
        joint = JointSetup(setups, as_platform_workspace(config.workspace).to_json())
    try:
        traj = simulate(
            joint_alg if joint_alg is not None else algorithms, scenario, setups,
            warmup_steps=config.warmup_steps, progress=progress, joint=joint,
        )  # fmt: skip
    except StepError as exc:
        row.status, row.error = "failed", str(exc)
        row.traceback = traceback.format_exc()
        return row
    row.trajectory = traj
    row.config = _configs(algorithms)  # after reset(): what the run actually used
    row.metrics = compute_metrics(traj, vestibular, config.workspace)
    _add_counters(row.metrics, list({id(a): a for a in algorithms.values()}.values()))
    violations = row.metrics["workspace_violations"]
    if violations:
        row.status = "violated"
        row.error = describe_breach(traj, config.workspace)
    return row


def _configs(algorithms: Mapping[str, CueingAlgorithm]) -> dict[str, Any]:
    # One pair (or one instance cueing every pair): the algorithm's own description;
    # several instances: one per pair.
    if len({id(a) for a in algorithms.values()}) == 1:
        return described(next(iter(algorithms.values())))
    return {p: described(alg) for p, alg in algorithms.items()}


def _add_counters(metrics: dict[str, Any], algorithms: list[CueingAlgorithm]) -> None:
    """Add each algorithm's ``run_metrics()``; on a combined run the same counter of the
    pairs' instances is summed (solver failures of both pairs, say)."""
    own = set(metrics)
    for algorithm in algorithms:
        counters = algorithm.run_metrics()
        if not isinstance(counters, dict):
            kind = type(counters)
            raise TypeError(f"{algorithm.id}.run_metrics() must return a dict, got {kind}")
        for name, value in counters.items():
            if not isinstance(name, str):
                raise TypeError(f"{algorithm.id}.run_metrics() keys must be str, got {name!r}")
            if name in own:
                raise ValueError(f"{algorithm.id}.run_metrics() redefines the metric {name!r}")
            if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
                raise TypeError(f"{algorithm.id}.run_metrics()[{name!r}] must be a number")
            # numpy scalars become Python numbers: results.json must be able to hold them
            number = int(value) if isinstance(value, numbers.Integral) else float(value)
            earlier = metrics.get(name)
            if earlier is not None and math.isfinite(number):
                number = earlier + number
            metrics[name] = number if math.isfinite(number) else None


def described(algorithm: CueingAlgorithm) -> dict[str, Any]:
    """``algorithm.describe()`` as plain JSON data (numpy scalars and arrays, tuples and sets
    converted); TypeError when it is no mapping or holds what JSON cannot."""
    config = algorithm.describe()
    if not isinstance(config, dict):
        kind = type(config).__name__
        raise TypeError(f"{algorithm.id}.describe() must return a dict, got a {kind}")

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, set | frozenset):
            return sorted(plain(v) for v in value)
        if isinstance(value, np.ndarray):
            return plain(value.tolist())
        if isinstance(value, np.generic):
            return value.item()
        if value is None or isinstance(value, str | int | float | bool):
            return value
        raise TypeError(
            f"{algorithm.id}.describe() holds a {type(value).__name__}, which results.json "
            "cannot store: return numbers, strings, lists and dicts"
        )

    result: dict[str, Any] = plain(config)
    return result
