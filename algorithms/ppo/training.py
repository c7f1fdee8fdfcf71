"""A PPO training of the lateral cueing policy: the model, the run, its resume, several seeds.

Scheidel et al. 2024: ``MlpPolicy`` with separate actor and critic MLPs of
2 x 64 ReLU, ``n_steps * n_envs = 2^18``, ``batch_size = 2^11``, ``gamma = 0.999``, every
other hyperparameter SB3's default (lr 3e-4, 10 epochs, GAE 0.95, clip 0.2, ent 0, vf 0.5,
max grad norm 0.5), 57 million steps.

A run writes into its folder (:attr:`TrainingRun.out`)::

    train.json         the settings, written when the run starts
    pretrain.log       with a teacher: each cloning round (the clone is checkpoints/ppo_0.zip)
    progress.csv       one row per PPO update (:mod:`.learning_curve`)
    learning_curve.png mean episode reward against steps
    checkpoints/       ppo_<steps>.zip every checkpoint_every steps (SB3 format, resumable)
    final.zip          the model at the end
    policy.npz         the actor exported for numpy inference (what the ``ppo`` algorithm
                       loads; copy it to algorithms/ppo/policy/ to ship it), and policy.json

:func:`train_seeds` runs several of them as jobs of :mod:`mcabench.executors`. torch,
gymnasium and SB3 (the ``rl`` extra) are imported when a training starts, not with this
module.
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from mcabench.executors import Job, JobFailed, Limits, Progress, make_executor

from .config import MDPConfig
from .pretrain import CloningSettings

PAPER_BATCH = 2**18
"""Samples per PPO update (n_steps * n_envs), the paper's "batch size"."""

PAPER_MINIBATCH = 2**11
"""SB3 ``batch_size`` (the paper's "mini-batch size")."""

PAPER_GAMMA = 0.999

PAPER_EPOCHS = 10
"""Passes over each rollout per update: SB3's default ``n_epochs``, which the paper keeps."""

PAPER_TIMESTEPS = 57_000_000

TRAINING_LIMITS = Limits(timeout_s=48 * 3600.0, memory_mb=4096.0)
"""Per-seed limits of :func:`train_seeds`. A paper-length training (57 M steps) took 34-51
min at 18,750-28,000 steps/s (research/ppo/README.md), so 48 h only catches a job that
hangs; a training at the paper's settings peaks at about 0.6 GiB resident."""

ExecutorName = Literal["process", "ray", "serial"]
Update = Literal["lean", "sb3"]
Actor = Literal["mlp", "odd", "odd-tanh"]
LrSchedule = Literal["constant", "linear"]

PAPER_LEARNING_RATE = 3e-4
"""SB3's default, which the paper keeps."""


class LinearSchedule:
    """SB3 learning-rate schedule ``initial * progress_remaining``: from ``initial`` at the
    start of a training to 0 at its target steps (a resumed run continues the same line,
    since SB3 counts progress against the total steps). A class, not a lambda, so that a
    checkpoint names what it holds.

    Held at 0 past the target: SB3 collects whole rollouts, so the last update of a run whose
    target is not a multiple of the rollout (8,000,000 steps in updates of 2^18 end at
    8,126,464) sees a negative progress, and the rate would turn negative: gradient ascent
    on the PPO loss, which Adam's normalised steps make a full-size step at every minibatch.
    """

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * max(progress_remaining, 0.0)

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial})"


