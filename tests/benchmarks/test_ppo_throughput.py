"""Training throughput of ``mcabench train ppo`` at the paper's settings.

With ``--benchmark-enable`` this runs two PPO updates of 2^18 samples each (batched env of
256 platforms x 1,024 steps, minibatch 2^11, 10 epochs, one torch thread) and records the
overall environment steps per second (rollout plus update) in ``extra_info``. In the normal
test run (benchmarks disabled) it runs one tiny update and checks the log it writes.

It runs at the paper's settings (SB3's plain ``MlpPolicy``) and with the training options
of each shipped row (``row_options.ROW_OPTIONS``). The same figure from the command line::

    mcabench train ppo --timesteps 786432 --out out/ppo-bench --no-progress [ROW OPTIONS]
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("stable_baselines3")

from mcabench.algorithms.ppo.cli import train_main
from mcabench.algorithms.ppo.row_options import ROW_OPTIONS

CONFIGURATIONS = {"paper-mlp": (), **ROW_OPTIONS}


@pytest.mark.parametrize("options", CONFIGURATIONS.values(), ids=CONFIGURATIONS.keys())
def test_training_throughput(benchmark: Any, tmp_path: Path, options: tuple[str, ...]) -> None:
    enabled = not benchmark.disabled
    if enabled:
        args = ["--timesteps", str(2 * 2**18)]
    else:
        args = ["--timesteps", "256", "--n-envs", "2", "--n-steps", "128", "--batch-size", "64"]
    out = tmp_path / "bench"
    argv = [*args, *options, "--out", str(out), "--no-progress", "--checkpoint-every", str(10**9)]
    status = benchmark.pedantic(train_main, args=(argv,), rounds=1, iterations=1)
    assert status == 0
    with (out / "progress.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert int(rows[-1]["timesteps"]) == (2 * 2**18 if enabled else 256)
    steps_per_s = float(rows[-1]["steps_per_s"])
    assert steps_per_s > 0
    benchmark.extra_info["steps_per_s"] = steps_per_s
    benchmark.extra_info["update_s"] = float(rows[-1]["update_s"])
    benchmark.extra_info["rollout_s"] = float(rows[-1]["rollout_s"])
