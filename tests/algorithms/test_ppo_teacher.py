"""The teacher data and the cloning that start a PPO actor from another algorithm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mcabench import Scenario
from mcabench.algorithms.ppo.config import MDPConfig
from mcabench.algorithms.ppo.mdp import episode_reference
from mcabench.algorithms.ppo.teacher import TeacherData, episode_rng, teacher_episode
from mcabench.registry import RegistryError, make_algorithm
from mcabench.runner import make_setup, simulate

pytest.importorskip("stable_baselines3")

from mcabench.algorithms.ppo.cli import parse_args
from mcabench.algorithms.ppo.pretrain import CloningSettings, fit_actor, pretrain
from mcabench.algorithms.ppo.training import TrainingRun, make_model, train
from mcabench.algorithms.ppo.vecenv import BatchedLateralCueing

# One 20 s section, a short preview and no guard; action scales wide enough that the
# washout's command changes are never clipped: the teacher's own run, step for step.
MDP = MDPConfig(n_sections=1, preview_offsets=(10, 20), da_max=1.0, domega_max=0.1)


def test_teacher_driven_episode_is_the_teachers_board_run() -> None:
    """Driven by its own labels, the platform follows the commands the teacher gives on
    the board for the same reference: the labels are exactly its command changes."""
    data = teacher_episode(make_algorithm("classical-washout"), MDP, episode_rng(3, 0))
    f_v, w_v = episode_reference(episode_rng(3, 0), MDP)
    scenario = Scenario("episode", MDP.dt, f_v, w_v)
    alg = make_algorithm("classical-washout")
    traj = simulate(alg, scenario, make_setup(alg, scenario, preview="oracle"))
    assert data.clipped == 0.0 and data.ended_at_limit == 0
    assert len(data.obs) == len(f_v)
    p = traj.platform
    np.testing.assert_allclose(MDP.da_max * np.cumsum(data.action[:, 0]), p.a, atol=1e-9)
    np.testing.assert_allclose(MDP.domega_max * np.cumsum(data.action[:, 1]), p.omega, atol=1e-9)
    # The observation of step k holds the platform after step k - 1 and f_v[k].
    scale = MDP.obs_divisor
    np.testing.assert_allclose(data.obs[1:, 0] * scale[0], p.y[:-1], atol=1e-9)
    np.testing.assert_allclose(data.obs[:, 6] * scale[6], f_v, atol=1e-12)


def test_a_student_drives_and_the_teacher_labels_its_states() -> None:
    """DAgger's states are the student's: a student that never acts keeps the platform at
    neutral, and the teacher still says what it would do there."""
    still = teacher_episode(
        make_algorithm("classical-washout"), MDP, episode_rng(3, 0), student=np.zeros_like
    )
    own = teacher_episode(make_algorithm("classical-washout"), MDP, episode_rng(3, 0))
    assert np.all(still.obs[:, :6] == 0.0)
    np.testing.assert_array_equal(still.obs[:, 6:], own.obs[:, 6:])  # the same reference
    assert np.abs(still.action).max() > 0.1
    np.testing.assert_allclose(still.action[0], own.action[0], atol=1e-15)


@pytest.mark.slow
def test_fit_actor_learns_an_odd_map() -> None:
    """The odd tanh actor fits a bounded odd target of the state by least squares."""
    model = make_model(BatchedLateralCueing(2, MDP, seed=0), n_steps=8, batch_size=8,
                       gamma=0.99, seed=0, actor="odd-tanh")  # fmt: skip
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8192, MDP.obs_dim))
    action = 0.5 * np.tanh(np.stack((obs[:, 6] - obs[:, 3], 0.5 * obs[:, 7]), axis=1))
    data = TeacherData(obs, action, 0.0, 1, 0)
    losses = fit_actor(model, data, epochs=30, learning_rate=3e-3, batch_size=256, seed=0)
    assert losses[-1] < 0.02 * losses[0]
    assert losses[-1] < 1e-3


@pytest.mark.slow
def test_pretrain_runs_its_rounds_on_new_episodes() -> None:
    """Round 0 is the teacher's, each later round the student's, on episodes no earlier
    round used; the data set grows by each round's states."""
    model = make_model(BatchedLateralCueing(2, MDP, seed=0), n_steps=8, batch_size=8,
                       gamma=0.99, seed=0, actor="odd-tanh")  # fmt: skip
    settings = CloningSettings(teacher_episodes=2, rounds=2, student_episodes=1,
                               first_epochs=2, epochs=1)  # fmt: skip
    lines: list[str] = []
    records = pretrain(
        model, MDP, lambda: make_algorithm("classical-washout"), settings, 5, log=lines.append
    )
    assert [r["driver"] for r in records] == ["teacher", "student", "student"]
    assert [r["episodes"] for r in records] == [2, 1, 1]
    assert np.cumsum([r["new_states"] for r in records]).tolist() == [r["states"] for r in records]
    assert len(lines) == 3
    first = [episode_reference(episode_rng(5, i), MDP)[0] for i in range(4)]
    assert all(not np.array_equal(first[i], first[j]) for i in range(4) for j in range(i))


