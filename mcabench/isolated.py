"""One row with the algorithm in its own process: the board's way of running a row.

The trusted side (this module, in the board's worker) owns the scenario, the platform
integration, the step timing and the scoring. The algorithm's process
(:mod:`mcabench.sandbox`) receives one step's input at a time, with exactly the preview
rows it declared, and returns one command. It never sees the scenario's name, its seed or
its future beyond its preview (an algorithm that declares ``sees_whole_run`` gets the whole
run, and its row says ``whole-run``).
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from mcabench.metrics import compute_metrics
from mcabench.platform import advance
from mcabench.results import run_config_json
from mcabench.runner import RunConfig, RunResult, describe_breach
from mcabench.sandbox import AlgorithmProcess, Declaration, SandboxError
from mcabench.sandbox.client import setup_document
from mcabench.sandbox.protocol import STEP
from mcabench.trajectory import Trajectory
from mcabench.types import PreviewMode, Scenario
from mcabench.vestibular import VestibularModel


def preview_mode(decl: Declaration, requested: PreviewMode) -> PreviewMode:
    """The preview a row of ``decl`` runs with when the board asks for ``requested``."""
    if decl.sees_whole_run:
        return "whole-run"
    if decl.preview_steps == 0:
        return "none"
    if requested in ("none", "whole-run"):
        raise ValueError(
            f"{decl.id} wants {decl.preview_steps} preview steps: choose preview oracle or hold"
        )
    return requested


def algorithm_seed(seed: int, algorithm_id: str) -> int:
    """The seed an algorithm gets for its own randomness: derived from the row's seed, so
    that it does not name the seed the scenario was generated with."""
    digest = hashlib.sha256(f"{algorithm_id}\0{seed}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def check_counters(algorithm_id: str, counters: dict[str, Any]) -> dict[str, int | float | None]:
    """An algorithm's ``run_metrics()`` as plain numbers; ValueError when one is not."""
    out: dict[str, int | float | None] = {}
    from mcabench.metrics import METRIC_NAMES

    for name, value in counters.items():
        if name in METRIC_NAMES:
            raise ValueError(f"{algorithm_id}.run_metrics() redefines the metric {name!r}")
        if value is None:
            out[name] = None
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{algorithm_id}.run_metrics()[{name!r}] must be a number")
        out[name] = value
    return out


def run_isolated(
    proc: AlgorithmProcess,
    scenario: Scenario,
    *,
    preview: PreviewMode,
    config: RunConfig,
    seed: int,
    progress: Any = None,
) -> RunResult:
    """Run and score one row with the algorithm of ``proc`` (declared, not yet reset).

    An algorithm that fails (raises, sends bad data, dies, hangs, grows past its memory)
    gives a ``failed`` row with the step and the reason; one that leaves the workspace
    gives a ``violated`` row, still scored. ``proc`` is closed at the end.
    """
    decl = proc.declaration
    mode = preview_mode(decl, preview)
    row = RunResult(
        algorithm=decl.id,
        algorithm_version=decl.version,
        scenario=scenario.name,
        scenario_hash=scenario.content_hash(),
        seed=seed,
        preview=mode,
        status="ok",
        config=decl.describe,
    )
    if abs(scenario.dt - config.dt) > 1e-12:
        raise ValueError(
            f"scenario {scenario.name!r} has dt={scenario.dt}, the run needs {config.dt}"
        )
    m = decl.preview_steps if mode in ("oracle", "hold") else 0
    setup = setup_document(
        dt=config.dt,
        workspace=run_config_json(config)["workspace"],
        vestibular=config.vestibular,
        g=config.g,
        preview_steps=m,
        preview_mode=mode,
        seed=algorithm_seed(seed, decl.id),
        n_steps=scenario.n_steps,
        run=scenario if mode == "whole-run" else None,
    )
    try:
        if progress is not None:
            progress.value = -1
        proc.reset(setup)
        traj = _simulate(proc, scenario, m, mode, config, progress)
        described, counters = proc.finish()
    except SandboxError as exc:
        row.status, row.error, row.traceback = "failed", str(exc), exc.traceback
        return row
    finally:
        proc.close()
    row.trajectory = traj
    row.config = described  # after the run: what it actually used
    vestibular = VestibularModel(config.vestibular, config.dt)
    row.metrics = compute_metrics(traj, vestibular, config.workspace)
    try:
        row.metrics.update(check_counters(decl.id, counters))
    except ValueError as exc:
        row.status, row.error, row.metrics = "failed", str(exc), None
        return row
    if row.metrics["workspace_violations"]:
        row.status = "violated"
        row.error = describe_breach(traj, config.workspace)
    return row


def _simulate(
    proc: AlgorithmProcess,
    scenario: Scenario,
    m: int,
    mode: PreviewMode,
    config: RunConfig,
    progress: Any,
) -> Trajectory:
    n, dt = scenario.n_steps, config.dt
    ref = np.column_stack((scenario.f_v, scenario.omega_v))
    if mode == "oracle":
        # Past the end of the scenario the last value is held.
        padded = np.ascontiguousarray(np.vstack((ref, np.repeat(ref[-1:], m, axis=0))))
    f_list, w_list = scenario.f_v.tolist(), scenario.omega_v.tolist()
    out = np.empty((5, n))
    latency = np.empty(n, dtype=np.int64)
    self_ns = np.empty(n, dtype=np.int64)
    cpu_marks = np.empty(n + 1, dtype=np.int64)
    state = (0.0, 0.0, 0.0, 0.0, 0.0)
    pack = STEP.pack
    for k in range(n):
        if m == 0:
            tail = b""
        elif mode == "oracle":
            tail = padded[k + 1 : k + 1 + m].tobytes()  # sliced per step: n x m rows is MBs
        else:
            tail = ref[k].tobytes() * m
        if progress is not None:
            progress.value = k
        # CPU time is read before each step is sent, when the algorithm waits for input:
        # the kernel's count of a waiting thread is up to date.
        cpu_marks[k] = proc.cpu_ns()
        a, omega, latency[k], self_ns[k] = proc.step(
            pack(k, f_list[k], w_list[k], *state) + tail, k
        )
        y, v, phi = advance(state[0], state[1], state[3], a, omega, dt)
        state = (y, v, a, phi, omega)
        out[:, k] = state
    cpu_marks[n] = proc.cpu_ns()
    cpu = None if (cpu_marks < 0).any() else np.diff(cpu_marks)
    return Trajectory.of_run(
        scenario.f_v, scenario.omega_v, out, dt=dt, g=config.g, latency_ns=latency,
        cpu_ns=cpu, self_ns=self_ns, warmup_steps=config.warmup_steps,
    )  # fmt: skip
