"""From a training run's SB3 checkpoints to the numpy policy the board runs.

:func:`export_checkpoint` writes ``policy.npz`` + ``policy.json`` from one checkpoint
(``mcabench train ppo --export``); :func:`select_checkpoint` scores every checkpoint of a
run on validation episodes and exports the one the fixed rule of :mod:`.selection` picks
(``--select``). SB3 is imported when they run, not with this module.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .config import MDPConfig
from .learning_curve import curve_summary, read_progress, write_rows
from .selection import DEFAULT_RESERVE, VALIDATION_EPISODES, VALIDATION_SEED, RankBy

if TYPE_CHECKING:
    from .cueing import ReferenceLimit

FINISHED_RUN_KEYS = ("timesteps", "wall_s_this_run", "steps_per_s_this_run", "resumed_from")
"""Entries of a finished run's ``policy.json`` that an export of one of its checkpoints
files under ``"training_run"``."""


def run_record(run_dir: Path) -> dict[str, Any]:
    """The training record of a run folder (``train.json``, updated by ``policy.json``)."""
    record: dict[str, Any] = {}
    for name in ("train.json", "policy.json"):
        if (run_dir / name).is_file():
            record.update(json.loads((run_dir / name).read_text()))
    return record


def _record_mdp(record: dict[str, Any]) -> MDPConfig:
    return MDPConfig.from_dict(record["mdp"]) if "mdp" in record else MDPConfig()


def export_checkpoint(
    checkpoint: Path,
    out: Path,
    command: str,
    *,
    run_dir: Path | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``out/policy.npz`` (+ ``policy.json``) from an SB3 checkpoint of a training.

    Parameters
    ----------
    checkpoint : Path
        The SB3 ``.zip``.
    out : Path
        Folder to write to.
    command : str
        The command line, recorded as ``"export_command"``.
    run_dir : Path, optional
        The training run's folder (default: the one the checkpoint is in, ``RUN/checkpoints/``
        or ``RUN/``): the record takes the training command and settings, the MDP included,
        from its ``policy.json`` or ``train.json``, and the curve up to the checkpoint from
        its ``progress.csv``.
    extra : dict, optional
        Entries added to the record last.

    Returns
    -------
    dict
        The record saved with the policy.
    """
    from stable_baselines3 import PPO

    from .policy import NumpyPolicy

    if run_dir is None:
        parent = checkpoint.parent
        run_dir = parent.parent if parent.name == "checkpoints" else parent
    model = PPO.load(checkpoint, device="cpu")
    record = run_record(run_dir)
    mdp = _record_mdp(record)
    obs_shape = model.observation_space.shape
    if obs_shape != (mdp.obs_dim,):
        raise ValueError(
            f"{checkpoint}: the model observes {obs_shape}, the MDP of {run_dir} "
            f"({'its record' if record else 'no record there: the default MDP'}) has "
            f"{mdp.obs_dim} entries; pass the run folder the checkpoint belongs to"
        )
    # What describes the process that wrote final.zip, not this checkpoint, is kept apart.
    # (A record that is itself an export already has it apart.)
    finished = {k: record.pop(k) for k in FINISHED_RUN_KEYS if k in record}
    if finished and "exported_from" not in record:
        record["training_run"] = finished
    rows: list[dict[str, float]] = []
    if (run_dir / "progress.csv").is_file():
        rows = [
            r
            for r in read_progress(run_dir / "progress.csv")
            if r["timesteps"] <= model.num_timesteps
        ]
    record.update(
        {
            "exported_from": checkpoint.name,
            "export_command": command,
            "timesteps": int(model.num_timesteps),
            "wall_s_total": round(rows[-1]["wall_s"], 1) if rows else None,
            "ep_rew_mean_final": rows[-1]["ep_rew_mean"] if rows else None,
            "reward_curve": curve_summary(rows),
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
    command: str,
    *,
    reserve: float = DEFAULT_RESERVE,
    episodes: int = VALIDATION_EPISODES,
    harsh: bool = False,
    reference_limit: ReferenceLimit = "none",
    rank_by: RankBy = "return",
) -> dict[str, Any]:
    """Score every checkpoint of ``run_dir`` on validation episodes, export the chosen one.

    Writes ``out/validation.csv`` (one row per checkpoint, in training order) and
    ``out/policy.npz`` / ``policy.json`` whose record gains a ``"selection"`` entry: the
    rule's settings, the tier that chose and the chosen checkpoint's scores. Prints one
    line per checkpoint as it is scored. With ``harsh`` every checkpoint is also run on
    the harsher validation manoeuvres behind the guard (``board_scores.harsh_eligible``,
    about 2 s each), the rule chooses among those below ``classical-washout`` where any
    are, and ``"selection"`` records each checkpoint's f RMSE there and which were
    eligible. With ``rank_by="board-j"`` each competing checkpoint is also run on
    ``episodes`` validation lane changes as the board runs it
    (``board_scores.validation_scores``, about 0.15 s an episode), the lowest mean J wins
    instead of the highest return, and ``"selection"`` records every such J and tilt-rate
    share; a checkpoint whose run leaves the workspace there has no J and ranks last.
    ``reference_limit`` (:class:`~.cueing.PPOConfig`'s) applies to those runs: the
    validation episodes lie inside the training envelope, where it changes nothing.

    Raises
    ------
    FileNotFoundError
        When ``run_dir`` holds no checkpoint.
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
    record = run_record(run_dir)
    mdp = _record_mdp(record)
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
    eligible: list[str] | None = None
    cost: dict[str, float] | None = None
    with tempfile.TemporaryDirectory() as tmp:
        scored_again = harsh or rank_by != "return"
        files = _exported(checkpoints, run_dir, command, Path(tmp)) if scored_again else {}
        if harsh:
            eligible, harsh_record = _harsh_checkpoints(files, reference_limit)
        if rank_by == "board-j":
            competing = [n for n in files if n in (eligible or ())] or list(files)
            board_j = _board_costs(files, competing, episodes, reference_limit)
            cost = {
                name: math.inf if row["mean_J"] is None else row["mean_J"]
                for name, row in board_j.items()
            }
    chosen, tier = select(scores, reserve, eligible, cost)
    out.mkdir(parents=True, exist_ok=True)
    fields = tuple(scores[0].to_row())
    write_rows(out / "validation.csv", [s.to_row() for s in scores], fields)
    selection: dict[str, Any] = {
        "rule": "selection.py: keep |y| <= (1 - reserve) y_max with no limit reached, then "
        + (
            "the highest mean validation return"
            if cost is None
            else "the lowest mean board J on validation lane changes behind the guard "
            "(board_scores.validation_scores)"
        ),
        "run_dir": run_dir.name,
        "reserve": reserve,
        "validation_episodes": episodes,
        "validation_seed": VALIDATION_SEED,
        "tier": tier,
        "checkpoints_scored": len(scores),
        "chosen": chosen.to_row(),
    }
    if harsh:
        selection["rule"] += (
            ", over the checkpoints below classical-washout on the harsh validation manoeuvres "
            "behind the guard where any are (board_scores.harsh_eligible)"
        )
        selection["harsh"] = harsh_record
    if cost is not None:
        selection["rank_by"] = rank_by
        selection["board_j"] = board_j
    by_name = {path.name: path for path in checkpoints}
    return export_checkpoint(
        by_name[chosen.checkpoint], out, command, run_dir=run_dir, extra={"selection": selection}
    )


def _exported(checkpoints: list[Path], run_dir: Path, command: str, tmp: Path) -> dict[str, Path]:
    """Each checkpoint exported under ``tmp`` as the board loads it (the file, record and
    all): its name -> its ``policy.npz``."""
    files: dict[str, Path] = {}
    for path in checkpoints:
        export_checkpoint(path, tmp / path.stem, command, run_dir=run_dir)
        files[path.name] = tmp / path.stem / "policy.npz"
    return files


def _harsh_checkpoints(
    files: dict[str, Path], reference_limit: ReferenceLimit
) -> tuple[list[str], dict[str, Any]]:
    """The names of the exported checkpoints (``files``) below ``classical-washout`` on the
    harsher validation manoeuvres, and the record of every one's f RMSE there."""
    from .board_scores import harsh_eligible, washout_harsh_rmse

    washout = washout_harsh_rmse()
    eligible: list[str] = []
    f_rmse: dict[str, dict[str, float | None]] = {}
    for name, file in files.items():
        ok, rows = harsh_eligible(file, washout, reference_limit=reference_limit)
        f_rmse[name] = {r["scenario"]: r["sensed_f_y_rmse"] for r in rows}
        if ok:
            eligible.append(name)
        shown = "  ".join(f"{k} {v:.3f}" for k, v in f_rmse[name].items() if v is not None)
        print(f"{name:>22}  harsh: {shown}  {'eligible' if ok else '-'}")
    return eligible, {
        "washout_f_rmse": washout,
        "reference_limit": reference_limit,
        "eligible": eligible,
        "f_rmse": f_rmse,
    }


def _board_costs(
    files: dict[str, Path], names: list[str], episodes: int, reference_limit: ReferenceLimit
) -> dict[str, dict[str, Any]]:
    """The board's mean J and tilt-rate share of each named exported checkpoint on
    ``episodes`` validation lane changes, behind the guard (both None, with the error,
    where a run left the workspace)."""
    from .board_scores import validation_scores

    rows: dict[str, dict[str, Any]] = {}
    for name in names:
        try:
            scored = validation_scores(files[name], episodes, reference_limit)
        except RuntimeError as exc:  # a run left the workspace: no J, and the checkpoint last
            rows[name] = {"mean_J": None, "tilt_share": None, "error": str(exc)}
            print(f"{name:>22}  board J -  ({exc})")
            continue
        rows[name] = {"mean_J": scored["mean_J"], "tilt_share": scored["tilt_share"]}
        print(f"{name:>22}  board J {scored['mean_J']:.5f}  tilt {scored['tilt_share']:.4f}")
    return rows
