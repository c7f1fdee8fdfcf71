"""Choosing which weights of a training run to ship, on held-out episodes only.

PPO's weights keep changing after the reward curve flattens, and the last ones are not
always the ones that carry best to manoeuvres outside the training distribution. This
module scores every checkpoint of a run on *validation episodes*: episodes of the run's own
training MDP, drawn from seeds no training environment uses, run with the deterministic
policy. The rule that picks one checkpoint is fixed here, before any evaluation scenario
is looked at, so the leaderboard's scenarios (the ISO 3888-1 double lane change among
them) stay unseen by the choice.

The rule (:func:`select`):

1. *Reserve.* Keep the checkpoints that never reached the sway limit on the validation
   episodes and whose largest ``|y|`` stayed at or below ``(1 - reserve) * y_max``.
   Unseen manoeuvres can demand more than the training ones; a policy that already uses
   the whole workspace on the episodes it was trained for has nothing left for them.
2. *Return.* Of those, take the highest mean validation return (the paper's reward).
3. If no checkpoint keeps the reserve, fall back to those that never reached the limit,
   then to all; the result says which tier chose.

With ``--harsh-eligible`` the rule runs over the checkpoints below ``classical-washout`` on
the harsher validation manoeuvres (``board_scores.harsh_eligible``) where there are any, and
over all of them where there are none: the harsh filter of :func:`choose_seed`, applied to
every checkpoint instead of only to the one each seed's rule picked.

With ``--rank-by board-j`` step 2 takes the lowest mean board J on validation lane changes
(``board_scores.validation_scores``) instead of the highest return: the cost the board ranks
rows by, on episodes the board never runs.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .config import MDPConfig
from .policy import NumpyPolicy

VALIDATION_SEED = 20_000
"""First seed of the validation environments (environment ``i`` gets ``seed + i``).

Training environments of seed ``s`` are seeded ``s .. s + n_envs - 1`` (and resumes draw
``s + 1_000_003 k``), so a training run whose ``s + n_envs`` stays below 20,000 never
meets these episodes."""

VALIDATION_EPISODES = 128
"""Validation episodes per checkpoint (5 sections of 20 s each, about 1 s to score)."""

DEFAULT_RESERVE = 0.2
"""Share of the sway limit a chosen policy leaves unused on the validation episodes."""

RankBy = Literal["return", "board-j"]
"""What step 2 of the rule ranks by: the highest validation return, or the lowest board J
on validation lane changes."""

RANK_BY: tuple[RankBy, ...] = ("return", "board-j")
"""The choices of ``--rank-by``, the default first."""

TIERS = ("reserve", "inside", "any")
"""Which rule of :func:`select` made the choice, strictest first."""


@dataclass(frozen=True)
class Validation:
    """One policy scored on the validation episodes.

    Attributes
    ----------
    checkpoint : str
        File name the policy came from.
    timesteps : int
        Training steps behind it.
    episodes : int
        Validation episodes run.
    mean_return : float
        Mean undiscounted episode return (the paper's reward, not the learner's scaled one).
    min_return : float
        Worst episode's return.
    terminations : int
        Episodes that ended at a workspace limit.
    max_abs_y : float
        Largest ``|y|`` over all episodes, m.
    y_max : float
        The MDP's sway limit, m.
    """

    checkpoint: str
    timesteps: int
    episodes: int
    mean_return: float
    min_return: float
    terminations: int
    max_abs_y: float
    y_max: float

    def keeps_reserve(self, reserve: float) -> bool:
        """No episode reached the limit and ``|y|`` stayed within ``(1 - reserve) y_max``."""
        return self.terminations == 0 and self.max_abs_y <= (1.0 - reserve) * self.y_max

    def to_row(self) -> dict[str, Any]:
        """A flat dict for the CSV and the policy record."""
        return asdict(self)


def first_episodes(
    act: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    mdp: MDPConfig,
    episodes: int,
    seed: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Run ``act`` on the first episode of ``episodes`` environments seeded ``seed + i``.

    ``act`` maps normalised observations, shape (episodes, 8), to actions in [-1, 1],
    shape (episodes, 2). Returns per episode: the undiscounted return, the largest ``|y|``
    (m) and whether it ended at a workspace limit. An environment that ended is reset by
    the VecEnv and ignored from then on.
    """
    from .vecenv import BatchedLateralCueing

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    venv = BatchedLateralCueing(episodes, mdp, seed=seed, split="validation")
    y_scale = float(mdp.obs_divisor[0])
    obs = np.asarray(venv.reset())
    returns = np.full(episodes, np.nan)
    max_abs_y = np.zeros(episodes)
    terminated = np.zeros(episodes, dtype=bool)
    while np.isnan(returns).any():
        step_obs, _, done, infos = venv.step(np.asarray(act(obs.astype(np.float64))))
        obs = np.asarray(step_obs)
        y_now = obs[:, 0].astype(np.float64) * y_scale
        for i in np.flatnonzero(done).tolist():
            # obs[i] already belongs to the next episode; the step's own state is here
            y_now[i] = float(infos[i]["terminal_observation"][0]) * y_scale
        running = np.isnan(returns)
        max_abs_y[running] = np.maximum(max_abs_y[running], np.abs(y_now[running]))
        for i in np.flatnonzero(done & running).tolist():
            returns[i] = infos[i]["episode"]["r"]
            terminated[i] = not infos[i]["TimeLimit.truncated"]
    return returns, max_abs_y, terminated