@pytest.mark.slow
def test_a_training_with_a_teacher_keeps_the_clone_as_step_0(tmp_path: Path) -> None:
    run = TrainingRun(
        out=tmp_path / "run", timesteps=128, n_envs=2, n_steps=64, batch_size=64, mdp=MDP,
        actor="odd-tanh", checkpoint_every=128, teacher="classical-washout",
        cloning=CloningSettings(teacher_episodes=1, rounds=0, first_epochs=1),
        progress_bar=False,
    )  # fmt: skip
    record = train(run)
    assert record["teacher"]["id"] == "classical-washout"
    assert len(record["teacher"]["rounds"]) == 1
    assert (tmp_path / "run" / "checkpoints" / "ppo_0.zip").is_file()
    assert json.loads((tmp_path / "run" / "train.json").read_text())["teacher"]["id"] == (
        "classical-washout"
    )
    assert "cloning round 0" in (tmp_path / "run" / "pretrain.log").read_text()


@pytest.mark.parametrize(
    "argv",
    [
        ["--teacher-rounds", "2"],
        ["--teacher", "mpc", "--resume", "x.zip"],
        ["--teacher", "mpc", "--teacher-rounds", "-1"],
        ["--teacher", "no-such-mca"],
        ["--teacher-workspace", "guard"],
        ["--teacher", "mpc", "--teacher-workspace", "guard"],  # no --guard-y
    ],
)
def test_teacher_options_refuse_what_they_cannot_do(argv: list[str]) -> None:
    with pytest.raises(SystemExit):
        parse_args(argv)


def test_an_unknown_teacher_fails_before_any_episode(tmp_path: Path) -> None:
    run = TrainingRun(out=tmp_path / "run", timesteps=64, n_envs=2, n_steps=32, batch_size=32,
                      mdp=MDP, teacher="no-such-mca", progress_bar=False)  # fmt: skip
    with pytest.raises(RegistryError, match="no-such-mca"):
        train(run)
    assert not (tmp_path / "run" / "pretrain.log").exists()


@pytest.mark.slow
def test_the_teacher_plans_inside_the_limit_it_is_told() -> None:
    """``teacher_workspace="guard"`` tells the teacher the MDP's guard limit: ``mpc`` then
    keeps its sway inside it, where with the platform's 1.2 m it goes beyond."""
    mdp = MDPConfig(n_sections=1, preview_offsets=(10,), guard_y_max=0.25)
    told = CloningSettings(teacher_workspace="guard").workspace(mdp)
    assert told.y_max == 0.25
    assert CloningSettings().workspace(mdp).y_max == 1.2
    assert CloningSettings(teacher_workspace="guard").workspace(MDP).y_max == 1.2  # no guard
    free = MDPConfig(n_sections=1, preview_offsets=(10,))
    wide = teacher_episode(make_algorithm("mpc"), free, episode_rng(0, 1))
    inside = teacher_episode(make_algorithm("mpc"), free, episode_rng(0, 1), workspace=told)
    y_wide = np.abs(wide.obs[:, 0] * free.obs_divisor[0]).max()
    y_inside = np.abs(inside.obs[:, 0] * free.obs_divisor[0]).max()
    assert y_wide > 0.3
    assert y_inside <= 0.25 + 1e-6


def test_teacher_episode_observes_the_error_state_as_the_env_does() -> None:
    """With ``error_state``, the teacher's rollout builds the state the Gymnasium env builds
    for the same reference and actions (float32 in the env), error entries included."""
    from mcabench.algorithms.ppo.env import LateralCueingEnv

    mdp = MDPConfig(n_sections=1, da_max=1.0, domega_max=0.1, error_state=True)
    data = teacher_episode(make_algorithm("classical-washout"), mdp, episode_rng(3, 0))
    env = LateralCueingEnv(mdp)
    env.reset(seed=0)
    env._f_v, env._w_v = episode_reference(episode_rng(3, 0), mdp)  # the teacher's episode
    obs = [env._obs()]
    for action in data.action[:-1]:
        obs.append(env.step(action.astype(np.float32))[0])
    np.testing.assert_allclose(data.obs, obs, rtol=1e-5, atol=1e-5)
    errors = data.obs[:, 8:12]
    assert np.all(errors[0] == 0.0) and np.abs(errors).max() > 0.5  # from rest, then felt
