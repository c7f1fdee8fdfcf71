"""The built-in families on the longitudinal pair and on combined runs."""

from __future__ import annotations

import numpy as np
import pytest

from mcabench import Scenario
from mcabench.algorithms.mpc import MPC
from mcabench.algorithms.no_motion import NoMotion
from mcabench.algorithms.washout.classical import LONGITUDINAL_WASHOUT, ClassicalWashout
from mcabench.constants import PITCH_RATE_THRESHOLD
from mcabench.registry import scenario_generator
from mcabench.runner import run

DT = 0.012


@pytest.fixture(scope="module")
def emergency() -> Scenario:
    return scenario_generator("emergency-brake").generate(seed=0, dt=DT)


def test_classical_washout_pitches_nose_down_for_braking_and_beats_no_motion(
    emergency: Scenario,
) -> None:
    row = run(ClassicalWashout(), emergency)
    assert row.status == "ok" and row.metrics is not None and row.trajectory is not None
    theta = row.trajectory.columns(iso_signs=True)["theta"]
    braking = emergency.f_x is not None and emergency.f_x < -5.0
    assert np.median(theta[braking]) > 0.0  # nose down while braking
    j_none = run(NoMotion(), emergency).metrics["tuning_cost"]  # type: ignore[index]
    assert row.metrics["tuning_cost"] < 0.85 * j_none
    # The tilt rate honours the pitch threshold: |omega - omega_v| <= 3.6 deg/s (+ slack).
    track = row.trajectory.track("longitudinal")
    excess = np.abs(track.platform.omega - track.omega_v)
    assert excess.max() <= PITCH_RATE_THRESHOLD * (1 + 1e-9)
    assert row.config["longitudinal"]["k_hp"] == LONGITUDINAL_WASHOUT.k_hp


def test_washout_cues_each_pair_of_a_combined_run_with_its_own_parameters() -> None:
    sc = scenario_generator("lane-change-braking").generate(seed=0, dt=DT)
    row = run(ClassicalWashout(), sc)
    assert row.status == "ok" and row.metrics is not None
    assert row.metrics["tuning_cost"] < run(NoMotion(), sc).metrics["tuning_cost"]  # type: ignore[index]
    assert {"sensed_f_x_rmse", "sensed_f_y_rmse", "max_abs_theta_deg"} <= set(row.metrics)
    lateral_only = run(ClassicalWashout(), Scenario("lat", DT, sc.f_v, sc.omega_v)).trajectory
    assert lateral_only is not None and row.trajectory is not None
    # The lateral instance ran the lateral parameters: same commands as the lateral run.
    np.testing.assert_array_equal(
        row.trajectory.track("lateral").platform.a, lateral_only.platform.a
    )


def test_mpc_cues_the_longitudinal_pair_below_the_washout(emergency: Scenario) -> None:
    mpc = run(MPC(), emergency, preview="oracle")
    washout = run(ClassicalWashout(), emergency)
    assert mpc.status == "ok" and mpc.metrics is not None and washout.metrics is not None
    assert mpc.metrics["sensed_f_x_rmse"] < washout.metrics["sensed_f_x_rmse"]
    assert mpc.metrics["max_abs_x"] <= 1.2
    assert MPC().longitudinal.tilt_rate_max == pytest.approx(PITCH_RATE_THRESHOLD)


def test_longitudinal_mdp_draws_brake_random_episodes_in_the_cueing_frame() -> None:
    pytest.importorskip("gymnasium")
    from mcabench.algorithms.ppo.config import MDPConfig
    from mcabench.algorithms.ppo.mdp import (
        LONGITUDINAL_EPISODE_SEEDS,
        episode_reference,
        episode_steps,
    )

    mdp = MDPConfig(axis_pair="longitudinal")
    rng = np.random.default_rng(0)
    f, w = episode_reference(rng, mdp)
    seed = LONGITUDINAL_EPISODE_SEEDS["train"][int(np.random.default_rng(0).integers(128))]
    ref = scenario_generator("brake-random").generate(seed=seed, dt=DT)
    assert len(f) == episode_steps(mdp)
    np.testing.assert_array_equal(f, ref.f_x)
    np.testing.assert_array_equal(w, -ref.omega_y)  # the frame's rate
    train, val = LONGITUDINAL_EPISODE_SEEDS["train"], LONGITUDINAL_EPISODE_SEEDS["validation"]
    assert not set(train) & set(val) and min(train) > 100
    with pytest.raises(ValueError, match="axis_pair"):
        MDPConfig(axis_pair="heave")
