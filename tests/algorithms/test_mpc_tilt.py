"""MPC's tilt-rate limit: the band of the QP, the clamp of the applied command, the closed
loop on the DLC and the harsh manoeuvres, and the free-tilt variant kept for comparison."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("osqp")

from mcabench import PlatformState, Scenario, Workspace
from mcabench.algorithms.mpc import (
    FREE_TILT_CONFIG,
    MPC,
    Limits,
    MPCConfig,
    MPCFreeTilt,
    build_qp,
    project,
)
from mcabench.constants import ROLL_RATE_THRESHOLD
from mcabench.platform import advance
from mcabench.registry import default_ids, make_algorithm, scenario_generator
from mcabench.runner import run
from mcabench.vestibular import VestibularModel

DT = 0.012
THR = ROLL_RATE_THRESHOLD


def test_defaults_bound_the_tilt_rate_and_the_free_variant_does_not() -> None:
    assert MPCConfig().tilt_rate_max == pytest.approx(math.radians(3.0))
    assert MPC().describe()["honoured_limits"] == {"tilt_rate_deg_s": 3.0}
    free = MPCFreeTilt()
    assert free.id == "mpc-free-tilt" and "honoured_limits" not in free.describe()
    # The free variant is mcabench 0.1's mpc: its solver settings too.
    assert free.config == FREE_TILT_CONFIG
    assert (FREE_TILT_CONFIG.max_iter, FREE_TILT_CONFIG.use_capped) == (200, False)
    assert "mpc-free-tilt" not in default_ids("algorithm") and "mpc" in default_ids("algorithm")
    assert isinstance(make_algorithm("mpc-free-tilt"), MPCFreeTilt)
    with pytest.raises(ValueError, match="tilt_rate_max"):
        MPCConfig(tilt_rate_max=0.0)
    with pytest.raises(ValueError, match="use_capped"):
        MPCConfig(use_capped=1)


def test_qp_has_one_soft_tilt_row_per_step_and_none_without_the_limit() -> None:
    vm = VestibularModel()
    qp = build_qp(MPCConfig(), DT, vm, Workspace(), 9.81)
    free = build_qp(FREE_TILT_CONFIG, DT, vm, Workspace(), 9.81)
    assert qp.n_slack == len(qp.tilt_rows) == qp.n_blocks == 16
    # Per step: 2 commands, 7 states, a slack; 6 limit rows and the tilt row.
    assert qp.n_var == 16 * (2 + qp.n_x + 1) and qp.A.shape[0] == 16 * (qp.n_x + 7)
    assert free.n_var == 20 * (2 + free.n_x) and free.A.shape[0] == 20 * (free.n_x + 6)
    assert free.n_slack == 0 and len(free.tilt_rows) == 0
    assert build_qp(MPCConfig(tilt_steps=5), DT, vm, Workspace(), 9.81).n_slack == 5


def test_tilt_band_covers_every_cycle_of_a_step() -> None:
    qp = build_qp(MPCConfig(), DT, VestibularModel(), Workspace(), 9.81)
    starts, blocks = qp.tilt_starts, qp.blocks
    assert list(starts) == list(np.cumsum((0, *blocks[:-1])))
    rng = np.random.default_rng(4)
    w = rng.normal(0.0, 0.01, qp.n_cycles)
    lo, hi = qp.tilt_bounds(w)
    for i, (s, m) in enumerate(zip(starts, blocks, strict=True)):
        seg = w[s : s + m]
        if seg.max() - seg.min() <= 2 * THR:
            # A command inside [lo, hi] is within 3 deg/s of every reference of the step.
            assert lo[i] == pytest.approx(seg.max() - THR)
            assert hi[i] == pytest.approx(seg.min() + THR)
    # A reference that swings 0.2 rad/s inside one 96 ms step: the band is empty, and its
    # midpoint, the command of least violation, is both bounds.
    w2 = np.zeros(qp.n_cycles)
    w2[starts[3] : starts[3] + blocks[3]] = np.linspace(0.0, 0.2, blocks[3])
    lo2, hi2 = qp.tilt_bounds(w2)
    assert lo2[3] == hi2[3] == pytest.approx(0.1)
    assert np.all(lo2 <= hi2)


def test_projection_keeps_the_tilt_band_unless_a_hard_limit_forbids_it() -> None:
    limits = Limits.of(MPCConfig(), Workspace())
    rng = np.random.default_rng(12)
    for _ in range(5000):
        y, v = rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)
        if abs(y + limits.t_stop * v) > limits.y_max:
            continue
        phi = rng.uniform(-0.35, 0.35)
        omega_ref = rng.normal(0.0, 0.2)
        state = PlatformState(y=y, v=v, phi=phi)
        a, w, ok = project(rng.normal(0, 5), rng.normal(0, 0.5), state, limits, DT, omega_ref)
        assert ok
        _, _, phi1 = advance(y, v, phi, a, w, DT)
        assert abs(w) <= limits.omega_max and abs(phi1) <= limits.phi_max  # hard limits first
        w_lo = max(-limits.omega_max, (-limits.phi_max - phi) / DT)
        w_hi = min(limits.omega_max, (limits.phi_max - phi) / DT)
        if max(w_lo, omega_ref - THR) < min(w_hi, omega_ref + THR):
            assert abs(w - omega_ref) <= THR
        else:  # the admissible rate nearest to the band
            # (to the projection's 1e-9 relative safety margin)
            assert w == pytest.approx(w_hi if omega_ref - THR > w_hi else w_lo, abs=1e-7)
    # Without a reference (or without a limit) the band is not applied.
    state = PlatformState(y=0.0, v=0.0, phi=0.0)
    assert project(0.0, 0.3, state, limits, DT)[1] == 0.3
    assert project(0.0, 0.3, state, limits, DT, 0.0)[1] == pytest.approx(THR, rel=1e-6)


@pytest.mark.parametrize("scenario_id", ["iso3888-1-dlc", "iso3888-2-lc", "slalom"])
@pytest.mark.parametrize("preview", ["oracle", "hold"])
def test_closed_loop_keeps_the_tilt_rate_within_3_deg_s(scenario_id: str, preview: str) -> None:
    sc = scenario_generator(scenario_id).generate(seed=0, dt=DT)
    row = run(MPC(), sc, preview=preview)
    assert row.status == "ok" and row.metrics is not None and row.trajectory is not None
    m = row.metrics
    assert m["workspace_violations"] == 0
    tilt_rate = np.abs(row.trajectory.platform.omega - sc.omega_v)
    assert tilt_rate.max() <= THR
    assert m["tilt_rate_over_limit_fraction"] == 0.0
    assert m["tilt_rate_overrides"] == 0 and m["braking_fallbacks"] == 0
    # The iteration cap bounds the work of a step.
    assert m["solver_iter_max"] <= MPCConfig().max_iter


def test_free_variant_tilts_beyond_the_threshold_on_the_dlc() -> None:
    sc = scenario_generator("iso3888-1-dlc").generate(seed=0, dt=DT)
    free = run(MPCFreeTilt(), sc, preview="hold").metrics
    bounded = run(MPC(), sc, preview="hold").metrics
    assert free is not None and bounded is not None
    # Golden values of mcabench 0.1's mpc row (docs/algorithms/mpc.md), 1e-3 relative.
    assert free["tuning_cost"] == pytest.approx(0.2797, rel=1e-3)
    assert free["tilt_rate_over_limit_fraction"] > 0.4
    assert bounded["tilt_rate_over_limit_fraction"] == 0.0
    # Sensed roll error: the bounded tilt stays near the threshold, the free one does not.
    assert bounded["sensed_omega_x_rmse_deg_s"] < 0.5 * free["sensed_omega_x_rmse_deg_s"]


def test_oracle_mpc_beats_every_other_builtin_on_the_dlc_force() -> None:
    sc = scenario_generator("iso3888-1-dlc").generate(seed=0, dt=DT)
    mpc = run(MPC(), sc, preview="oracle").metrics
    assert mpc is not None
    for other in ("no-motion", "classical-washout", "ppo"):
        m = run(make_algorithm(other), sc, preview="oracle").metrics
        assert m is not None
        assert mpc["sensed_f_y_rmse"] < m["sensed_f_y_rmse"]


def test_a_zero_reference_still_gives_exactly_zero_motion() -> None:
    zeros = np.zeros(200)
    row = run(MPC(), Scenario("zero", DT, zeros, zeros), preview="hold")
    assert row.trajectory is not None
    assert np.all(row.trajectory.platform.omega == 0.0) and np.all(row.trajectory.platform.a == 0.0)