def validate(
    policy: NumpyPolicy,
    *,
    episodes: int = VALIDATION_EPISODES,
    seed: int = VALIDATION_SEED,
    checkpoint: str = "",
    timesteps: int | None = None,
) -> Validation:
    """Run ``policy``'s mean action on ``episodes`` validation episodes of its own MDP."""
    returns, max_abs_y, terminated = first_episodes(
        lambda obs: np.clip(policy.mean(obs), -1.0, 1.0), policy.mdp, episodes, seed
    )
    return Validation(
        checkpoint=checkpoint,
        timesteps=int(policy.meta.get("timesteps", 0) if timesteps is None else timesteps),
        episodes=episodes,
        mean_return=float(returns.mean()),
        min_return=float(returns.min()),
        terminations=int(terminated.sum()),
        max_abs_y=float(max_abs_y.max()),
        y_max=float(policy.mdp.y_max),
    )


def select(
    scores: Sequence[Validation],
    reserve: float = DEFAULT_RESERVE,
    eligible: Collection[str] | None = None,
    cost: Mapping[str, float] | None = None,
) -> tuple[Validation, str]:
    """The checkpoint the rule of this module picks, and the tier (:data:`TIERS`) that did.

    ``eligible``, where given, names the checkpoints the rule runs over (the harsh filter);
    where it names none of ``scores``, every checkpoint competes, as in :func:`choose_seed`.
    ``cost``, where given, maps each competing checkpoint's name to a cost (the board's J on
    validation lane changes), and the lowest wins instead of the highest return. Ties go to
    the earlier checkpoint (fewer steps).

    Raises
    ------
    ValueError
        When ``scores`` is empty, ``reserve`` is outside [0, 1), or ``cost`` lacks a
        competing checkpoint.
    """
    if not scores:
        raise ValueError("no checkpoints to choose from")
    if not 0.0 <= reserve < 1.0:
        raise ValueError(f"reserve must be in [0, 1), got {reserve}")
    names = set(eligible) if eligible is not None else set()
    pool = [s for s in scores if s.checkpoint in names] or list(scores)
    unscored = [s.checkpoint for s in pool if cost is not None and s.checkpoint not in cost]
    if unscored:
        raise ValueError(f"no cost for the competing checkpoints {', '.join(unscored)}")
    pools = (
        [s for s in pool if s.keeps_reserve(reserve)],
        [s for s in pool if s.terminations == 0],
        pool,
    )
    for tier, pool in zip(TIERS, pools, strict=True):
        if pool:
            if cost is not None:
                return min(pool, key=lambda s: (cost[s.checkpoint], s.timesteps)), tier
            return max(pool, key=lambda s: (s.mean_return, -s.timesteps)), tier
    raise AssertionError("unreachable: the last pool is all scores")


def run_checkpoints(run_dir: Path) -> list[Path]:
    """The SB3 checkpoints of a training run: ``checkpoints/ppo_<steps>.zip`` then
    ``final.zip``, in training order."""
    ckpt_dir = run_dir / "checkpoints"
    found = sorted(
        ckpt_dir.glob("ppo_*.zip") if ckpt_dir.is_dir() else [],
        key=lambda p: int(p.stem.split("_")[-1]) if p.stem.split("_")[-1].isdigit() else math.inf,
    )
    if (run_dir / "final.zip").is_file():
        found.append(run_dir / "final.zip")
    return found


def read_scores(path: Path) -> list[Validation]:
    """The rows of a ``validation.csv`` written by ``mcabench train ppo --select``."""
    # the annotations are strings (from __future__ import annotations)
    convert: dict[str, type] = {"str": str, "int": int, "float": float}
    kinds = {f.name: convert[str(f.type)] for f in fields(Validation)}
    with Path(path).open() as fh:
        rows = list(csv.DictReader(fh))
    return [Validation(**{k: kind(r[k]) for k, kind in kinds.items()}) for r in rows]


def choose_seed(
    chosen: dict[int, Validation],
    eligible: Collection[int] | None = None,
    cost: Mapping[int, float] | None = None,
) -> int:
    """Which seed of a configuration ships: the one whose chosen checkpoint (``--select``)
    has the highest mean validation return; ties go to the lower seed.

    ``chosen`` maps each seed to the validation scores of its chosen checkpoint (the
    ``"selection"`` entry of its ``policy.json``). ``eligible``, where given, restricts the
    choice to those seeds (``board_scores.harsh_eligible``: the validation manoeuvres), unless
    it holds none of them; then every seed competes. ``cost``, where given, maps every seed
    to its chosen checkpoint's cost (``--rank-by board-j``), and the lowest wins instead.
    The rules were fixed before the runs they chose from were scored
    (research/ppo/README.md)."""
    if not chosen:
        raise ValueError("no seeds to choose from")
    pool = sorted(set(chosen) & set(eligible)) if eligible is not None else []
    if cost is not None:
        missing = sorted(set(chosen) - set(cost))
        if missing:
            raise ValueError(f"no cost for seeds {missing}")
        return min(pool or sorted(chosen), key=lambda seed: (cost[seed], seed))
    return max(pool or sorted(chosen), key=lambda seed: (chosen[seed].mean_return, -seed))
