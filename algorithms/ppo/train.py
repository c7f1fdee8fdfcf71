"""``mcabench train ppo``: SB3 PPO on the batched lateral cueing env, with the paper's settings.

Scheidel et al. 2024 (REFERENCE.md §3): ``MlpPolicy`` with separate actor and critic MLPs of
2 x 64 ReLU, ``n_steps * n_envs = 2^18``, ``batch_size = 2^11``, ``gamma = 0.999``, every
other hyperparameter SB3's default (lr 3e-4, 10 epochs, GAE 0.95, clip 0.2, ent 0, vf 0.5,
max grad norm 0.5), 57 million steps.

Output folder (``--out``)::

    progress.csv       one row per PPO update: steps, wall time, throughput, episode reward
    learning_curve.png mean episode reward against steps
    checkpoints/       ppo_<steps>.zip every --checkpoint-every steps (SB3 format, resumable)
    final.zip          the model at the end
    policy.npz         the actor exported for numpy inference (what the ``ppo`` algorithm
                       loads; copy it to algorithms/ppo/policy/ to ship it)

With ``--seeds 0,1,2`` one policy is trained per seed, in ``OUT/seed<S>/``, as independent
jobs on the board's executors: ``--jobs N`` local processes, or ``--executor ray
[--ray-address ADDR]`` Ray tasks (each writes its folder where it runs, so a cluster needs
``--out`` on a shared file system). Each job is exactly the single-seed command recorded in
its ``policy.json``.

``--select RUN_DIR`` scores every checkpoint of a finished run on held-out validation
episodes of its training MDP and exports the one the fixed rule of :mod:`.selection` picks
to ``OUT/policy.npz``, with ``OUT/validation.csv`` (one row per checkpoint).

Needs the ``rl`` extra (torch, gymnasium, stable-baselines3, tqdm).
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mcabench.config import parse_seed_list

from .config import MDPConfig
from .selection import DEFAULT_RESERVE, VALIDATION_EPISODES, VALIDATION_SEED

PAPER_BATCH = 2**18
"""Samples per PPO update (n_steps * n_envs), the paper's "batch size"."""

PAPER_MINIBATCH = 2**11
"""SB3 ``batch_size`` (the paper's "mini-batch size")."""

PAPER_GAMMA = 0.999

PAPER_TIMESTEPS = 57_000_000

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


def build_parser() -> argparse.ArgumentParser:
    """The options of ``mcabench train ppo``."""
    p = argparse.ArgumentParser(
        prog="mcabench train ppo",
        description="Train the seed paper's PPO cueing policy (SB3) and export it for numpy.",
    )
    p.add_argument("--timesteps", type=int, default=PAPER_TIMESTEPS, help="total env steps")
    p.add_argument("--seed", type=int, default=0, help="seed of PPO and the environments")
    p.add_argument(
        "--seeds",
        type=parse_seed_list,
        default=None,
        metavar="LIST",
        help="train one policy per seed (e.g. 0,1,2 or 0-3) into OUT/seed<S>/, as parallel jobs",
    )
    p.add_argument(
        "--jobs", type=int, default=None, help="with --seeds: parallel jobs (default: cores)"
    )
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="with --seeds")
    p.add_argument("--ray-address", default=None, help="with --executor ray: a running cluster")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default out/ppo-train; with --select, RUN_DIR/selected)",
    )
    p.add_argument("--n-envs", type=int, default=256, help="batched environments")
    p.add_argument(
        "--n-steps", type=int, default=None, help="steps per env per update (default 2^18/n-envs)"
    )
    p.add_argument("--batch-size", type=int, default=PAPER_MINIBATCH, help="SB3 minibatch")
    p.add_argument("--gamma", type=float, default=PAPER_GAMMA)
    p.add_argument(
        "--checkpoint-every", type=int, default=4_000_000, help="steps between checkpoints"
    )
    p.add_argument("--resume", type=Path, default=None, help="checkpoint .zip to continue from")
    p.add_argument("--sensed-reward", action="store_true", help="reward on sensed signals")
    p.add_argument(
        "--amplitude-range",
        type=_amplitude_range,
        default=None,
        metavar="LO,HI",
        help="bounds of the lane changes' amplitude factor (default 0.3,1.0, the scenario's)",
    )
    p.add_argument(
        "--return-share",
        type=float,
        default=None,
        metavar="P",
        help="share of training sections that change lane and back (evasive; default 0)",
    )
    p.add_argument(
        "--y-max",
        type=float,
        default=None,
        metavar="M",
        help="sway limit of the training MDP, m (default 1.2, the platform's; less: a reserve)",
    )
    p.add_argument(
        "--odd-actor",
        action="store_true",
        help="train an actor that is odd by construction, mu(-s) = -mu(s) (odd_policy.py)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument(
        "--update",
        choices=("lean", "sb3"),
        default="lean",
        help="PPO update loop: lean (the same update, faster; lean_ppo.py) or SB3's own train()",
    )
    p.add_argument(
        "--norm-reward",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="scale rewards for the learner by a running std of the return (SB3 VecNormalize)",
    )
    p.add_argument(
        "--log-std-init", type=float, default=0.0, help="initial log std of the action noise"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="CHECKPOINT",
        help="only export CHECKPOINT (.zip) to OUT/policy.npz and exit",
    )
    p.add_argument(
        "--select",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="score every checkpoint of the finished run RUN_DIR on held-out validation "
        "episodes, export the one the fixed rule picks (selection.py) to OUT and exit",
    )
    p.add_argument(
        "--reserve",
        type=float,
        default=None,
        metavar="SHARE",
        help=f"with --select: share of the sway limit the chosen policy leaves unused on the "
        f"validation episodes (default {DEFAULT_RESERVE})",
    )
    p.add_argument(
        "--validation-episodes",
        type=int,
        default=None,
        metavar="N",
        help=f"with --select: episodes per checkpoint (default {VALIDATION_EPISODES})",
    )
    return p


