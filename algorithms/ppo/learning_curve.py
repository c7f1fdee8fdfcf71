"""A training run's log: ``progress.csv`` (one row per PPO update) and its learning curve.

Written by the training callback (:mod:`.callbacks`), read back by a resume and by the
export of a checkpoint (:mod:`.export`). numpy and matplotlib only: no torch needed.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mcabench.results import atomic_path

CSV_FIELDS = (
    "timesteps",
    "wall_s",
    "steps_per_s",
    "rollout_s",
    "update_s",
    "ep_rew_mean",
    "ep_len_mean",
    "episodes",
)
"""Columns of ``progress.csv``: environment steps so far, wall time of this process (s),
its steps per second, the last rollout's and update's seconds, the mean reward and length
of the last 100 episodes, and how many episodes those means are over."""

_COUNTS = ("timesteps", "episodes")


def read_progress(path: Path) -> list[dict[str, float]]:
    """The rows of a ``progress.csv`` (counts as ints, the rest as floats)."""
    with path.open() as fh:
        return [
            {k: int(v) if k in _COUNTS else float(v) for k, v in r.items()}
            for r in csv.DictReader(fh)
        ]


def write_rows(
    path: Path, rows: Sequence[dict[str, Any]], fields: tuple[str, ...] = CSV_FIELDS
) -> None:
    """Write ``rows`` as a CSV with the columns ``fields``, atomically (a reader never sees
    half a file)."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def plot_learning_curve(rows: Sequence[dict[str, float]], path: Path) -> None:
    """Mean episode reward (last 100 episodes) against environment steps, as a small PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["timesteps"] for r in rows], dtype=float)
    rew = np.array([r["ep_rew_mean"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=80)
    ax.plot(steps / 1e6, rew, lw=1.2)
    ax.set_xlabel("environment steps (millions)")
    ax.set_ylabel("mean episode reward")
    ax.set_yscale("symlog", linthresh=1000)
    ax.grid(alpha=0.3)
    ax.set_title("PPO on mcabench/LateralCueing-v0")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def curve_summary(rows: Sequence[dict[str, float]], points: int = 12) -> list[list[float]]:
    """A dozen (steps, mean episode reward) pairs spread over the run, for the record."""
    if not rows:
        return []
    idx = np.unique(np.linspace(0, len(rows) - 1, points).round().astype(int))
    return [[int(rows[i]["timesteps"]), round(rows[i]["ep_rew_mean"], 1)] for i in idx]
