"""The same matrix on a real local Ray instance and on local workers gives the same metrics."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mcabench.cli import main
from mcabench.metrics import TIMING_METRICS

pytest.importorskip("ray")

MATRIX = [
    "--algorithms", "classical-washout,no-motion",
    "--scenarios", "iso3888-1-dlc,lane-change-random", "--seeds", "2", "--no-plots",
]  # fmt: skip


def _without_latency(doc: dict[str, Any]) -> list[dict[str, Any]]:
    runs = []
    for r in doc["runs"]:
        metrics = {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS}
        # The trajectory file holds the step times too: its hash differs like they do.
        runs.append({**r, "metrics": metrics, "log": None, "trajectory_sha256": None})
    return runs


def test_ray_and_local_pool_give_identical_metrics(tmp_path: Path) -> None:
    assert main(["run", *MATRIX, "--jobs", "2", "--out", str(tmp_path / "local")]) == 0
    assert main(["run", *MATRIX, "--executor", "ray", "--jobs", "2",
                 "--out", str(tmp_path / "ray")]) == 0  # fmt: skip
    local = json.loads((tmp_path / "local" / "results.json").read_text())
    ray = json.loads((tmp_path / "ray" / "results.json").read_text())
    assert len(local["runs"]) == 6
    assert _without_latency(local) == _without_latency(ray)
    # The Ray rows' trajectories came back to the driver and were written there.
    assert len(list((tmp_path / "ray" / "trajectories").glob("*.npz"))) == 6


def test_ray_address_needs_the_ray_executor(capsys: Any) -> None:
    assert main(["run", "--ray-address", "127.0.0.1:6379"]) == 2
    assert "--ray-address needs --executor ray" in capsys.readouterr().err


EXECUTORS = ("local", "ray")


def test_ppo_seeds_on_ray_equal_local_processes(tmp_path: Path) -> None:
    """Training several PPO seeds uses the same executor: Ray tasks give the policies that
    local processes give."""
    pytest.importorskip("stable_baselines3")
    import numpy as np

    from mcabench.algorithms.ppo.policy import NumpyPolicy

    small = ["--timesteps", "256", "--n-envs", "2", "--n-steps", "128", "--batch-size", "64"]
    for executor in EXECUTORS:
        out = tmp_path / executor
        argv = [*small, "--seeds", "0,1", "--jobs", "2", "--executor", executor, "--out", str(out)]
        assert main(["train", "ppo", *argv]) == 0
    for s in (0, 1):
        a, b = (NumpyPolicy.load(tmp_path / e / f"seed{s}" / "policy.npz") for e in EXECUTORS)
        for (wa, ba), (wb, bb) in zip(a.weights, b.weights, strict=True):
            np.testing.assert_array_equal(wa, wb)
            np.testing.assert_array_equal(ba, bb)