def _amplitude_range(text: str) -> tuple[float, float]:
    """``--amplitude-range LO,HI`` as two floats with 0 <= LO <= HI."""
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}") from None
    if not 0 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"expected 0 <= LO <= HI, got {text!r}")
    return lo, hi


def _callbacks(out: Path, checkpoint_every: int, progress: bool, total: int) -> Any:
    """Callback: CSV log, learning curve, checkpoints and a tqdm bar (built lazily: SB3)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingLog(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict[str, float]] = []
            self._t_start = time.perf_counter()
            self._t_rollout_start = self._t_start
            self._t_rollout_end: float | None = None
            self._steps_start = 0
            self._next_checkpoint = 0
            self._bar: Any = None
            self._update_s = 0.0

        def _on_training_start(self) -> None:
            self._t_start = time.perf_counter()
            self._steps_start = self.model.num_timesteps
            self._next_checkpoint = (self._steps_start // checkpoint_every + 1) * checkpoint_every
            (out / "checkpoints").mkdir(parents=True, exist_ok=True)
            path = out / "progress.csv"
            if path.is_file():  # resuming: keep the rows of the earlier run
                self.rows = [r for r in _read_csv(path) if r["timesteps"] <= self._steps_start]
            if progress:
                from tqdm import tqdm

                self._bar = tqdm(
                    total=total, initial=self._steps_start, unit="step", unit_scale=True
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
            _write_csv(out / "progress.csv", self.rows)
            if self._bar is not None:
                self._bar.update(steps - self._bar.n)
                self._bar.set_postfix(rew=f"{row['ep_rew_mean']:.0f}", sps=row["steps_per_s"])
            if steps >= self._next_checkpoint:
                ckpt = out / "checkpoints" / f"ppo_{steps}.zip"
                self.model.save(ckpt)
                vn = self.model.get_vec_normalize_env()
                if vn is not None:  # the reward scale, for --resume
                    vn.save(str(ckpt.with_suffix(".vecnormalize.pkl")))
                self._next_checkpoint += checkpoint_every
                plot_learning_curve(self.rows, out / "learning_curve.png")

        def _on_training_end(self) -> None:
            now = time.perf_counter()
            if self._t_rollout_end is not None:
                self._update_s = now - self._t_rollout_end
            self._write_row(now)  # the last update has no next rollout
            plot_learning_curve(self.rows, out / "learning_curve.png")
            if self._bar is not None:
                self._bar.close()

    return TrainingLog()


def _read_csv(path: Path) -> list[dict[str, float]]:
    """The rows of a ``progress.csv`` (counts as ints, the rest as floats)."""
    with path.open() as fh:
        return [
            {k: int(v) if k in ("timesteps", "episodes") else float(v) for k, v in r.items()}
            for r in csv.DictReader(fh)
        ]


def _write_csv(
    path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...] = CSV_FIELDS
) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def plot_learning_curve(rows: list[dict[str, float]], path: Path) -> None:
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
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def make_model(
    venv: Any,
    *,
    n_steps: int,
    batch_size: int,
    gamma: float,
    seed: int,
    log_std_init: float = 0.0,
    odd_actor: bool = False,
    update: str = "lean",
) -> Any:
    """SB3 PPO with the paper's network and hyperparameters on ``venv``.

    ``odd_actor`` swaps SB3's ``MlpPolicy`` for :class:`.odd_policy.OddActorCriticPolicy`
    (the same nets, the actor's mean made odd in the state). ``update="lean"`` gives
    :class:`.lean_ppo.LeanPPO` with torch's fused Adam (one kernel for all parameters,
    SB3's ``eps=1e-5``); ``"sb3"`` SB3's ``PPO`` as it is.
    """
    import torch

    from .lean_ppo import lean_ppo_class

    policy: Any = "MlpPolicy"
    if odd_actor:
        from .odd_policy import OddActorCriticPolicy

        policy = OddActorCriticPolicy
    optimizer: dict[str, Any] = {}
    if update == "lean":
        optimizer["optimizer_kwargs"] = {"eps": 1e-5, "fused": True}
    return lean_ppo_class(update)(
        policy,
        venv,
        n_steps=n_steps,
        batch_size=batch_size,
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


def mdp_from_args(args: argparse.Namespace) -> MDPConfig:
    """The MDP of the command line: the paper's, with the options that change it."""
    changes: dict[str, Any] = {"sensed_reward": args.sensed_reward}
    if args.amplitude_range is not None:
        changes["amplitude_range"] = args.amplitude_range
    if args.y_max is not None:
        changes["y_max"] = args.y_max
    if args.return_share is not None:
        changes["return_share"] = args.return_share
    return MDPConfig(**changes)


def train(args: argparse.Namespace, argv: list[str]) -> dict[str, Any]:
    """Run the training of ``args``; returns the record saved with the policy."""
    import torch

    from .lean_ppo import lean_ppo_class
    from .policy import NumpyPolicy
    from .vecenv import BatchedLateralCueing

    torch.set_num_threads(args.threads)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    mdp = mdp_from_args(args)
    n_steps = args.n_steps or max(1, PAPER_BATCH // args.n_envs)
    venv_seed = args.seed

    def make_venv(seed: int) -> Any:
        venv = BatchedLateralCueing(args.n_envs, mdp, seed=seed)
        if args.norm_reward:
            from stable_baselines3.common.vec_env import VecNormalize

            # Rewards only: the observation scaling is fixed (MDPConfig.obs_scale) so that
            # numpy inference needs no running statistics.
            return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)
        return venv

    if args.resume is not None:
        model = lean_ppo_class(args.update).load(args.resume, device="cpu")
        # Fresh episodes after a resume (the generators' states are not in the checkpoint).
        venv_seed = args.seed + 1_000_003 * (model.num_timesteps // (n_steps * args.n_envs))
        venv = make_venv(venv_seed)
        stats = args.resume.with_suffix(".vecnormalize.pkl")
        if args.norm_reward and stats.is_file():
            from stable_baselines3.common.vec_env import VecNormalize

            venv = VecNormalize.load(str(stats), venv.venv)
        model.set_env(venv)
        model.set_random_seed(venv_seed)
    else:
        model = make_model(
            make_venv(venv_seed),
            n_steps=n_steps,
            batch_size=args.batch_size,
            gamma=args.gamma,
            seed=args.seed,
            log_std_init=args.log_std_init,
            odd_actor=args.odd_actor,
            update=args.update,
        )
    remaining = max(0, args.timesteps - model.num_timesteps)
    start = {
        "command": "mcabench train ppo " + shlex.join(argv),
        "seed": args.seed,
        "mdp": mdp.to_dict(),
        "norm_reward": args.norm_reward,
        "log_std_init": args.log_std_init,
        "actor": "odd" if args.odd_actor else "mlp",
        "update": args.update,
    }
    (out / "train.json").write_text(json.dumps(start, indent=2) + "\n")
    log = _callbacks(out, args.checkpoint_every, not args.no_progress, args.timesteps)
    t0 = time.perf_counter()
    model.learn(total_timesteps=remaining, callback=log, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    model.save(out / "final.zip")
    rows = log.rows
    done = model.num_timesteps
    record = {
        **start,
        "timesteps": int(done),
        "target_timesteps": int(args.timesteps),
        "wall_s_this_run": round(wall, 1),
        "wall_s_total": round(sum(r["update_s"] + r["rollout_s"] for r in rows), 1),
        "steps_per_s_this_run": round(remaining / max(wall, 1e-9), 1) if remaining else None,
        "resumed_from": str(args.resume) if args.resume else None,
        "n_envs": args.n_envs,
        "n_steps": model.n_steps,
        "batch_size": model.batch_size,
        "gamma": model.gamma,
        "torch_threads": args.threads,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "ep_rew_mean_final": rows[-1]["ep_rew_mean"] if rows else None,
        "reward_curve": _curve_summary(rows),
    }
    NumpyPolicy.from_sb3(model, mdp, record).save(out / "policy.npz")
    (out / "policy.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


_FAN_OUT_OPTIONS = ("--seeds", "--jobs", "--executor", "--ray-address", "--seed", "--out")


def seed_argv(argv: list[str], seed: int, out: Path) -> list[str]:
    """The single-seed command line of one job of ``--seeds``: ``argv`` without the
    fan-out options (and ``--seed``, ``--out``), then ``--seed S --out OUT/seed<S>``."""
    kept: list[str] = []
    skip = False
    for token in argv:
        if skip:
            skip = False
            continue
        name = token.split("=", 1)[0]
        if name in _FAN_OUT_OPTIONS:
            skip = "=" not in token
            continue
        kept.append(token)
    return [*kept, "--seed", str(seed), "--out", str(out / f"seed{seed}")]


def _train_job(argv: list[str]) -> int:
    return train_main(argv)


def train_seeds(args: argparse.Namespace, argv: list[str]) -> dict[int, int]:
    """Run one training per seed of ``args.seeds``; returns each seed's exit status."""
    import os

    jobs = args.jobs or os.cpu_count() or 1
    parallel = min(jobs, len(args.seeds)) > 1
    commands = {}
    for seed in args.seeds:
        sub = seed_argv(argv, seed, args.out)
        if parallel and "--no-progress" not in sub:
            sub.append("--no-progress")  # interleaved bars from several processes are noise
        commands[seed] = sub
    for seed, sub in commands.items():
        print(f"seed {seed}: mcabench train ppo {shlex.join(sub)}", file=sys.stderr)
    if args.executor == "ray":
        try:
            import ray
        except ImportError:
            raise ImportError(
                "--executor ray needs Ray: pip install -c constraints.txt -e '.[ray]'"
            ) from None
        started_here = not ray.is_initialized()
        if started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if args.ray_address:
                kwargs["address"] = args.ray_address
            else:
                kwargs["num_cpus"] = jobs
            ray.init(**kwargs)
        try:
            remote = ray.remote(max_retries=0, num_cpus=1)(_train_job)
            refs = {seed: remote.remote(sub) for seed, sub in commands.items()}
            return {seed: int(ray.get(ref)) for seed, ref in refs.items()}
        finally:
            if started_here:
                ray.shutdown()
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    # spawn: a fresh interpreter per job, so torch's thread settings are each job's own
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        futures = {seed: pool.submit(_train_job, sub) for seed, sub in commands.items()}
        return {seed: int(f.result()) for seed, f in futures.items()}


_FINISHED_RUN_KEYS = ("timesteps", "wall_s_this_run", "steps_per_s_this_run", "resumed_from")
"""Entries of a finished run's ``policy.json`` that an export of one of its checkpoints
files under ``"training_run"``."""


def _run_record(run_dir: Path) -> dict[str, Any]:
    """The training record of a run folder (``train.json``, updated by ``policy.json``)."""
    record: dict[str, Any] = {}
    for name in ("train.json", "policy.json"):
        if (run_dir / name).is_file():
            record.update(json.loads((run_dir / name).read_text()))
    return record


def export_checkpoint(
    checkpoint: Path,
    out: Path,
    argv: list[str],
    *,
    run_dir: Path | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``out/policy.npz`` (+ ``policy.json``) from an SB3 checkpoint of a training.

    The record takes the training command from ``policy.json`` or ``train.json`` of
    ``run_dir`` (default ``out``) when present, the curve from its ``progress.csv``, and
    ``extra`` on top.
    """
    from stable_baselines3 import PPO

    from .policy import NumpyPolicy

    run_dir = out if run_dir is None else run_dir
    model = PPO.load(checkpoint, device="cpu")
    record = _run_record(run_dir)
    # What describes the process that wrote final.zip, not this checkpoint, is kept apart.
    # (A record that is itself an export already has it apart.)
    finished = {k: record.pop(k) for k in _FINISHED_RUN_KEYS if k in record}
    if finished and "exported_from" not in record:
        record["training_run"] = finished
    rows: list[dict[str, float]] = []
    if (run_dir / "progress.csv").is_file():
        rows = [
            r for r in _read_csv(run_dir / "progress.csv") if r["timesteps"] <= model.num_timesteps
        ]
    mdp = MDPConfig.from_dict(record["mdp"]) if "mdp" in record else MDPConfig()
    record.update(
        {
            "exported_from": checkpoint.name,
            "export_command": "mcabench train ppo " + shlex.join(argv),
            "timesteps": int(model.num_timesteps),
            "wall_s_total": round(rows[-1]["wall_s"], 1) if rows else None,
            "ep_rew_mean_final": rows[-1]["ep_rew_mean"] if rows else None,
            "reward_curve": _curve_summary(rows),
            **(extra or {}),
        }
    )
    out.mkdir(parents=True, exist_ok=True)
    NumpyPolicy.from_sb3(model, mdp, record).save(out / "policy.npz")
    (out / "policy.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def select_checkpoint(
    run_dir: Path,
    out: Path,
    argv: list[str],
    *,
    reserve: float = DEFAULT_RESERVE,
    episodes: int = VALIDATION_EPISODES,
) -> dict[str, Any]:
    """Score every checkpoint of ``run_dir`` on validation episodes, export the chosen one.

    Writes ``out/validation.csv`` (one row per checkpoint, in training order) and
    ``out/policy.npz`` / ``policy.json`` whose record gains a ``"selection"`` entry: the
    rule's settings, the tier that chose and the chosen checkpoint's scores.
    """
    from stable_baselines3 import PPO

    from .policy import NumpyPolicy
    from .selection import Validation, run_checkpoints, select, validate

    checkpoints = run_checkpoints(run_dir)
    if not checkpoints:
        raise FileNotFoundError(
            f"{run_dir}: no checkpoints/ppo_<steps>.zip or final.zip; is it a training run's "
            "--out folder?"
        )
    record = _run_record(run_dir)
    mdp = MDPConfig.from_dict(record["mdp"]) if "mdp" in record else MDPConfig()
    scores: list[Validation] = []
    for path in checkpoints:
        model = PPO.load(path, device="cpu")
        policy = NumpyPolicy.from_sb3(model, mdp, {"actor": record.get("actor", "mlp")})
        score = validate(
            policy, episodes=episodes, checkpoint=path.name, timesteps=model.num_timesteps
        )
        scores.append(score)
        print(
            f"{path.name:>22}  {score.timesteps:>10}  return {score.mean_return:9.1f}  "
            f"max|y| {score.max_abs_y:.3f} m  at limit {score.terminations}"
        )
    chosen, tier = select(scores, reserve)
    out.mkdir(parents=True, exist_ok=True)
    fields = tuple(scores[0].to_row())
    _write_csv(out / "validation.csv", [s.to_row() for s in scores], fields)
    selection = {
        "rule": "selection.py: keep |y| <= (1 - reserve) y_max with no limit reached, "
        "then the highest mean validation return",
        "run_dir": run_dir.name,
        "reserve": reserve,
        "validation_episodes": episodes,
        "validation_seed": VALIDATION_SEED,
        "tier": tier,
        "checkpoints_scored": len(scores),
        "chosen": chosen.to_row(),
    }
    by_name = {path.name: path for path in checkpoints}
    return export_checkpoint(
        by_name[chosen.checkpoint],
        out,
        argv,
        run_dir=run_dir,
        extra={"selection": selection},
    )


def _curve_summary(rows: list[dict[str, float]], points: int = 12) -> list[list[float]]:
    """A dozen (steps, mean episode reward) pairs spread over the run."""
    if not rows:
        return []
    idx = np.unique(np.linspace(0, len(rows) - 1, points).round().astype(int))
    return [[int(rows[i]["timesteps"]), round(rows[i]["ep_rew_mean"], 1)] for i in idx]


def train_main(argv: list[str]) -> int:
    """Entry point of ``mcabench train ppo ARGS``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    if args.out is None:
        args.out = Path("out/ppo-train") if args.select is None else args.select / "selected"
    if args.timesteps < 1 or args.n_envs < 1 or args.checkpoint_every < 1 or args.threads < 1:
        parser.print_usage(sys.stderr)
        print("mcabench train ppo: counts must be positive", file=sys.stderr)
        return 2
    try:
        mdp_from_args(args)
    except ValueError as exc:
        parser.print_usage(sys.stderr)
        print(f"mcabench train ppo: {exc}", file=sys.stderr)
        return 2
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("mcabench train ppo needs the rl extra: pip install 'mcabench[rl]'", file=sys.stderr)
        return 2
    fan_out = args.jobs is not None or args.executor != "local" or args.ray_address
    if args.seeds is None and fan_out:
        parser.print_usage(sys.stderr)
        print(
            "mcabench train ppo: --jobs, --executor and --ray-address need --seeds", file=sys.stderr
        )
        return 2
    if args.seeds is not None:
        if args.export is not None or args.resume is not None or args.select is not None:
            print("mcabench train ppo: --seeds cannot be combined with --export, --resume "
                  "or --select",
                  file=sys.stderr)  # fmt: skip
            return 2
        if args.jobs is not None and args.jobs < 1:
            print("mcabench train ppo: --jobs must be positive", file=sys.stderr)
            return 2
        status = train_seeds(args, argv)
        for seed, code in status.items():
            state = "ok" if code == 0 else f"failed (exit {code})"
            print(f"seed {seed}: {state}; {args.out / f'seed{seed}' / 'policy.npz'}")
        return 0 if all(code == 0 for code in status.values()) else 1
    with_select = args.reserve is not None or args.validation_episodes is not None
    if args.select is None and with_select:
        parser.print_usage(sys.stderr)
        print("mcabench train ppo: --reserve and --validation-episodes need --select",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.select is not None:
        reserve = DEFAULT_RESERVE if args.reserve is None else args.reserve
        episodes = args.validation_episodes or VALIDATION_EPISODES
        if (
            not 0.0 <= reserve < 1.0
            or episodes < 1
            or args.validation_episodes == 0
            or args.export is not None
            or args.out.resolve() == args.select.resolve()
        ):
            parser.print_usage(sys.stderr)
            print("mcabench train ppo: --select takes --reserve in [0, 1), a positive "
                  "--validation-episodes, no --export, and an --out other than RUN_DIR "
                  "(whose policy.npz is the run's final one)", file=sys.stderr)  # fmt: skip
            return 2
        try:
            record = select_checkpoint(
                args.select, args.out, argv, reserve=reserve, episodes=episodes
            )
        except FileNotFoundError as exc:
            print(f"mcabench train ppo: {exc}", file=sys.stderr)
            return 2
        sel = record["selection"]
        print(
            f"chose {sel['chosen']['checkpoint']} ({record['timesteps']} steps, tier "
            f"{sel['tier']}); policy: {args.out / 'policy.npz'}"
        )
        return 0
    if args.export is not None:
        record = export_checkpoint(args.export, args.out, argv)
        print(f"exported {record['timesteps']} steps to {args.out / 'policy.npz'}")
        return 0
    record = train(args, argv)
    print(
        f"trained {record['timesteps']} steps in {record['wall_s_this_run']} s "
        f"({record['steps_per_s_this_run']} steps/s); policy: {args.out / 'policy.npz'}"
    )
    return 0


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
