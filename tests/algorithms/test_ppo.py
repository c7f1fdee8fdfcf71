"""PPO cueing: the MDP, its Gymnasium env and batched VecEnv, training, numpy inference."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from mcabench import CueingInput, CueingSetup, PlatformCommand, PlatformState, Scenario
from mcabench.algorithms.ppo.config import MDPConfig
from mcabench.algorithms.ppo.mdp import observation, reward_terms
from mcabench.algorithms.ppo.policy import (
    DEFAULT_POLICY,
    MLP_POLICY,
    PAPER_DOMAIN_POLICY,
    NumpyPolicy,
)
from mcabench.runner import RunConfig, make_setup, run, simulate

gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from mcabench.algorithms.ppo import ENV_ID, PPOConfig, PPOCueing  # noqa: E402
from mcabench.algorithms.ppo.cueing import ZeroMode  # noqa: E402
from mcabench.algorithms.ppo.env import LateralCueingEnv  # noqa: E402
from mcabench.algorithms.ppo.vecenv import BatchedLateralCueing  # noqa: E402

G = 9.81


# -- the MDP ------------------------------------------------------------------------------


def test_reward_terms_match_the_paper() -> None:
    c = MDPConfig()
    # f error 0.5 -> 0.165; roll-rate error 0.1 rad/s > 3 deg/s -> 1.891; directions agree;
    # |y| 0.4 -> 0.04.
    t = reward_terms(1.0, 0.1, 1.5, 0.0, 0.4, 0.0, c)
    assert float(t.total) == pytest.approx(1 - 0.165 - 1.891 - 0.04, abs=1e-12)
    # Roll-rate error inside the 3 deg/s tolerance is free; opposite forces cost 0.67.
    t = reward_terms(0.5, 0.05, -0.5, 0.0, 0.0, 0.0, c)
    assert float(t.r_omega) == 0.0
    assert float(t.r_direction) == 0.67
    # Both below the 0.17 m/s^2 tolerance: "both zero", agreement.
    assert float(reward_terms(0.1, 0.0, -0.1, 0.0, 0.0, 0.0, c).r_direction) == 0.0
    # A missing cue (vehicle perceptible, simulator not) disagrees.
    assert float(reward_terms(0.0, 0.0, 0.5, 0.0, 0.0, 0.0, c).r_direction) == 0.67
    # The limits: 10,000 each, at |y| >= 1.2 and |phi| >= pi/2.
    t = reward_terms(0.0, 0.0, 0.0, 0.0, -1.2, math.pi / 2, c)
    assert float(t.r_ws_y) == 10_000.0 and float(t.r_ws_phi) == 10_000.0


def test_observation_is_the_normalised_state() -> None:
    c = MDPConfig()
    obs = observation(0.6, -0.5, 1.0, 0.1, 0.02, 1.5, -0.03, c)
    f_m = 1.0 + G * math.sin(0.1)
    expected = np.array([0.6 / 1.2, -0.5, 0.5, f_m / 2, 0.5, 0.2, 0.75, -0.3])
    np.testing.assert_allclose(obs, expected, rtol=1e-12)


def test_env_step_follows_the_timing_convention() -> None:
    env = LateralCueingEnv()
    obs, _ = env.reset(seed=1)
    f_v, w_v = env._f_v, env._w_v
    assert obs[6] == pytest.approx(f_v[0] / 2, abs=1e-7)
    # Full positive delta a: a = 0.1, y = a dt^2 / 2, and r_f compares a with f_v[0].
    obs, reward, term, trunc, _ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    dt = 0.012
    assert obs[0] * 1.2 == pytest.approx(0.5 * 0.1 * dt * dt, rel=1e-6)
    assert obs[2] * 2 == pytest.approx(0.1, rel=1e-6)
    expected = reward_terms(0.1, 0.0, f_v[0], w_v[0], 0.5 * 0.1 * dt * dt, 0.0, env.config)
    assert reward == pytest.approx(float(expected.total), abs=1e-9)
    assert obs[6] == pytest.approx(f_v[1] / 2, abs=1e-7)
    assert not term and not trunc


def test_env_passes_both_checkers() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded observation box is intended
        check_env(gym.make(ENV_ID).unwrapped)
        sb3_check_env(LateralCueingEnv(), warn=False)


def test_episode_is_five_sections_and_ends_at_the_limit() -> None:
    env = LateralCueingEnv()
    assert env.n_episode_steps == 5 * 1667
    env.reset(seed=0)
    n, term, trunc = 0, False, False
    while not (term or trunc):  # full throttle: the sway limit comes in ~80 steps
        _, reward, term, trunc, _ = env.step(np.array([1.0, 0.0], dtype=np.float32))
        n += 1
    assert term and not trunc and 60 < n < 120
    assert reward < -9000


def test_amplitude_range_sets_the_training_lane_changes() -> None:
    """The template's peak |f_y| is 1.80 m/s^2: the default factor U(0.3, 1) stays below it,
    U(1.3, 1.4) gives every section a peak in [1.3, 1.4] x 1.80."""
    from mcabench.algorithms.ppo.mdp import episode_reference
    from mcabench.scenarios.lane_change import section_steps

    n = section_steps(0.012)
    for bounds, lo, hi in [(None, 0.3 * 1.79, 1.801), ((1.3, 1.4), 1.3 * 1.79, 1.4 * 1.801)]:
        config = MDPConfig() if bounds is None else MDPConfig(amplitude_range=bounds)
        for seed in range(3):
            f_v, _ = episode_reference(np.random.default_rng(seed), config)
            peaks = np.abs(f_v.reshape(5, n)).max(axis=1)
            assert np.all((peaks >= lo) & (peaks <= hi)), (bounds, peaks)
    assert MDPConfig.from_dict(MDPConfig(amplitude_range=(0.3, 1.4)).to_dict()).amplitude_range == (
        0.3,
        1.4,
    )
    with pytest.raises(ValueError, match="amplitude_range"):
        MDPConfig(amplitude_range=(1.0, 0.5))


def test_return_share_adds_the_change_back() -> None:
    """With return_share=1 every section is a lane change and the same change back: the
    template's net lateral displacement (double integral of f_y, about +-2.84 m x amplitude
    for a single change, roll terms included) cancels; the default draws the same episodes
    as before the option existed (no extra generator draws)."""
    from mcabench.algorithms.ppo.mdp import episode_reference
    from mcabench.scenarios.lane_change import lane_change_section, sample_section, section_steps

    n, dt = section_steps(0.012), 0.012

    def end_displacement(config: MDPConfig) -> np.ndarray:
        f_v, _ = episode_reference(np.random.default_rng(4), config)
        v = np.cumsum(f_v.reshape(5, n), axis=1) * dt
        return np.cumsum(v, axis=1)[:, -1] * dt

    single = np.abs(end_displacement(MDPConfig()))
    both = np.abs(end_displacement(MDPConfig(return_share=1.0)))
    assert np.all(single > 0.5) and np.all(both < 0.02 * single.max())
    # return_share=0: exactly the scenario's sections, drawn three numbers each
    rng = np.random.default_rng(4)
    sections = [sample_section(rng, dt) for _ in range(5)]
    expected = np.concatenate(
        [
            lane_change_section(
                dt=dt, amplitude=c.amplitude, direction=c.direction, start_step=c.start_step
            )[0]
            for c in sections
        ]
    )
    f0, _ = episode_reference(np.random.default_rng(4), MDPConfig(return_gap=(3.0, 4.0)))
    assert np.array_equal(f0, expected)
    with pytest.raises(ValueError, match="return_gap"):
        MDPConfig(return_share=0.5, return_gap=(3.0, 12.0))  # no room in a 20 s section
    with pytest.raises(ValueError, match="return_share"):
        MDPConfig(return_share=1.5)


# -- the batched VecEnv -------------------------------------------------------------------


@pytest.mark.parametrize("sensed", [False, True])
def test_vecenv_equals_n_gymnasium_envs(sensed: bool) -> None:
    n, seed = 4, 11
    config = MDPConfig(n_sections=1, sensed_reward=sensed)  # 1,667 steps: truncation happens
    venv = BatchedLateralCueing(n, config, seed=seed)
    envs = [LateralCueingEnv(config) for _ in range(n)]
    obs_v = venv.reset()
    obs_s = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)])
    np.testing.assert_array_equal(obs_v, obs_s)
    rng = np.random.default_rng(0)
    n_term = n_trunc = 0
    # The sensed variant steps a vestibular model per env: a shorter run, no truncation.
    for k in range(400 if sensed else 1900):
        actions = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
        actions[0] = 0.0  # survives: truncated at 1,667
        actions[1] *= 0.05  # small random walk
        if k % 300 < 150:
            actions[2] = 1.0  # runs into the sway limit again and again
        obs_v, rew_v, done_v, infos = venv.step(actions)
        for i, env in enumerate(envs):
            o, r, term, trunc, _ = env.step(actions[i])
            assert rew_v[i] == np.float32(r), (k, i)
            assert done_v[i] == (term or trunc)
            if term or trunc:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == trunc
                n_term, n_trunc = n_term + term, n_trunc + trunc
                o, _ = env.reset()
            np.testing.assert_array_equal(obs_v[i], o)
    assert n_term >= 2 and (sensed or n_trunc >= 1)


# -- numpy inference ----------------------------------------------------------------------


@pytest.mark.parametrize("odd_actor", [False, True], ids=["mlp", "odd-actor"])
def test_numpy_policy_matches_torch(odd_actor: bool) -> None:
    import torch

    from mcabench.algorithms.ppo.train import make_model

    model = make_model(
        BatchedLateralCueing(2, seed=0),
        n_steps=64, batch_size=64, gamma=0.999, seed=3, odd_actor=odd_actor,
    )  # fmt: skip
    torch.manual_seed(0)
    with torch.no_grad():  # weights giving actions of order 1, not the tiny initial head
        for p in model.policy.parameters():
            if p.requires_grad:  # the odd actor's head bias is frozen at zero
                p.normal_(0.0, 0.15)
    policy = NumpyPolicy.from_sb3(model, MDPConfig(), {})
    assert policy.odd_actor is odd_actor
    obs = np.random.default_rng(1).normal(0.0, 1.0, (500, 8)).astype(np.float32)
    with torch.no_grad():
        ref32 = model.policy.get_distribution(torch.as_tensor(obs)).distribution.mean.numpy()
        model.policy.double()
        # SB3's preprocessing casts to float32: call the actor's layers directly.
        latent = model.policy.mlp_extractor.forward_actor(torch.as_tensor(obs, dtype=torch.float64))
        ref64 = model.policy.action_net(latent).numpy()
    ours = policy.mean(obs.astype(np.float64))
    assert 0.2 < np.max(np.abs(ref32)) < 5.0
    np.testing.assert_allclose(ours, ref64, rtol=0, atol=1e-12)  # the same function
    np.testing.assert_allclose(ours, ref32, rtol=0, atol=1e-6)  # what SB3 computes


def test_odd_actor_is_odd_and_stays_odd_in_training(tmp_path: Path) -> None:
    """The SB3 policy of ``--odd-actor`` is odd before and after updates (the head bias stays
    frozen at zero), survives save and resume, and the board algorithm then acts as trained:
    zero state, zero command, with no zero_mode doing anything."""
    import torch
    from stable_baselines3 import PPO

    from mcabench.algorithms.ppo.odd_policy import OddActorCriticPolicy
    from mcabench.algorithms.ppo.train import train_main

    args = ["--n-envs", "8", "--n-steps", "128", "--batch-size", "256", "--no-progress"]
    args += ["--odd-actor", "--checkpoint-every", "1024", "--out", str(tmp_path)]
    assert train_main([*args, "--timesteps", "1024"]) == 0
    assert train_main([*args, "--timesteps", "2048", "--resume",
                       str(tmp_path / "checkpoints" / "ppo_1024.zip")]) == 0  # fmt: skip
    model = PPO.load(tmp_path / "final.zip", device="cpu")
    assert isinstance(model.policy, OddActorCriticPolicy)
    assert model.num_timesteps == 2048
    assert torch.count_nonzero(model.policy.action_net.bias) == 0
    obs = torch.as_tensor(np.random.default_rng(2).normal(0, 1, (300, 8)), dtype=torch.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(obs).distribution.mean
        mirrored = model.policy.get_distribution(-obs).distribution.mean
    assert float(mean.abs().max()) > 1e-3  # the updates moved it off the tiny initial head
    np.testing.assert_allclose(mirrored.numpy(), -mean.numpy(), rtol=0, atol=1e-7)

    policy = NumpyPolicy.load(tmp_path / "policy.npz")
    assert policy.odd_actor
    np.testing.assert_allclose(policy.mean(obs.numpy().astype(np.float64)), mean.numpy(), atol=1e-6)
    none = np.zeros((0, 2))
    zero = CueingInput(k=0, f_v=0.0, omega_v=0.0, preview=none, platform=PlatformState())
    state = PlatformState(y=0.3, v=-0.2, a=0.5, phi=0.02, omega=0.01)
    moving = CueingInput(k=0, f_v=1.1, omega_v=0.02, preview=none, platform=state)
    cmds = []
    for mode in ("raw", "odd", "offset", "rest"):
        alg = PPOCueing(PPOConfig(policy=str(tmp_path / "policy.npz"), zero_mode=mode))
        assert alg.step(zero) == PlatformCommand(0.0, 0.0)
        cmds.append(alg.step(moving))
    expected = np.clip(policy.mean(np.asarray(
        [0.3, -0.2, 0.5, 0.5 + 9.81 * np.sin(0.02), 0.02, 0.01, 1.1, 0.02]
    ) / policy.mdp.obs_divisor), -1, 1)  # fmt: skip
    for cmd in cmds:
        assert cmd.a == pytest.approx(0.5 + policy.mdp.da_max * expected[0], abs=1e-12)
        assert cmd.omega == pytest.approx(0.01 + policy.mdp.domega_max * expected[1], abs=1e-12)


def test_policy_file_roundtrip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    weights = tuple(
        (rng.normal(size=(o, i)).astype(np.float32).astype(float), rng.normal(size=o))
        for i, o in ((8, 64), (64, 64), (64, 2))
    )
    weights = tuple((w, b.astype(np.float32).astype(float)) for w, b in weights)
    p = NumpyPolicy(weights, MDPConfig(da_max=0.2), {"seed": 5})
    q = NumpyPolicy.load(p.save(tmp_path / "p.npz"))
    assert q.mdp == p.mdp and q.meta == {"seed": 5}
    x = rng.normal(size=(3, 8))
    np.testing.assert_array_equal(q.mean(x), p.mean(x))


@pytest.mark.parametrize("mode", ["rest", "odd", "offset"])
def test_zero_state_gives_zero_action(mode: ZeroMode) -> None:
    alg = PPOCueing(PPOConfig(policy=MLP_POLICY.name, zero_mode=mode))
    np.testing.assert_array_equal(alg.action(np.zeros(8)), np.zeros(2))
    raw = np.clip(alg.policy.mean(np.zeros(8)), -1, 1)
    assert np.max(np.abs(raw)) > 0  # the network alone would drift


def test_odd_mode_is_odd() -> None:
    alg = PPOCueing(PPOConfig(policy=MLP_POLICY.name, zero_mode="odd"))
    x = np.random.default_rng(2).normal(size=8)
    np.testing.assert_allclose(alg.action(-x), -alg.action(x), atol=1e-15)


def test_rest_mode_is_the_raw_policy_once_moving(dlc: Scenario) -> None:
    rest = PPOCueing(PPOConfig(policy=MLP_POLICY.name, zero_mode="rest"))
    raw = PPOCueing(PPOConfig(policy=MLP_POLICY.name, zero_mode="raw"))
    a, b = run(rest, dlc).trajectory, run(raw, dlc).trajectory
    assert a is not None and b is not None
    first = int(np.flatnonzero(dlc.f_v != 0.0)[0])  # the first cue
    assert np.all(a.platform.y[:first] == 0.0)
    assert np.max(np.abs(b.platform.y[:first])) > 0  # the raw policy drifts meanwhile
    # From the first cue on, both are the learnt policy (from slightly different states).
    step = np.zeros(8)
    step[6] = 0.5
    np.testing.assert_array_equal(rest.action(step), raw.action(step))


def test_board_algorithm_is_the_env_system() -> None:
    """Stepping PPOCueing in the runner = stepping the env with the same actions."""
    alg = PPOCueing(PPOConfig(zero_mode="raw"))
    env = LateralCueingEnv(alg.policy.mdp)
    obs, _ = env.reset(seed=4)
    n = 1500
    scenario = Scenario("episode", 0.012, env._f_v[:n], env._w_v[:n])
    setup = make_setup(alg, scenario, preview="none", config=RunConfig())
    traj = simulate(alg, scenario, setup)
    for _ in range(n):
        obs, _, term, _, _ = env.step(alg.action(obs.astype(np.float64)).astype(np.float32))
        assert not term
    y, _, a, phi, _ = env._state
    p = traj.platform
    # float32 observations in the env, float64 on the board: the same system up to rounding.
    np.testing.assert_allclose([p.y[-1], p.a[-1], p.phi[-1]], [y, a, phi], atol=1e-4)


def test_ppo_imports_and_steps_without_torch() -> None:
    code = (
        "import sys\n"
        "from mcabench.registry import make_algorithm\n"
        "from mcabench.runner import run\n"
        "from mcabench.registry import scenario_generator\n"
        "s = scenario_generator('iso3888-1-dlc').generate(seed=0, dt=0.012)\n"
        "row = run(make_algorithm('ppo'), s)\n"
        "assert row.status in ('ok', 'violated'), row.error\n"
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# -- the shipped policy on the board ------------------------------------------------------


@pytest.fixture(scope="module")
def dlc() -> Scenario:
    from mcabench.registry import scenario_generator

    return scenario_generator("iso3888-1-dlc").generate(seed=0, dt=0.012)


@pytest.fixture(scope="module")
def dlc_rows(dlc: Scenario) -> tuple[dict[str, float], dict[str, float]]:
    from mcabench.algorithms.washout import ClassicalWashout

    assert DEFAULT_POLICY.is_file()
    row, washout = run(PPOCueing(), dlc), run(ClassicalWashout(), dlc)
    assert row.status == "ok", row.error
    assert row.metrics is not None and washout.metrics is not None
    return row.metrics, washout.metrics


def test_shipped_policy_on_the_unseen_dlc(dlc_rows: tuple[dict, dict]) -> None:
    ppo, washout = dlc_rows
    assert ppo["workspace_violations"] == 0
    assert ppo["sensed_f_rmse"] < washout["sensed_f_rmse"]
    assert ppo["sensed_f_pearson"] > washout["sensed_f_pearson"]


def test_shipped_policy_dlc_pearson_target(dlc_rows: tuple[dict, dict]) -> None:
    """mcabench's target for the PPO MCA on the unseen DLC: sensed-f Pearson >= 0.95 (the
    shipped policy: 0.963, chosen on validation episodes, docs/algorithms/ppo.md)."""
    assert dlc_rows[0]["sensed_f_pearson"] >= 0.95


def test_earlier_policy_is_kept_for_comparison(dlc: Scenario) -> None:
    """The policy shipped before (paper's amplitudes, 57 M steps, final weights) gives the
    DLC row docs/algorithms/ppo.md compares against (to the table's 3 decimals)."""
    policy = NumpyPolicy.load(PAPER_DOMAIN_POLICY)
    assert policy.meta["timesteps"] == 57_147_392 and policy.mdp.amplitude_range == (0.3, 1.0)
    row = run(PPOCueing(PPOConfig(policy=PAPER_DOMAIN_POLICY.name)), dlc)
    assert row.status == "ok" and row.metrics is not None
    assert row.metrics["sensed_f_pearson"] == pytest.approx(0.901, abs=5e-4)
    assert row.metrics["sensed_f_rmse"] == pytest.approx(0.360, abs=5e-4)


def test_guarded_variant_keeps_its_guard() -> None:
    from mcabench.algorithms.ppo import PPOGuardedCueing

    assert PPOGuardedCueing().config.guard and not PPOCueing().config.guard
    with pytest.raises(ValueError, match="guard=True"):
        PPOGuardedCueing(PPOConfig(guard=False))


def test_shipped_policy_record_says_how_it_was_chosen() -> None:
    """The shipped checkpoint is the one the selection rule picks from its validation CSV."""
    import json

    from mcabench.algorithms.ppo.selection import DEFAULT_RESERVE, read_scores, select

    record = json.loads(DEFAULT_POLICY.with_suffix(".json").read_text())
    scores = read_scores(DEFAULT_POLICY.parent / record["files"]["validation_csv"])
    chosen, tier = select(scores, DEFAULT_RESERVE)
    assert record["selection"]["reserve"] == DEFAULT_RESERVE
    assert (record["exported_from"], record["selection"]["tier"]) == (chosen.checkpoint, tier)
    assert NumpyPolicy.load(DEFAULT_POLICY).meta["timesteps"] == chosen.timesteps


# -- training -----------------------------------------------------------------------------


def test_train_cli_usage_errors() -> None:
    from mcabench.algorithms.ppo.train import train_main

    assert train_main(["--timesteps", "0"]) == 2
    assert train_main(["--no-such-option"]) == 2
    assert train_main(["--amplitude-range", "1,0.5"]) == 2
    assert train_main(["--y-max", "0"]) == 2
    assert train_main(["--return-share", "2"]) == 2


@pytest.mark.slow
def test_short_seeded_training_learns(tmp_path: Path) -> None:
    """262,144 steps in 16 updates of 64 envs x 256 steps (not the paper's 2^18 per update,
    which would be a single update): the deterministic policy goes from leaving the
    workspace (about -10,000) to holding the platform in it for whole episodes."""
    from mcabench.algorithms.ppo.train import evaluate, make_model, train_main

    def score(policy: NumpyPolicy) -> float:
        return evaluate(lambda o: np.clip(policy.mean(o.astype(np.float64)), -1, 1), n_envs=4)

    # The same seed gives the initial weights the training starts from.
    initial = make_model(
        BatchedLateralCueing(64, seed=0), n_steps=256, batch_size=2048, gamma=0.999, seed=0
    )
    untrained = score(NumpyPolicy.from_sb3(initial, MDPConfig(), {}))
    args = ["--n-envs", "64", "--n-steps", "256", "--seed", "0", "--no-progress"]
    assert train_main([*args, "--timesteps", "262144", "--out", str(tmp_path / "b")]) == 0
    trained = score(NumpyPolicy.load(tmp_path / "b" / "policy.npz"))
    assert untrained < -5000
    assert trained > 0
    rows = (tmp_path / "b" / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 16
    assert (tmp_path / "b" / "learning_curve.png").stat().st_size > 1000


def test_sensed_variant_ships_its_own_policy(dlc: Scenario) -> None:
    from mcabench.algorithms.ppo import PPOSensedCueing

    alg = PPOSensedCueing()
    assert alg.id == "ppo-sensed"
    assert alg.policy.mdp.sensed_reward and not PPOCueing().policy.mdp.sensed_reward
    row = run(alg, dlc)
    assert row.status == "ok" and row.metrics is not None
    assert row.metrics["workspace_violations"] == 0


def test_checkpoint_and_resume(tmp_path: Path) -> None:
    import json

    from mcabench.algorithms.ppo.train import train_main

    args = ["--n-envs", "8", "--n-steps", "128", "--batch-size", "256", "--no-progress"]
    args += ["--checkpoint-every", "2048", "--out", str(tmp_path)]
    assert train_main([*args, "--timesteps", "2048"]) == 0
    ckpt = tmp_path / "checkpoints" / "ppo_2048.zip"
    assert ckpt.is_file() and ckpt.with_suffix(".vecnormalize.pkl").is_file()
    assert train_main([*args, "--timesteps", "4096", "--resume", str(ckpt)]) == 0
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == [1024, 2048, 3072, 4096]
    record = json.loads((tmp_path / "policy.json").read_text())
    assert record["timesteps"] == 4096 and record["resumed_from"] == str(ckpt)
    assert NumpyPolicy.load(tmp_path / "policy.npz").meta["timesteps"] == 4096


@pytest.mark.parametrize(
    ("odd_actor", "options"),
    [(False, {}), (True, {}), (False, {"ent_coef": 0.01, "clip_range_vf": 0.1, "n_epochs": 2})],
)
def test_lean_update_equals_sb3_update(odd_actor: bool, options: dict) -> None:
    """LeanPPO.train() from the same weights, optimiser state and numpy seed gives SB3's
    PPO.train() parameters to float32 rounding (3 epochs x 4 minibatches here)."""
    import copy

    import torch
    from stable_baselines3 import PPO

    from mcabench.algorithms.ppo.lean_ppo import LeanPPO
    from mcabench.algorithms.ppo.train import make_model

    model = make_model(
        BatchedLateralCueing(8, seed=3), n_steps=64, batch_size=128, gamma=0.999, seed=3,
        odd_actor=odd_actor,
    )  # fmt: skip
    assert isinstance(model, LeanPPO)
    model.n_epochs = options.get("n_epochs", 3)
    model.ent_coef = options.get("ent_coef", 0.0)
    if "clip_range_vf" in options:
        model.clip_range_vf = lambda _: options["clip_range_vf"]
    model.learn(total_timesteps=512)  # fills the rollout buffer (and runs one update)
    weights = copy.deepcopy(model.policy.state_dict())
    adam = copy.deepcopy(model.policy.optimizer.state_dict())

    def update(train: object) -> torch.Tensor:
        model.policy.load_state_dict(weights)
        model.policy.optimizer.load_state_dict(copy.deepcopy(adam))  # Adam updates it in place
        np.random.seed(11)  # noqa: NPY002 (the global generator both updates shuffle with)
        train(model)  # type: ignore[operator]
        return torch.cat([p.detach().flatten() for p in model.policy.parameters()])

    before, sb3, lean = update(lambda _: None), update(PPO.train), update(LeanPPO.train)
    moved = (sb3 - before).abs().max().item()
    assert moved > 1e-3  # the update did something
    assert torch.allclose(lean, sb3, rtol=0, atol=1e-6), (lean - sb3).abs().max().item()


def test_lean_update_refuses_what_it_does_not_implement() -> None:
    from mcabench.algorithms.ppo.lean_ppo import lean_ppo_class
    from mcabench.algorithms.ppo.train import make_model

    model = make_model(BatchedLateralCueing(2, seed=0), n_steps=8, batch_size=16, gamma=0.99,
                       seed=0)  # fmt: skip
    model.use_sde = True
    with pytest.raises(NotImplementedError, match="diagonal Gaussian"):
        model.train()
    with pytest.raises(ValueError, match="unknown update"):
        lean_ppo_class("fast")


def test_setup_dt_must_match_the_policy() -> None:
    from mcabench.vestibular import VestibularModel

    alg = PPOCueing()
    setup = CueingSetup(dt=0.01, workspace=RunConfig().workspace, vestibular=VestibularModel())
    with pytest.raises(ValueError, match=r"trained at dt=0\.012"):
        alg.reset(setup=setup)


SMALL_TRAINING = ["--timesteps", "256", "--n-envs", "2", "--n-steps", "128", "--batch-size", "64"]


def test_several_seeds_run_as_parallel_single_seed_jobs(tmp_path: Path) -> None:
    """``--seeds 0,1 --jobs 2``: each job is the single-seed command (its record says so) and
    gives the same policy as that command run on its own; the seeds differ."""
    import json
    import shlex

    from mcabench.algorithms.ppo.train import seed_argv, train_main

    many = tmp_path / "many"
    argv = [*SMALL_TRAINING, "--seeds", "0,1", "--jobs", "2", "--out", str(many)]
    assert train_main(argv) == 0
    one = [*SMALL_TRAINING, "--no-progress", "--seed", "1", "--out", str(tmp_path / "one")]
    assert train_main(one) == 0
    p0, p1 = (NumpyPolicy.load(many / f"seed{s}" / "policy.npz") for s in (0, 1))
    alone = NumpyPolicy.load(tmp_path / "one" / "policy.npz")
    for (w, b), (w1, b1) in zip(p1.weights, alone.weights, strict=True):
        np.testing.assert_array_equal(w, w1)
        np.testing.assert_array_equal(b, b1)
    assert not np.array_equal(p0.weights[0][0], p1.weights[0][0])
    record = json.loads((many / "seed1" / "policy.json").read_text())
    assert record["seed"] == 1
    expected = [*seed_argv(argv, 1, many), "--no-progress"]
    assert record["command"] == "mcabench train ppo " + shlex.join(expected)
    assert "--seeds" not in record["command"] and "--jobs" not in record["command"]


def test_fan_out_options_need_seeds() -> None:
    from mcabench.algorithms.ppo.train import seed_argv, train_main

    assert train_main([*SMALL_TRAINING, "--jobs", "2"]) == 2
    assert train_main([*SMALL_TRAINING, "--executor", "ray"]) == 2
    assert train_main([*SMALL_TRAINING, "--seeds", "0,1", "--resume", "x.zip"]) == 2
    assert train_main([*SMALL_TRAINING, "--seeds", "0-x"]) == 2
    argv = ["--seeds=0,1", "--out", "o", "--executor=ray", "--ray-address", "a:1", "--seed", "3"]
    assert seed_argv(["--timesteps", "9", *argv], 4, Path("o")) == [
        "--timesteps", "9", "--seed", "4", "--out", str(Path("o") / "seed4")
    ]  # fmt: skip


# -- choosing a checkpoint on validation episodes -----------------------------------------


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
    policy = NumpyPolicy(shipped.weights, replace(shipped.mdp, n_sections=1, y_max=y_max),
                         shipped.meta)  # fmt: skip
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
    with pytest.raises(ValueError, match="no checkpoints"):
        select([])
    with pytest.raises(ValueError, match="reserve"):
        select([a], reserve=1.0)


def test_select_cli_scores_every_checkpoint_and_exports_the_choice(tmp_path: Path) -> None:
    import csv
    import json

    from mcabench.algorithms.ppo.selection import DEFAULT_RESERVE, read_scores, select
    from mcabench.algorithms.ppo.train import train_main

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
    assert train_main(["--select", str(run), "--reserve", "1.5"]) == 2
    assert train_main(["--select", str(run), "--validation-episodes", "0"]) == 2
    assert train_main(["--select", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert train_main(["--select", str(run), "--out", str(run)]) == 2  # the run's own policy
    assert train_main(["--select", str(run), "--validation-episodes", "1"]) == 0
    assert (run / "selected" / "validation.csv").is_file()  # the default --out


# -- the sway guard -----------------------------------------------------------------------


def _brake_peak(y: float, v: float, a: float, da_max: float, dt: float) -> float:
    """Highest y while braking at the full rate, by stepping the platform's integrator."""
    from mcabench.platform import advance

    best = y
    for _ in range(100_000):
        a -= da_max
        y, v, _ = advance(y, v, 0.0, a, 0.0, dt)
        best = max(best, y)
        if v < 0 and a < 0:
            return best
    raise AssertionError("did not stop")


def test_guard_peak_equals_stepping_the_platform() -> None:
    from mcabench.algorithms.ppo.guard import SwayGuard

    guard = SwayGuard(y_limit=1.2, da_max=0.1, dt=0.012)
    rng = np.random.default_rng(3)
    states = [(0.0, 0.0, 0.0), (0.5, 0.0, 3.0), (0.2, -0.1, 2.0), (-0.3, -1.0, -2.0)]
    states += [tuple(rng.uniform((-1, -2, -4), (1, 2, 4))) for _ in range(300)]
    for y, v, a in states:
        assert guard.peak(y, v, a) == pytest.approx(_brake_peak(y, v, a, 0.1, 0.012), abs=1e-12)
    assert guard.peak(0.4, -0.5, -1.0) == 0.4  # moving away: nothing above y
    assert guard.safe(0.0, 0.0, 0.0) and not guard.safe(1.1, 1.0, 0.0)


@pytest.mark.parametrize("pattern", ["full", "bang-bang", "random", "biased"])
def test_guard_keeps_any_action_sequence_inside(pattern: str) -> None:
    """Actions that drive into the limit on purpose, filtered: |y| stays within the limit
    (each pattern reaches it without the guard)."""
    from mcabench.algorithms.ppo.guard import SwayGuard
    from mcabench.platform import advance

    d, dt, limit = 0.1, 0.012, 1.2
    guard = SwayGuard(limit, d, dt)
    rng = np.random.default_rng(7)
    period = rng.uniform(20, 400)

    def action(k: int) -> float:
        if pattern == "full":
            return d
        if pattern == "bang-bang":
            return d * float(np.sign(np.sin(k / period)) or 1.0)
        if pattern == "random":
            return float(rng.uniform(-d, d)) * 3 * (k % 500 < 250) - 0.5 * d * (k % 500 >= 250)
        return d * float(np.sign(rng.normal() + 0.3))

    def max_abs_y(guarded: bool) -> tuple[float, int]:
        y = v = a = 0.0
        top, changed = 0.0, 0
        for k in range(20_000):
            want = float(np.clip(action(k), -d, d))
            da = guard.filter(y, v, a, want) if guarded else want
            assert abs(da) <= d
            changed += da != want
            a += da
            y, v, _ = advance(y, v, 0.0, a, 0.0, dt)
            top = max(top, abs(y))
        return top, changed

    assert max_abs_y(False)[0] > limit
    top, changed = max_abs_y(True)
    assert top <= limit + 1e-12 and changed > 0


def test_guard_leaves_safe_actions_alone() -> None:
    from mcabench.algorithms.ppo.guard import SwayGuard

    guard = SwayGuard(1.2, 0.1, 0.012)
    for da in (-0.1, -0.03, 0.0, 0.05, 0.1):
        assert guard.filter(0.0, 0.3, 0.5, da) == da
    # Can stop now, but not after the full +da: the guard gives the largest da that can.
    state = (0.9, 0.6, 1.2)
    assert guard.safe(*state) and not guard.safe(*guard._after(*state, 0.1))
    da = guard.filter(*state, 0.1)
    assert 0.0 < da < 0.1
    assert guard.safe(*guard._after(*state, da))
    assert not guard.safe(*guard._after(*state, da + 2 * 0.2 / 4096))
    # Braking at the full rate keeps the peak where it was (why the guard can always act).
    assert guard.peak(*guard._after(*state, -0.1)) == pytest.approx(guard.peak(*state), abs=1e-12)
    with pytest.raises(ValueError, match="y_limit"):
        SwayGuard(0.0, 0.1, 0.012)


def test_guarded_policy_stays_in_a_small_workspace() -> None:
    """The shipped policy on a lane change in a 0.5 m workspace: it leaves it unguarded;
    guarded it stays inside the margin, and in the full workspace it moves as unguarded."""
    from mcabench import Workspace
    from mcabench.registry import scenario_generator

    lane = scenario_generator("lane-change-random").generate(seed=1, dt=0.012)
    small = RunConfig(workspace=Workspace(y_max=0.5))
    plain = run(PPOCueing(), lane, config=small)
    guarded = run(PPOCueing(PPOConfig(guard=True, guard_margin=0.02)), lane, config=small)
    assert plain.status == "violated" and plain.metrics["max_abs_y"] > 0.5
    assert guarded.status == "ok" and guarded.metrics["max_abs_y"] <= 0.48 + 1e-9
    full = run(PPOCueing(PPOConfig(guard=True)), lane)
    unguarded = run(PPOCueing(), lane)
    assert full.metrics["sensed_f_rmse"] == unguarded.metrics["sensed_f_rmse"]
    with pytest.raises(ValueError, match="guard_margin"):
        PPOConfig(guard_margin=-1.0)
