"""Closed-loop simulation of one algorithm on one scenario, the same way for every row.

The runner steps the algorithm one ``dt`` at a time, gives it the reference of the step and
its preview (oracle: the true future; hold: the present value held), times ``step()`` alone
with ``perf_counter_ns``, checks the command, applies it to the shared platform model and,
at the end, scores the run with the shared vestibular model and metrics.
"""

from __future__ import annotations

import math
import numbers
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mcabench.constants import DEFAULT_DT, GRAVITY
from mcabench.metrics import compute_metrics
from mcabench.platform import Platform, breach_mask
from mcabench.trajectory import Trajectory
from mcabench.types import (
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    PlatformCommand,
    PreviewMode,
    Scenario,
    Workspace,
)
from mcabench.vestibular import DEFAULT_PRESET, VestibularModel

Status = Literal["ok", "violated", "failed"]


@dataclass(frozen=True)
class RunConfig:
    """Settings shared by every row of a board.

    Attributes
    ----------
    dt : float
        Step length, s (scenarios are generated or resampled at it).
    workspace : Workspace
        Platform limits.
    vestibular : str
        Vestibular preset name (see :mod:`mcabench.vestibular`).
    g : float
        Gravity, m/s^2.
    warmup_steps : int
        Leading steps left out of the latency statistics (first calls pay for caches).
    """

    dt: float = DEFAULT_DT
    workspace: Workspace = field(default_factory=Workspace)
    vestibular: str = DEFAULT_PRESET
    g: float = GRAVITY
    warmup_steps: int = 10


class StepError(RuntimeError):
    """An algorithm misbehaved at step ``k`` (raised, or returned an invalid command)."""

    def __init__(self, k: int, message: str) -> None:
        super().__init__(f"step {k}: {message}")
        self.k = k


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
) -> CueingSetup:
    """The :class:`CueingSetup` the runner gives ``algorithm`` for ``scenario``."""
    config = config or RunConfig()
    if abs(scenario.dt - config.dt) > 1e-12:
        raise ValueError(
            f"scenario {scenario.name!r} has dt={scenario.dt}, the run needs {config.dt}"
        )
    n, mode = _preview_mode(algorithm, preview)
    return CueingSetup(
        dt=config.dt,
        workspace=config.workspace,
        vestibular=vestibular or VestibularModel(config.vestibular, config.dt),
        g=config.g,
        preview_steps=n,
        preview_mode=mode,
        seed=seed,
        n_steps=scenario.n_steps,
        run=scenario if mode == "whole-run" else None,
    )


def simulate(
    algorithm: CueingAlgorithm,
    scenario: Scenario,
    setup: CueingSetup,
    *,
    warmup_steps: int = 0,
    progress: Any = None,
) -> Trajectory:
    """Run ``algorithm`` through ``scenario`` in closed loop with the platform.

    ``progress``, when given, is an object whose ``value`` is set to the index of the step
    about to run (a shared-memory integer lets a supervisor name the step of a hang).

    Raises
    ------
    StepError
        If ``step`` raises or returns something that is not a finite
        :class:`PlatformCommand`; the error names the step.
    """
    n, dt = scenario.n_steps, setup.dt
    ref = np.column_stack((scenario.f_v, scenario.omega_v))
    m = setup.preview_steps
    if setup.preview_mode == "oracle":
        # Past the end of the scenario the last value is held.
        padded = np.vstack((ref, np.repeat(ref[-1:], m, axis=0)))
        padded.setflags(write=False)
    empty = np.zeros((0, 2))
    empty.setflags(write=False)

    f_list = scenario.f_v.tolist()
    w_list = scenario.omega_v.tolist()
    out = np.empty((5, n))  # y, v, a, phi, omega after each step
    latency = np.empty(n, dtype=np.int64)
    cpu = np.empty(n, dtype=np.int64)
    platform = Platform(dt)
    if progress is not None:
        progress.value = -1  # -1: in reset()
    algorithm.reset(setup=setup)
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns  # CPU time: what the step cost, preemption excluded
    for k in range(n):
        if m == 0:
            preview: NDArray[np.float64] = empty
        elif setup.preview_mode == "oracle":
            preview = padded[k + 1 : k + 1 + m]
        else:
            preview = np.broadcast_to(ref[k], (m, 2))
        inp = CueingInput(
            k=k, f_v=f_list[k], omega_v=w_list[k], preview=preview, platform=platform.state
        )
        if progress is not None:
            progress.value = k
        c0 = cpu_clock()
        t0 = clock()
        try:
            cmd = algorithm.step(inp)
        except Exception as exc:  # the algorithm's fault: report it with its step
            raise StepError(k, f"{type(exc).__name__}: {exc}") from exc
        t1 = clock()
        cpu[k] = cpu_clock() - c0
        latency[k] = t1 - t0
        if not isinstance(cmd, PlatformCommand):
            raise StepError(k, f"step() must return a PlatformCommand, got {type(cmd).__name__}")
        s = platform.apply(
            PlatformCommand(a=_as_float(cmd.a, "a", k), omega=_as_float(cmd.omega, "omega", k))
        )
        out[:, k] = (s.y, s.v, s.a, s.phi, s.omega)
    return Trajectory.of_run(
        scenario.f_v, scenario.omega_v, out, dt=dt, g=setup.g, latency_ns=latency,
        cpu_ns=cpu, warmup_steps=warmup_steps,
    )  # fmt: skip


