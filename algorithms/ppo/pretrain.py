"""Behaviour cloning of a teacher's actions into a PPO actor, before PPO trains it.

The actor of the SB3 model (its mean, the action the board runs) is fitted by least
squares to the actions of :mod:`.teacher` data; the critic and the log standard deviation
are left to PPO. DAgger rounds (:func:`pretrain`) then run the fitted student, let the
teacher label the states it reaches and refit on everything seen so far. The training saves the
result as its checkpoint of step 0 and trains on from there.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from mcabench.types import CueingAlgorithm, Workspace

from .config import MDPConfig
from .teacher import TeacherData, teacher_data

TeacherWorkspace = Literal["platform", "guard"]


@dataclass(frozen=True)
class CloningSettings:
    """How many teacher episodes each round adds and how the actor is fitted to them.

    Attributes
    ----------
    teacher_episodes : int
        Episodes of round 0, which the teacher drives (about 8,300 states each).
    rounds : int
        DAgger rounds after it; in each the student drives and the teacher labels.
    student_episodes : int
        Episodes per DAgger round (shorter while the student still reaches a limit).
    first_epochs, epochs : int
        Passes over the data of round 0, and over all data so far in each later round.
    first_learning_rate, learning_rate : float
        Adam's step size in round 0 and in the later rounds (each fit decays it linearly
        to 0; a later round starts from the weights of the one before).
    batch_size : int
        Samples per gradient step.
    teacher_workspace : {"platform", "guard"}
        The sway limit the teacher plans with: the platform's 1.2 m, or the MDP's guard
        limit (``MDPConfig.guard_y_max``, where the student's sway is cut), so that the
        teacher's plans stay inside what the student can do.
    """

    teacher_episodes: int = 48
    rounds: int = 2
    student_episodes: int = 24
    first_epochs: int = 20
    epochs: int = 8
    first_learning_rate: float = 1e-3
    learning_rate: float = 5e-4
    batch_size: int = 4096
    teacher_workspace: TeacherWorkspace = "platform"

    def __post_init__(self) -> None:
        for name in ("teacher_episodes", "student_episodes", "first_epochs", "epochs",
                     "batch_size"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"CloningSettings.{name} must be >= 1, got {getattr(self, name)}")
        if self.rounds < 0:
            raise ValueError(f"CloningSettings.rounds must be >= 0, got {self.rounds}")
        if self.teacher_workspace not in ("platform", "guard"):
            raise ValueError(
                "CloningSettings.teacher_workspace must be platform or guard, got "
                f"{self.teacher_workspace!r}"
            )

    def workspace(self, mdp: MDPConfig) -> Workspace:
        """The limits the teacher is told on ``mdp``."""
        if self.teacher_workspace == "guard" and mdp.guard_y_max is not None:
            return Workspace(y_max=mdp.guard_y_max)
        return Workspace()


def fit_actor(
    model: Any,
    data: TeacherData,
    *,
    epochs: int,
    learning_rate: float,
    batch_size: int,
    seed: int,
) -> list[float]:
    """Fit ``model``'s actor mean to ``data.action`` (mean squared error, in place), with
    Adam whose step decays linearly from ``learning_rate`` to 0.

    Returns the mean training loss of every epoch.
    """
    import torch

    policy = model.policy
    params = [p for p in policy.mlp_extractor.policy_net.parameters() if p.requires_grad]
    params += [p for p in policy.action_net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=learning_rate)
    obs = torch.as_tensor(data.obs, dtype=torch.float32)
    target = torch.as_tensor(data.action, dtype=torch.float32)
    n = len(obs)
    steps_per_epoch = max(1, -(-n // batch_size))
    total = epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1.0 - i / total)
    gen = torch.Generator().manual_seed(seed)
    losses: list[float] = []
    for _ in range(epochs):
        order = torch.randperm(n, generator=gen)
        epoch_loss = 0.0
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            mean = policy.action_net(policy.mlp_extractor.forward_actor(obs[idx]))
            loss = torch.nn.functional.mse_loss(mean, target[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            epoch_loss += loss.item() * len(idx)
        losses.append(epoch_loss / n)
    return losses


def student_of(model: Any, mdp: MDPConfig) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic actor of ``model`` as a numpy function (the board's arithmetic)."""
    from .policy import NumpyPolicy

    policy = NumpyPolicy.from_sb3(model, mdp, {})
    return policy.mean


def pretrain(
    model: Any,
    mdp: MDPConfig,
    make_teacher: Callable[[], CueingAlgorithm],
    settings: CloningSettings,
    seed: int,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Clone the teacher into ``model``'s actor: one teacher-driven round, then
    ``settings.rounds`` DAgger rounds on all data so far; returns one record per round.

    Episodes are those of data seed ``seed`` (:func:`.teacher.episode_rng`), numbered on
    from round to round, so no two rounds share one.
    """
    records: list[dict[str, Any]] = []
    data: TeacherData | None = None
    first = 0
    for r in range(settings.rounds + 1):
        t0 = time.perf_counter()
        count = settings.teacher_episodes if r == 0 else settings.student_episodes
        student = None if r == 0 else student_of(model, mdp)
        new = teacher_data(make_teacher, mdp, range(first, first + count), seed=seed,
                           student=student, workspace=settings.workspace(mdp))  # fmt: skip
        first += count
        data = new if data is None else TeacherData.concat([data, new])
        losses = fit_actor(
            model,
            data,
            epochs=settings.first_epochs if r == 0 else settings.epochs,
            learning_rate=settings.first_learning_rate if r == 0 else settings.learning_rate,
            batch_size=settings.batch_size,
            seed=seed + r,
        )
        rec: dict[str, Any] = {
            "round": r,
            "driver": "teacher" if r == 0 else "student",
            "episodes": new.episodes,
            "episodes_at_limit": new.ended_at_limit,
            "new_states": len(new.obs),
            "states": len(data.obs),
            "clipped_share": round(new.clipped, 6),
            "loss_first_epoch": losses[0],
            "loss_last_epoch": losses[-1],
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        log(
            f"cloning round {r} ({rec['driver']} drives): {len(new.obs)} new states, "
            f"{new.ended_at_limit} of {new.episodes} episodes at a limit, {len(data.obs)} "
            f"in all; loss {losses[0]:.4g} -> {losses[-1]:.4g}; {rec['wall_s']} s"
        )
        records.append(rec)
    return records
