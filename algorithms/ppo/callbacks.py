"""The training callback: the log of every update, checkpoints, the learning curve, a bar.

Imports SB3 (the ``rl`` extra); :mod:`.training` loads it only when a training starts.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from mcabench.executors import Progress

from .learning_curve import plot_learning_curve, read_progress, write_rows


def checkpoint_path(out: Path, steps: int) -> Path:
    """Where the checkpoint after ``steps`` environment steps goes: ``out/checkpoints/``."""
    return out / "checkpoints" / f"ppo_{steps}.zip"


class TrainingLog(BaseCallback):
    """One ``progress.csv`` row per PPO update, a checkpoint every ``checkpoint_every`` steps.

    A row is written when the next rollout starts (and at the end), so that it holds the
    rollout's and the update's seconds. On a resume the rows of the earlier run up to the
    checkpoint's step are kept. With each checkpoint goes the reward normaliser's state
    (``.vecnormalize.pkl``, what ``--resume`` needs) and a fresh ``learning_curve.png``.

    Parameters
    ----------
    out : Path
        The run's folder.
    checkpoint_every : int
        Environment steps between checkpoints.
    progress_bar : bool
        Show a tqdm bar of the steps, with the mean episode reward and steps per second.
    total : int
        Steps the run trains to (the bar's end).
    job_progress : Progress, optional
        Set to the steps done after every update: where an executor's job was when it
        failed.
    """

    def __init__(
        self,
        out: Path,
        checkpoint_every: int,
        progress_bar: bool,
        total: int,
        job_progress: Progress | None = None,
    ) -> None:
        super().__init__()
        self.out = out
        self.checkpoint_every = checkpoint_every
        self.progress_bar = progress_bar
        self.total = total
        self.job_progress = job_progress
        self.rows: list[dict[str, float]] = []
        self._t_start = time.perf_counter()
        self._t_rollout_start = self._t_start
        self._t_rollout_end: float | None = None
        self._steps_start = 0
        self._next_checkpoint = 0
        self._bar: Any = None
        self._rollout_s = 0.0
        self._update_s = 0.0

    def _on_training_start(self) -> None:
        self._t_start = time.perf_counter()
        self._steps_start = self.model.num_timesteps
        every = self.checkpoint_every
        self._next_checkpoint = (self._steps_start // every + 1) * every
        (self.out / "checkpoints").mkdir(parents=True, exist_ok=True)
        path = self.out / "progress.csv"
        if path.is_file():  # resuming: keep the rows of the earlier run
            self.rows = [r for r in read_progress(path) if r["timesteps"] <= self._steps_start]
        if self.progress_bar:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total, initial=self._steps_start, unit="step", unit_scale=True
            )

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._t_rollout_end is not None:
            self._update_s = now - self._t_rollout_end
            self._write_row(now)
        self._t_rollout_start = now

    def _on_rollout_end(self) -> None:
        self._rollout_s = time.perf_counter() - self._t_rollout_start
        self._t_rollout_end = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _write_row(self, now: float) -> None:
        ep = list(self.model.ep_info_buffer or [])
        steps = self.model.num_timesteps
        wall = now - self._t_start
        row = {
            "timesteps": steps,
            "wall_s": round(wall, 3),
            "steps_per_s": round((steps - self._steps_start) / max(wall, 1e-9), 1),
            "rollout_s": round(self._rollout_s, 3),
            "update_s": round(self._update_s, 3),
            "ep_rew_mean": float(np.mean([e["r"] for e in ep])) if ep else float("nan"),
            "ep_len_mean": float(np.mean([e["l"] for e in ep])) if ep else float("nan"),
            "episodes": len(ep),
        }
        self.rows.append(row)
        write_rows(self.out / "progress.csv", self.rows)
        if self.job_progress is not None:
            self.job_progress.value = int(steps)
        if self._bar is not None:
            self._bar.update(steps - self._bar.n)
            self._bar.set_postfix(rew=f"{row['ep_rew_mean']:.0f}", sps=row["steps_per_s"])
        if steps >= self._next_checkpoint:
            ckpt = checkpoint_path(self.out, steps)
            self.model.save(ckpt)
            vn = self.model.get_vec_normalize_env()
            if vn is not None:  # the reward scale, for --resume
                vn.save(str(ckpt.with_suffix(".vecnormalize.pkl")))
            self._next_checkpoint += self.checkpoint_every
            plot_learning_curve(self.rows, self.out / "learning_curve.png")

    def _on_training_end(self) -> None:
        now = time.perf_counter()
        if self._t_rollout_end is not None:
            self._update_s = now - self._t_rollout_end
        self._write_row(now)  # the last update has no next rollout
        plot_learning_curve(self.rows, self.out / "learning_curve.png")
        if self._bar is not None:
            self._bar.close()