@dataclass(frozen=True)
class TrainingRun:
    """The settings of one training (what ``mcabench train ppo`` parses its options into).

    Attributes
    ----------
    out : Path
        The run's folder.
    timesteps : int
        Environment steps to train to (a resume counts the checkpoint's steps in).
    seed : int
        Seed of PPO and of the environments (environment ``i`` gets ``seed + i``).
    mdp : MDPConfig
        The training MDP.
    n_envs : int
        Batched environments.
    n_steps : int or None
        Steps per environment per update; None: ``2^18 / n_envs``, the paper's batch.
    batch_size : int
        SB3's minibatch, samples.
    n_epochs : int
        Passes over each rollout per update (SB3's ``n_epochs``); the update's cost is
        proportional to it.
    gamma : float
        Discount factor.
    checkpoint_every : int
        Environment steps between checkpoints.
    resume : Path or None
        Checkpoint (.zip) to continue from.
    actor : {"mlp", "odd", "odd-tanh"}
        SB3's ``MlpPolicy`` (the paper's), the two-pass odd actor or the one-pass bias-free
        tanh odd actor (:mod:`.odd_policy`).
    lr_schedule : {"constant", "linear"}
        SB3's constant 3e-4 (the paper's) or a linear decay from 3e-4 to 0 at ``timesteps``.
    learning_rate : float
        The (initial) learning rate, 3e-4 by default (SB3's and the paper's).
    threads : int
        torch threads.
    update : {"lean", "sb3"}
        The PPO update loop: :mod:`.lean_ppo`'s or SB3's own ``train()``.
    norm_reward : bool
        Scale the learner's rewards by a running std of the return (SB3 ``VecNormalize``).
    log_std_init : float
        Initial log std of the action noise.
    teacher : str or None
        A registered cueing algorithm whose actions the actor is cloned from before PPO
        starts (:mod:`.pretrain`: behaviour cloning and DAgger rounds on the MDP's own
        episodes); the clone is saved as the run's checkpoint of step 0. None: PPO from
        the random initialisation (the paper).
    cloning : CloningSettings
        Episodes, rounds and fits of the cloning (with ``teacher``).
    progress_bar : bool
        Show a tqdm bar.
    command : str
        The command line recorded with the policy.
    """

    out: Path
    timesteps: int = PAPER_TIMESTEPS
    seed: int = 0
    mdp: MDPConfig = field(default_factory=MDPConfig)
    n_envs: int = 256
    n_steps: int | None = None
    batch_size: int = PAPER_MINIBATCH
    n_epochs: int = PAPER_EPOCHS
    gamma: float = PAPER_GAMMA
    checkpoint_every: int = 4_000_000
    resume: Path | None = None
    actor: Actor = "mlp"
    threads: int = 1
    update: Update = "lean"
    norm_reward: bool = True
    log_std_init: float = 0.0
    lr_schedule: LrSchedule = "constant"
    learning_rate: float = PAPER_LEARNING_RATE
    teacher: str | None = None
    cloning: CloningSettings = field(default_factory=CloningSettings)
    progress_bar: bool = True
    command: str = ""

    @property
    def rollout_steps(self) -> int:
        """Steps per environment per update (``n_steps`` or the paper's batch / n_envs)."""
        return self.n_steps or max(1, PAPER_BATCH // self.n_envs)


def make_model(
    venv: Any,
    *,
    n_steps: int,
    batch_size: int,
    gamma: float,
    seed: int,
    n_epochs: int = PAPER_EPOCHS,
    log_std_init: float = 0.0,
    actor: Actor = "mlp",
    update: str = "lean",
    lr_schedule: LrSchedule = "constant",
    learning_rate: float = PAPER_LEARNING_RATE,
) -> Any:
    """SB3 PPO with the paper's network and hyperparameters on ``venv``.

    ``actor="odd"`` swaps SB3's ``MlpPolicy`` for :class:`.odd_policy.OddActorCriticPolicy`
    (the same nets, the actor's mean made odd in the state), ``"odd-tanh"`` for
    :class:`.odd_policy.OddTanhActorCriticPolicy` (bias-free tanh actor, one pass).
    ``lr_schedule="linear"`` decays the learning rate from ``learning_rate`` to 0 over the
    training.
    ``update="lean"`` gives
    :class:`.lean_ppo.LeanPPO` with torch's fused Adam (one kernel for all parameters,
    SB3's ``eps=1e-5``); ``"sb3"`` SB3's ``PPO`` as it is.
    """
    import torch

    from .lean_ppo import lean_ppo_class

    policy: Any = "MlpPolicy"
    if actor == "odd":
        from .odd_policy import OddActorCriticPolicy

        policy = OddActorCriticPolicy
    elif actor == "odd-tanh":
        from .odd_policy import OddTanhActorCriticPolicy

        policy = OddTanhActorCriticPolicy
    elif actor != "mlp":
        raise ValueError(f"actor must be mlp, odd or odd-tanh, got {actor!r}")
    if not (math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
    rate: Any = learning_rate
    if lr_schedule == "linear":
        rate = LinearSchedule(learning_rate)
    elif lr_schedule != "constant":
        raise ValueError(f"lr_schedule must be constant or linear, got {lr_schedule!r}")
    optimizer: dict[str, Any] = {}
    if update == "lean":
        optimizer["optimizer_kwargs"] = {"eps": 1e-5, "fused": True}
    return lean_ppo_class(update)(
        policy,
        venv,
        learning_rate=rate,
        n_steps=n_steps,
        batch_size=batch_size,
        n_epochs=n_epochs,
        gamma=gamma,
        policy_kwargs={
            "net_arch": {"pi": [64, 64], "vf": [64, 64]},
            "activation_fn": torch.nn.ReLU,
            "log_std_init": log_std_init,
            **optimizer,
        },
        seed=seed,
        device="cpu",
        verbose=0,
    )


def _make_venv(run: TrainingRun, seed: int) -> Any:
    from .vecenv import BatchedLateralCueing

    venv = BatchedLateralCueing(run.n_envs, run.mdp, seed=seed)
    if run.norm_reward:
        from stable_baselines3.common.vec_env import VecNormalize

        # Rewards only: the observation scaling is fixed (MDPConfig.obs_scale) so that
        # numpy inference needs no running statistics.
        return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=run.gamma)
    return venv


def _resumed_model(run: TrainingRun, resume: Path) -> Any:
    """The model of checkpoint ``resume``, on fresh environments, with its reward scale."""
    from .lean_ppo import lean_ppo_class

    model = lean_ppo_class(run.update).load(resume, device="cpu")
    _check_resumed_update(run, model, resume)
    # Fresh episodes after a resume (the generators' states are not in the checkpoint).
    updates = model.num_timesteps // (run.rollout_steps * run.n_envs)
    venv_seed = run.seed + 1_000_003 * updates
    venv = _make_venv(run, venv_seed)
    stats = resume.with_suffix(".vecnormalize.pkl")
    if run.norm_reward and stats.is_file():
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize.load(str(stats), venv.venv)
    model.set_env(venv)
    model.set_random_seed(venv_seed)
    return model


def _check_resumed_update(run: TrainingRun, model: Any, resume: Path) -> None:
    """A resumed training keeps its checkpoint's update (SB3 saves it with the model): a
    command asking for another one is refused rather than silently ignored."""
    rate = model.learning_rate
    schedule = "linear" if isinstance(rate, LinearSchedule) else "constant"
    start = rate.initial if isinstance(rate, LinearSchedule) else rate
    asked = {"n_epochs": run.n_epochs, "batch_size": run.batch_size,
             "lr_schedule": run.lr_schedule, "learning_rate": run.learning_rate}  # fmt: skip
    saved = {"n_epochs": model.n_epochs, "batch_size": model.batch_size,
             "lr_schedule": schedule, "learning_rate": start}  # fmt: skip
    differ = [f"{k} {asked[k]!r} (checkpoint: {saved[k]!r})" for k in asked if asked[k] != saved[k]]
    if differ:
        raise ValueError(
            f"--resume {resume.name} continues that training's update; this command asks for "
            f"{', '.join(differ)}: give the options it was started with"
        )


def _clone_teacher(run: TrainingRun, model: Any) -> dict[str, Any]:
    """Pretrain ``model``'s actor on ``run.teacher``'s actions; save it as the run's
    checkpoint of step 0 (so that checkpoint selection can choose the clone itself);
    returns the record of the cloning."""
    from mcabench.registry import make_algorithm

    from .callbacks import checkpoint_path
    from .pretrain import pretrain

    teacher = run.teacher
    assert teacher is not None
    make_algorithm(teacher)  # an unknown id fails here, before any episode
    log_path = run.out / "pretrain.log"
    with log_path.open("w") as log_file:

        def log(line: str) -> None:
            print(line, file=log_file, flush=True)

        rounds = pretrain(
            model, run.mdp, lambda: make_algorithm(teacher), run.cloning, run.seed, log=log
        )
    path = checkpoint_path(run.out, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)  # a fresh model: num_timesteps is 0
    return {"id": teacher, "settings": asdict(run.cloning), "rounds": rounds}


def train(run: TrainingRun, progress: Progress | None = None) -> dict[str, Any]:
    """Run the training ``run``; returns the record saved with the policy.

    ``progress.value`` (an executor's job progress) follows the steps done.
    """
    import torch

    from .callbacks import TrainingLog
    from .learning_curve import curve_summary
    from .policy import NumpyPolicy

    torch.set_num_threads(run.threads)
    out = run.out
    out.mkdir(parents=True, exist_ok=True)
    if run.resume is not None:
        model = _resumed_model(run, run.resume)
    else:
        model = make_model(
            _make_venv(run, run.seed),
            n_steps=run.rollout_steps,
            batch_size=run.batch_size,
            n_epochs=run.n_epochs,
            gamma=run.gamma,
            seed=run.seed,
            log_std_init=run.log_std_init,
            actor=run.actor,
            update=run.update,
            lr_schedule=run.lr_schedule,
            learning_rate=run.learning_rate,
        )
    cloned = _clone_teacher(run, model) if run.teacher is not None else None
    remaining = max(0, run.timesteps - model.num_timesteps)
    start_steps = int(model.num_timesteps)
    start = {
        "command": run.command,
        "seed": run.seed,
        "mdp": run.mdp.to_dict(),
        "norm_reward": run.norm_reward,
        "log_std_init": run.log_std_init,
        "actor": run.actor,
        "update": run.update,
        "lr_schedule": run.lr_schedule,
        "learning_rate": run.learning_rate,
        "teacher": cloned,
    }
    (out / "train.json").write_text(json.dumps(start, indent=2) + "\n")
    log = TrainingLog(out, run.checkpoint_every, run.progress_bar, run.timesteps, progress)
    t0 = time.perf_counter()
    model.learn(total_timesteps=remaining, callback=log, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    model.save(out / "final.zip")
    rows = log.rows
    record = {
        **start,
        "timesteps": int(model.num_timesteps),
        "target_timesteps": int(run.timesteps),
        "wall_s_this_run": round(wall, 1),
        "wall_s_total": round(sum(r["update_s"] + r["rollout_s"] for r in rows), 1),
        # SB3 collects whole rollouts, so a run does more steps than asked when the target
        # is not a multiple of the rollout: the rate counts the steps done
        "steps_per_s_this_run": (
            round((model.num_timesteps - start_steps) / max(wall, 1e-9), 1) if remaining else None
        ),
        "resumed_from": str(run.resume) if run.resume else None,
        "n_envs": run.n_envs,
        "n_steps": model.n_steps,
        "batch_size": model.batch_size,
        "n_epochs": model.n_epochs,
        "gamma": model.gamma,
        "torch_threads": run.threads,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "ep_rew_mean_final": rows[-1]["ep_rew_mean"] if rows else None,
        "reward_curve": curve_summary(rows),
    }
    NumpyPolicy.from_sb3(model, run.mdp, record).save(out / "policy.npz")
    (out / "policy.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def train_job(run: TrainingRun, progress: Progress) -> dict[str, Any]:
    """:func:`train` as an executor's job function; returns the policy's record.

    An executor may run several jobs one after the other in one worker process: every
    training sets its own torch threads and seeds, so nothing carries over.
    """
    return train(run, progress)


def train_seeds(
    runs: Sequence[TrainingRun],
    *,
    executor: ExecutorName = "process",
    jobs: int = 1,
    ray_address: str | None = None,
    limits: Limits = TRAINING_LIMITS,
    on_result: Callable[[int, dict[str, Any] | JobFailed], None] | None = None,
) -> list[dict[str, Any] | JobFailed]:
    """Run the trainings ``runs`` as independent jobs on a :mod:`mcabench.executors` executor.

    Parameters
    ----------
    runs : sequence of TrainingRun
        One per seed, each with its own ``out``.
    executor : {"process", "ray", "serial"}
        ``jobs`` supervised local processes, Ray tasks (a local instance of ``jobs`` CPUs or
        the cluster at ``ray_address``; each job writes its folder where it runs) or this
        process, one after the other.
    limits : Limits
        Wall time and memory of one training.
    on_result : callable, optional
        ``on_result(index, result)`` as each training ends.

    Returns
    -------
    list
        Per run, in order: its policy record, or the :class:`~mcabench.executors.JobFailed`
        (its ``progress`` the steps the run had reached).
    """
    pool = make_executor(executor, jobs=jobs, limits=limits, ray_address=ray_address)
    return pool.map(train_job, [Job(run) for run in runs], on_result=on_result)


def evaluate(
    act: Any, *, n_envs: int = 8, seed: int = 10_000, mdp: MDPConfig | None = None
) -> float:
    """Mean reward of the first episode of ``n_envs`` seeded environments (paper units).

    Parameters
    ----------
    act : callable
        Maps normalised observations, shape (n_envs, 8), to actions in [-1, 1], (n_envs, 2).
    n_envs, seed : int
        Environment ``i`` is seeded ``seed + i``: the same episodes for every policy.
    mdp : MDPConfig, optional
        The MDP (the paper's by default).
    """
    from .selection import first_episodes

    returns, _, _ = first_episodes(act, mdp or MDPConfig(), n_envs, seed)
    return float(returns.mean())
