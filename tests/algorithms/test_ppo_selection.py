"""Choosing a training run's checkpoint on validation episodes, and exporting it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mcabench.algorithms.ppo.policy import DEFAULT_POLICY, NumpyPolicy

gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from mcabench.algorithms.ppo.env import LateralCueingEnv  # noqa: E402


def _oracle_validation(policy: NumpyPolicy, episodes: int, seed: int) -> tuple[list, float, int]:
    """Returns, largest |y| and limit hits of the first episode of Gymnasium envs seeded
    ``seed + i``, stepped one by one with the platform state read from the env itself."""
    returns, max_y, hits = [], 0.0, 0
    for i in range(episodes):
        env = LateralCueingEnv(policy.mdp)
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            act = np.clip(policy.mean(obs.astype(np.float64)), -1.0, 1.0)
            obs, r, term, trunc, _ = env.step(act.astype(np.float32))
            total += float(r)
            max_y = max(max_y, abs(float(env._state[0])))
            hits += int(term)
            done = term or trunc
        returns.append(total)
    return returns, max_y, hits


@pytest.mark.parametrize("y_max", [1.2, 0.3], ids=["inside", "at-limit"])
def test_validation_equals_single_env_rollouts(y_max: float) -> None:
    """The batched validation against one Gymnasium env per episode; with a 0.3 m limit
    the shipped policy runs into it, so terminations and their |y| are checked too."""
    from dataclasses import replace

    from mcabench.algorithms.ppo.selection import validate

    shipped = NumpyPolicy.load(DEFAULT_POLICY)
    # Without the guard it learnt with, so that the policy can reach a 0.3 m limit.
    mdp = replace(shipped.mdp, n_sections=1, y_max=y_max, guard_y_max=None)
    policy = NumpyPolicy(shipped.weights, mdp, shipped.meta)
    score = validate(policy, episodes=3, seed=123, checkpoint="x.zip", timesteps=7)
    returns, max_y, hits = _oracle_validation(policy, 3, 123)
    assert score.mean_return == pytest.approx(np.mean(returns), rel=1e-5)
    assert score.min_return == pytest.approx(min(returns), rel=1e-5)
    assert score.max_abs_y == pytest.approx(max_y, abs=1e-6)
    assert score.terminations == hits
    assert (score.checkpoint, score.timesteps, score.episodes) == ("x.zip", 7, 3)
    if y_max < 1.0:
        assert hits >= 1 and score.max_abs_y >= y_max and not score.keeps_reserve(0.0)
    else:
        assert hits == 0 and 0.2 < score.max_abs_y < y_max


def test_select_rule_reserve_then_return() -> None:
    from mcabench.algorithms.ppo.selection import Validation, select

    def v(name: str, steps: int, ret: float, y: float, hits: int = 0) -> Validation:
        return Validation(name, steps, 8, ret, ret - 10, hits, y, 1.2)

    a, b = v("a", 1, 7000.0, 0.70), v("b", 2, 7100.0, 0.95)
    c, d = v("c", 3, 7200.0, 1.00), v("d", 4, 7300.0, 1.2, hits=1)
    assert select([a, b, c, d]) == (b, "reserve")  # 0.95 <= 0.8 * 1.2; 1.00 is not
    assert select([a, b, c, d], reserve=0.0) == (c, "reserve")
    assert select([c, d]) == (c, "inside")
    assert select([d]) == (d, "any")
    tie = v("e", 5, 7100.0, 0.5)
    assert select([tie, b]) == (b, "reserve")  # equal return: the earlier checkpoint
    # the harsh filter: the rule runs over the eligible checkpoints, tiers and all; where
    # it names none of them, over every checkpoint
    assert select([a, b, c, d], eligible={"a", "c"}) == (a, "reserve")
    assert select([a, b, c, d], eligible=["c", "d"]) == (c, "inside")
    assert select([a, b, c, d], eligible=["d"]) == (d, "any")
    assert (
        select([a, b, c, d], eligible=()) == select([a, b, c, d], eligible={"x"}) == (b, "reserve")
    )
    with pytest.raises(ValueError, match="no checkpoints"):
        select([])
    with pytest.raises(ValueError, match="reserve"):
        select([a], reserve=1.0)


def test_select_rule_ranks_by_cost_within_the_tiers() -> None:
    """``--rank-by board-j``: the tiers and the harsh filter as before, then the lowest cost
    (not the highest return); equal costs go to the earlier checkpoint."""
    from mcabench.algorithms.ppo.selection import Validation, select

    def v(name: str, steps: int, ret: float, y: float, hits: int = 0) -> Validation:
        return Validation(name, steps, 8, ret, ret - 10, hits, y, 1.2)

    a, b = v("a", 1, 7000.0, 0.70), v("b", 2, 7100.0, 0.95)
    c, d = v("c", 3, 7200.0, 1.00), v("d", 4, 7300.0, 1.2, hits=1)
    cost = {"a": 0.020, "b": 0.018, "c": 0.010, "d": 0.001}
    assert select([a, b, c, d]) == (b, "reserve")  # by return
    assert select([a, b, c, d], cost=cost) == (b, "reserve")  # c and d are out of the tier
    assert select([a, b, c, d], reserve=0.0, cost=cost) == (c, "reserve")
    assert select([c, d], cost=cost) == (c, "inside")  # d reached the limit
    assert select([a, b, c, d], eligible={"a", "c"}, cost=cost) == (a, "reserve")
    assert select([a, b], cost={"a": 0.02, "b": 0.02}) == (a, "reserve")  # tie: earlier
    # a cost is needed for every competing checkpoint, and only for those
    assert select([a, b, c, d], eligible={"a"}, cost={"a": 1.0}) == (a, "reserve")
    with pytest.raises(ValueError, match="no cost for the competing checkpoints b"):
        select([a, b], cost={"a": 0.02})


@pytest.mark.slow
def test_select_cli_scores_every_checkpoint_and_exports_the_choice(tmp_path: Path) -> None:
    import csv
    import json

    from mcabench.algorithms.ppo.cli import train_main
    from mcabench.algorithms.ppo.selection import DEFAULT_RESERVE, read_scores, select

    run = tmp_path / "run"
    args = ["--n-envs", "8", "--n-steps", "128", "--batch-size", "256", "--no-progress"]
    args += ["--checkpoint-every", "1024", "--timesteps", "3072", "--out", str(run)]
    assert train_main(args) == 0
    out = tmp_path / "chosen"
    sel = ["--select", str(run), "--validation-episodes", "2", "--out", str(out)]
    assert train_main(sel) == 0
    with (out / "validation.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    names = [r["checkpoint"] for r in rows]
    assert names == ["ppo_1024.zip", "ppo_2048.zip", "ppo_3072.zip", "final.zip"]
    record = json.loads((out / "policy.json").read_text())
    chosen = record["selection"]["chosen"]
    assert record["selection"]["checkpoints_scored"] == 4
    assert record["selection"]["validation_episodes"] == 2
    # The record's choice is the rule applied to the CSV's scores.
    scores = read_scores(out / "validation.csv")
    assert [v.checkpoint for v in scores] == names and scores[0].episodes == 2
    best, tier = select(scores, DEFAULT_RESERVE)
    assert (chosen["checkpoint"], record["selection"]["tier"]) == (best.checkpoint, tier)
    assert record["timesteps"] == chosen["timesteps"] == best.timesteps
    assert record["training_run"]["timesteps"] == 3072  # the run it came from, apart
    assert record["command"].startswith("mcabench train ppo --n-envs 8")
    # The exported weights are the chosen checkpoint's, as --export writes them.
    name = chosen["checkpoint"]
    source = run / name if name == "final.zip" else run / "checkpoints" / name
    assert train_main(["--export", str(source), "--out", str(tmp_path / "e")]) == 0
    for (w1, b1), (w2, b2) in zip(NumpyPolicy.load(out / "policy.npz").weights,
                                  NumpyPolicy.load(tmp_path / "e" / "policy.npz").weights,
                                  strict=True):  # fmt: skip
        np.testing.assert_array_equal(w1, w2)
        np.testing.assert_array_equal(b1, b2)
    assert train_main(["--reserve", "0.1"]) == 2
    assert train_main(["--harsh-eligible"]) == 2  # needs --select
    # --reference-limit applies to the harsh runs and the board J: it needs one of them
    assert train_main(["--select", str(run), "--reference-limit", "envelope"]) == 2
    assert train_main(["--select", str(run), "--reserve", "1.5"]) == 2
    assert train_main(["--select", str(run), "--validation-episodes", "0"]) == 2
    assert train_main(["--select", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert train_main(["--select", str(run), "--out", str(run)]) == 2  # the run's own policy
    assert train_main(["--select", str(run), "--validation-episodes", "1"]) == 0
    assert (run / "selected" / "validation.csv").is_file()  # the default --out


@pytest.mark.slow
def test_select_harsh_eligible_scores_every_checkpoint_on_the_harsh_manoeuvres(
    tmp_path: Path,
) -> None:
    """``--select --harsh-eligible``: every checkpoint's ISO 3888-2 and slalom f RMSE behind
    the guard is recorded, the eligible ones are those below the washout's on both, the
    choice is the rule over them, and the chosen one's recorded figures are those of the
    exported policy scored again (here with the reference clipped to the training
    envelope, as asked)."""
    import json

    from mcabench.algorithms.ppo.board_scores import HARSH, harsh_eligible
    from mcabench.algorithms.ppo.cli import train_main
    from mcabench.algorithms.ppo.selection import DEFAULT_RESERVE, read_scores, select

    run = tmp_path / "run"
    args = ["--n-envs", "8", "--n-steps", "128", "--batch-size", "256", "--no-progress"]
    args += ["--checkpoint-every", "1024", "--timesteps", "2048", "--out", str(run)]
    assert train_main(args) == 0
    out = tmp_path / "chosen"
    sel = ["--select", str(run), "--validation-episodes", "2", "--harsh-eligible"]
    sel += ["--reference-limit", "envelope"]
    assert train_main([*sel, "--out", str(out)]) == 0
    selection = json.loads((out / "policy.json").read_text())["selection"]
    harsh = selection["harsh"]
    assert sorted(harsh["f_rmse"]) == ["final.zip", "ppo_1024.zip", "ppo_2048.zip"]
    washout = harsh["washout_f_rmse"]
    assert set(washout) == set(HARSH) and all(1.0 < v < 3.0 for v in washout.values())
    below = [
        name
        for name, rmse in harsh["f_rmse"].items()
        if all(rmse[k] is not None and rmse[k] < washout[k] for k in HARSH)
    ]
    assert sorted(harsh["eligible"]) == sorted(below)
    best, tier = select(read_scores(out / "validation.csv"), DEFAULT_RESERVE, harsh["eligible"])
    assert (selection["chosen"]["checkpoint"], selection["tier"]) == (best.checkpoint, tier)
    ok, rows = harsh_eligible(out / "policy.npz", washout, reference_limit="envelope")
    assert {r["scenario"]: r["sensed_f_y_rmse"] for r in rows} == harsh["f_rmse"][best.checkpoint]
    assert ok == (best.checkpoint in harsh["eligible"])
    assert harsh["reference_limit"] == "envelope"


@pytest.mark.slow
def test_select_rank_by_board_j_chooses_the_lowest_validation_j(tmp_path: Path) -> None:
    """``--select --rank-by board-j``: every checkpoint's board J and tilt share on the
    validation lane changes is recorded (none, with the error, where a run left the
    workspace: this tiny run's first two checkpoints roll out of it), the choice is the rule
    with those costs, the ones without a J last, and the chosen one's recorded J is that of
    the exported policy scored again."""
    import json
    import math

    from mcabench.algorithms.ppo.board_scores import validation_scores
    from mcabench.algorithms.ppo.cli import train_main
    from mcabench.algorithms.ppo.selection import DEFAULT_RESERVE, read_scores, select

    run = tmp_path / "run"
    args = ["--n-envs", "8", "--n-steps", "128", "--batch-size", "256", "--no-progress"]
    args += ["--checkpoint-every", "1024", "--timesteps", "3072", "--out", str(run)]
    assert train_main([*args, "--actor", "odd-tanh"]) == 0
    out = tmp_path / "chosen"
    sel = ["--select", str(run), "--validation-episodes", "2", "--rank-by", "board-j"]
    assert train_main([*sel, "--out", str(out)]) == 0
    selection = json.loads((out / "policy.json").read_text())["selection"]
    board_j = selection["board_j"]
    names = ["ppo_1024.zip", "ppo_2048.zip", "ppo_3072.zip", "final.zip"]
    assert sorted(board_j) == sorted(names) and selection["rank_by"] == "board-j"
    scored = {name: row for name, row in board_j.items() if row["mean_J"] is not None}
    assert 0 < len(scored) < len(names)  # both kinds are there
    assert all(row["mean_J"] > 0.0 and 0.0 <= row["tilt_share"] <= 1.0 for row in scored.values())
    assert all("left the workspace" in board_j[n]["error"] for n in set(names) - set(scored))
    cost = {
        name: math.inf if name not in scored else row["mean_J"] for name, row in board_j.items()
    }
    best, tier = select(read_scores(out / "validation.csv"), DEFAULT_RESERVE, cost=cost)
    assert (selection["chosen"]["checkpoint"], selection["tier"]) == (best.checkpoint, tier)
    assert "lowest mean board J" in selection["rule"]
    again = validation_scores(out / "policy.npz", 2)
    assert again["mean_J"] == board_j[best.checkpoint]["mean_J"]
    assert again["tilt_share"] == board_j[best.checkpoint]["tilt_share"]
    assert train_main(["--rank-by", "board-j"]) == 2  # needs --select
    assert train_main(["--select", str(run), "--rank-by", "j"]) == 2  # not a choice


def test_seed_rule_takes_the_highest_validation_return_and_the_lower_seed_on_ties() -> None:
    from mcabench.algorithms.ppo.selection import Validation, choose_seed

    def v(ret: float) -> Validation:
        return Validation("c.zip", 1, 64, ret, ret - 100.0, 0, 0.5, 1.2)

    assert choose_seed({0: v(7000.0), 1: v(7100.0), 2: v(6900.0)}) == 1
    assert choose_seed({3: v(7100.0), 1: v(7100.0), 4: v(7000.0)}) == 1
    with pytest.raises(ValueError, match="no seeds"):
        choose_seed({})
    # restricted to the eligible seeds; where none of them is there, every seed competes
    seeds = {0: v(7000.0), 1: v(7100.0), 2: v(6900.0)}
    assert choose_seed(seeds, eligible={0, 2}) == 0
    assert choose_seed(seeds, eligible=[2]) == 2
    assert choose_seed(seeds, eligible=()) == choose_seed(seeds, eligible={7}) == 1
    # by cost (--rank-by board-j): the lowest, within the eligible seeds; ties: lower seed
    cost = {0: 0.019, 1: 0.021, 2: 0.017}
    assert choose_seed(seeds, cost=cost) == 2
    assert choose_seed(seeds, eligible={0, 1}, cost=cost) == 0
    assert choose_seed(seeds, eligible={5}, cost=cost) == 2
    assert choose_seed(seeds, cost={0: 0.02, 1: 0.02, 2: 0.03}) == 0
    with pytest.raises(ValueError, match=r"no cost for seeds \[1\]"):
        choose_seed(seeds, cost={0: 0.02, 2: 0.03})