@dataclass
class RunResult:
    """One row of a board: what ran, how it ended, its metrics and (in memory) its trajectory."""

    algorithm: str
    algorithm_version: str
    scenario: str
    scenario_hash: str
    seed: int
    preview: PreviewMode
    status: Status
    error: str | None = None
    metrics: dict[str, Any] | None = None
    config: dict[str, Any] = field(default_factory=dict)
    trajectory: Trajectory | None = None
    traceback: str | None = None
    key: str | None = None
    log: str | None = None
    trajectory_sha256: str | None = None

    def to_json(self) -> dict[str, Any]:
        """The results.json ``runs`` entry (schema 1)."""
        return {
            "algorithm": self.algorithm,
            "algorithm_version": self.algorithm_version,
            "config": self.config,
            "scenario": self.scenario,
            "scenario_hash": self.scenario_hash,
            "seed": self.seed,
            "preview": self.preview,
            "status": self.status,
            "error": self.error,
            "metrics": self.metrics,
            "key": self.key,
            "log": self.log,
            "trajectory_sha256": self.trajectory_sha256,
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> RunResult:
        """A row read back from results.json (no trajectory)."""
        return cls(
            algorithm=doc["algorithm"],
            algorithm_version=doc["algorithm_version"],
            scenario=doc["scenario"],
            scenario_hash=doc.get("scenario_hash", ""),
            seed=doc["seed"],
            preview=doc["preview"],
            status=doc["status"],
            error=doc.get("error"),
            metrics=doc.get("metrics"),
            config=doc.get("config") or {},
            key=doc.get("key"),
            log=doc.get("log"),
            trajectory_sha256=doc.get("trajectory_sha256"),
        )


def run(
    algorithm: CueingAlgorithm,
    scenario: Scenario,
    *,
    preview: PreviewMode = "oracle",
    config: RunConfig | None = None,
    seed: int = 0,
    progress: Any = None,
) -> RunResult:
    """Simulate and score one (algorithm, scenario, seed, preview) row.

    An algorithm that raises or returns an invalid command gives a ``failed`` row with the
    step and the reason; one that leaves the workspace gives a ``violated`` row, still scored.
    """
    config = config or RunConfig()
    vestibular = VestibularModel(config.vestibular, config.dt)
    setup = make_setup(
        algorithm, scenario, preview=preview, config=config, seed=seed, vestibular=vestibular
    )
    row = RunResult(
        algorithm=algorithm.id,
        algorithm_version=str(getattr(algorithm, "version", "1")),
        scenario=scenario.name,
        scenario_hash=scenario.content_hash(),
        seed=seed,
        preview=setup.preview_mode,
        status="ok",
        config=described(algorithm),
    )
    try:
        traj = simulate(
            algorithm, scenario, setup, warmup_steps=config.warmup_steps, progress=progress
        )
    except StepError as exc:
        row.status, row.error = "failed", str(exc)
        row.traceback = traceback.format_exc()
        return row
    row.trajectory = traj
    row.config = described(algorithm)  # after reset(): what the run actually used
    row.metrics = compute_metrics(traj, vestibular, config.workspace)
    counters = algorithm.run_metrics()
    if not isinstance(counters, dict):
        raise TypeError(f"{algorithm.id}.run_metrics() must return a dict, got {type(counters)}")
    for name, value in counters.items():
        if not isinstance(name, str):
            raise TypeError(f"{algorithm.id}.run_metrics() keys must be str, got {name!r}")
        if name in row.metrics:
            raise ValueError(f"{algorithm.id}.run_metrics() redefines the metric {name!r}")
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            raise TypeError(f"{algorithm.id}.run_metrics()[{name!r}] must be a number")
        # numpy scalars become Python numbers: results.json must be able to hold them
        number = int(value) if isinstance(value, numbers.Integral) else float(value)
        row.metrics[name] = number if math.isfinite(number) else None
    violations = row.metrics["workspace_violations"]
    if violations:
        row.status = "violated"
        row.error = describe_breach(traj, config.workspace)
    return row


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


def describe_breach(traj: Trajectory, workspace: Workspace) -> str:
    """One line: the first step outside the workspace, which limit, and the worst excess."""
    mask = breach_mask(traj.platform, workspace)
    first = int(np.argmax(mask))
    p = traj.platform
    limits = [
        ("y", p.y, workspace.y_max, "m"),
        ("phi", p.phi, workspace.phi_max, "rad"),
        ("v", p.v, workspace.v_max, "m/s"),
        ("a", p.a, workspace.a_max, "m/s^2"),
        ("omega", p.omega, workspace.omega_max, "rad/s"),
    ]
    parts, worst = [], []
    for name, signal, limit, unit in limits:
        if limit is None:
            continue
        excess = np.abs(signal) - limit
        if excess[first] > 0:
            parts.append(f"|{name}| = {abs(signal[first]):.4g} {unit} > {limit:.4g}")
        if excess.max() > 0:
            worst.append(f"{name} by {excess.max():.4g} {unit}")
    return (
        f"left the workspace at step {first} ({', '.join(parts)}); "
        f"{int(mask.sum())} steps outside, worst excess {', '.join(worst)}"
    )
