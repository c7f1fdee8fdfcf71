"""MPC cueing: the QP against the scoring model and a reference solver, hard limits along
the closed loop, the fallbacks, and what the preview gains."""

from __future__ import annotations

import importlib
import math
import sys
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("casadi")
osqp = pytest.importorskip("osqp")

import casadi as ca  # noqa: E402

from mcabench import PlatformState, Scenario, Workspace  # noqa: E402
from mcabench.algorithms.mpc import (  # noqa: E402
    FREE_TILT_CONFIG,
    MPC,
    CueingQP,
    Limits,
    MPCConfig,
    MPCFreeTilt,
    build_qp,
    condense,
    osqp_settings,
    project,
    reference_solve,
)
from mcabench.algorithms.washout import ClassicalWashout  # noqa: E402
from mcabench.platform import advance, integrate  # noqa: E402
from mcabench.registry import scenario_generator  # noqa: E402
from mcabench.runner import RunConfig, RunResult, run  # noqa: E402
from mcabench.types import CueingSetup  # noqa: E402
from mcabench.vestibular import VestibularModel  # noqa: E402

DT = 0.012
G = 9.81
TIGHT = Workspace(y_max=0.3, v_max=0.5, a_max=2.0, omega_max=0.05)
"""A small platform on which the DLC drives every bound of the MPC."""


@pytest.fixture(scope="module")
def dlc() -> Scenario:
    return scenario_generator("iso3888-1-dlc").generate(seed=0, dt=DT)


def _qp(workspace: Workspace | None = None) -> CueingQP:
    return build_qp(MPCConfig(), DT, VestibularModel(), workspace or Workspace(), G)


def _params(
    qp: CueingQP, platform: tuple[float, float, float], f_amp: float, xe: bool = True
) -> np.ndarray:
    """A state mid-manoeuvre and a 0.4 Hz reference over the horizon."""
    t = np.arange(qp.n_cycles) * DT
    ref = np.column_stack(
        (f_amp * np.sin(2 * np.pi * 0.4 * t + 0.5), 0.03 * np.cos(2 * np.pi * 0.4 * t))
    )
    x0 = np.zeros(qp.n_x)
    x0[:3] = platform
    if xe:
        x0[3:] = [0.05, -0.02, 0.01, 0.003]
    return qp.parameters(x0, (0.3, 0.01), ref)


def _bounds(qp: CueingQP, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OSQP's l and u for parameters ``p``: dynamics, limits and the tilt band."""
    b = (qp.M @ p)[qp.n_var :]
    lo, hi = qp.l_in.copy(), qp.u_in.copy()
    if qp.n_slack:
        omega_ref = p[qp.n_x + 2 :].reshape(-1, 2)[:, 1]
        lo[qp.tilt_rows], hi[qp.tilt_rows] = qp.tilt_bounds(omega_ref)
    return np.concatenate((b, lo)), np.concatenate((b, hi))


def _osqp(qp: CueingQP, p: np.ndarray, settings: dict[str, Any]) -> SimpleNamespace:
    qb = qp.M @ p
    solver = osqp.OSQP()
    solver.setup(qp.P, qb[: qp.n_var], qp.A, *_bounds(qp, p), **settings)
    return solver.solve(raise_error=False)


def _osqp_condensed(qp: CueingQP, p: np.ndarray, settings: dict[str, Any]) -> SimpleNamespace:
    """OSQP on the condensed QP (what the controller solves); ``x`` the full plan ``z``."""
    c = condense(qp)
    lo, hi = (bound[qp.n_eq :] for bound in _bounds(qp, p))
    qf = c.M @ p
    q, shift = qf[: c.n_w], qf[c.n_w :]
    solver = osqp.OSQP()
    solver.setup(c.P, q, c.A, lo - shift, hi - shift, **settings)
    res = solver.solve(raise_error=False)
    n_u = 2 * qp.n_blocks
    b = (qp.M @ p)[qp.n_var :]
    z = np.concatenate((res.x[:n_u], qp.X_from_b @ b - qp.X_from_u @ res.x[:n_u], res.x[n_u:]))
    return SimpleNamespace(x=z, info=res.info)


def _cost(qp: CueingQP) -> ca.Function:
    s = qp.symbolic
    return ca.Function("cost", [s["z"], s["p"]], [s["f"]])


# -- the problem ------------------------------------------------------------------------


def test_horizon_covers_the_lookahead_and_sizes_the_preview() -> None:
    cfg = MPCConfig()
    blocks = cfg.blocks(DT)
    assert blocks[: cfg.lead_steps] == (1,) * cfg.lead_steps
    assert sum(blocks) * DT >= 2.4
    assert MPC().preview_steps == sum(blocks) - 1 == 201
    assert len(blocks) == 16  # 2 cycles, 8 blocks of 120 ms, 6 of 240 ms
    free = FREE_TILT_CONFIG.blocks(DT)  # mcabench 0.1's: 2 cycles, 10 of 96 ms, 8 of 192 ms
    assert MPCFreeTilt().preview_steps == sum(free) - 1 == 209 and len(free) == 20


def test_prediction_cost_is_the_scoring_model_on_the_linear_tilt() -> None:
    # The cost of any plan, computed outside CasADi from mcabench's own platform integrator
    # and vestibular filters (with f_m = a + g phi'), equals the QP's cost of that plan.
    cfg = MPCConfig()
    qp = _qp()
    rng = np.random.default_rng(3)
    p = _params(qp, (0.1, -0.2, 0.03), 1.5, xe=False)  # the filters start from rest
    u = rng.normal(0.0, [1.0, 0.05], size=(qp.n_blocks, 2))
    a, w = np.repeat(u, qp.blocks, axis=0).T
    traj = integrate(a, w, DT, PlatformState(y=0.1, v=-0.2, phi=0.03))
    ref = p[qp.n_x + 2 :].reshape(-1, 2)
    e_f, e_w = VestibularModel().sense(a + G * traj.phi - ref[:, 0], w - ref[:, 1])
    u_prev = np.vstack(([0.3, 0.01], u[:-1]))
    spacing = 0.5 * (np.array(qp.blocks) + np.array((1, *qp.blocks[:-1])))
    du2 = ((u - u_prev) ** 2 / spacing[:, None]).sum(axis=0)
    expected = (
        cfg.w_f * np.sum(e_f**2)
        + cfg.w_omega * np.sum(e_w**2)
        + cfg.w_y * np.sum(traj.y**2)
        + cfg.w_v * np.sum(traj.v**2)
        + cfg.w_phi * np.sum(traj.phi**2)
        + cfg.w_a * np.sum(a**2)
        + cfg.w_w * np.sum(w**2)
        + cfg.w_da * du2[0]
        + cfg.w_dw * du2[1]
        + cfg.terminal_y * traj.y[-1] ** 2
        + cfg.terminal_v * traj.v[-1] ** 2
        + cfg.terminal_phi * traj.phi[-1] ** 2
    )
    # The states of the plan, from the exported dynamics.
    qb = qp.M @ p
    x = qp.X_from_b @ qb[qp.n_var :] - qp.X_from_u @ u.ravel()
    z = np.concatenate((u.ravel(), x, np.zeros(qp.n_slack)))  # zero slack costs nothing
    cost = _cost(qp)
    assert float(cost(z, p)) == pytest.approx(expected, rel=1e-9)
    # The exported matrices are the same quadratic: J(z) - J(0) = z'Pz/2 + q'z.
    P = (qp.P + qp.P.T - sp.diags(qp.P.diagonal())).tocsr()
    quad = 0.5 * z @ (P @ z) + qb[: qp.n_var] @ z
    assert quad == pytest.approx(float(cost(z, p)) - float(cost(np.zeros_like(z), p)), rel=1e-9)
    # And the plan's end state is the integrator's.
    assert x[-qp.n_x :][:3] == pytest.approx([traj.y[-1], traj.v[-1], traj.phi[-1]], abs=1e-9)


@pytest.mark.parametrize(
    ("workspace", "platform", "f_amp", "active_min"),
    [
        (None, (0.1, 0.2, 0.02), 1.5, 0),  # mid-manoeuvre, no bound active
        (None, (0.9, 0.6, 0.05), 2.0, 1),  # heading for the sway limit: stoppability active
        (TIGHT, (0.1, 0.2, 0.02), 1.5, 5),  # small platform: rate and sway bounds active
    ],
)
def test_osqp_matches_the_reference_solver(
    workspace: Workspace | None,
    platform: tuple[float, float, float],
    f_amp: float,
    active_min: int,
) -> None:
    qp = _qp(workspace)
    p = _params(qp, platform, f_amp)
    z_ref = reference_solve(qp, p, "ipopt")
    lo, hi = (bound[qp.n_eq :] for bound in _bounds(qp, p))
    a_in = qp.A[qp.n_eq :] @ z_ref
    active = np.sum((a_in > hi - 1e-6) | (a_in < lo + 1e-6))
    assert active >= active_min
    # OSQP on the exported matrices, solved tightly, is the reference solution.
    tight_settings = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000, "verbose": False}
    tight = _osqp(qp, p, tight_settings)
    assert tight.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    np.testing.assert_allclose(tight.x, z_ref, atol=1e-6)
    # The condensed QP (states eliminated) is the same problem: the same minimiser.
    tight_c = _osqp_condensed(qp, p, tight_settings)
    assert tight_c.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    np.testing.assert_allclose(tight_c.x, z_ref, atol=1e-6)
    # At the controller's tolerance (here cold-started, on the condensed QP the controller
    # solves), the first command is close and the objective within 2%; the small bound
    # overshoot is what the projection removes. (The same eps is looser on the condensed QP
    # than on the sparse one, whose cold-started first command was within 0.06 m/s^2 and
    # 1e-3 rad/s and cost within 1%: measured 0.03-0.09 m/s^2, 0.3-1.6e-3 rad/s, 0.1-1.4%.)
    ctl = _osqp_condensed(qp, p, osqp_settings(MPCConfig()) | {"max_iter": 4000})
    assert ctl.info.status_val == osqp.SolverStatus.OSQP_SOLVED
    assert abs(ctl.x[0] - z_ref[0]) < 0.12  # m/s^2
    assert abs(ctl.x[1] - z_ref[1]) < 2.5e-3  # rad/s
    cost = _cost(qp)
    j_ref, j_ctl = float(cost(z_ref, p)), float(cost(ctl.x, p))
    assert j_ctl == pytest.approx(j_ref, rel=0.02, abs=1e-3)
    # The sparse QP (mpc-free-tilt's) at its own settings keeps the tighter figures.
    sparse = _osqp(qp, p, osqp_settings(FREE_TILT_CONFIG) | {"max_iter": 4000})
    assert abs(sparse.x[0] - z_ref[0]) < 0.06
    assert abs(sparse.x[1] - z_ref[1]) < 1e-3
    assert float(cost(sparse.x, p)) == pytest.approx(j_ref, rel=0.01, abs=1e-3)


def test_qpoases_agrees_with_ipopt() -> None:
    qp = _qp(TIGHT)
    p = _params(qp, (0.1, 0.2, 0.02), 1.5)
    np.testing.assert_allclose(
        reference_solve(qp, p, "qpoases"), reference_solve(qp, p, "ipopt"), atol=1e-6
    )


# -- the projection ----------------------------------------------------------------------


def test_projection_keeps_every_limit_and_is_never_empty() -> None:
    # From any state that meets the limits, every projected command (wild ones included)
    # lands inside them again: the set is invariant, so the platform can always stop.
    limits = Limits.of(MPCConfig(), Workspace())
    rng = np.random.default_rng(11)
    n_inside = 0
    for _ in range(20000):
        y = rng.uniform(-1.2, 1.2)
        v = rng.uniform(-1.5, 1.5)
        phi = rng.uniform(-0.35, 0.35)
        if abs(y + limits.t_stop * v) > limits.y_max:
            continue  # not a state the controller can be in
        n_inside += 1
        a_in, w_in = rng.normal(0.0, [8.0, 0.8])
        a, w, feasible = project(a_in, w_in, PlatformState(y=y, v=v, phi=phi), limits, DT)
        assert feasible
        y1, v1, phi1 = advance(y, v, phi, a, w, DT)
        assert abs(a) <= limits.a_max and abs(w) <= limits.omega_max
        assert abs(y1) <= limits.y_max and abs(v1) <= limits.v_max
        assert abs(phi1) <= limits.phi_max
        assert abs(y1 + limits.t_stop * v1) <= limits.y_max
    assert n_inside > 10000
    # A command inside the box is left alone; an overshoot of a bound is clipped to it.
    state = PlatformState(y=0.1, v=0.2, phi=0.05)
    assert project(1.0, 0.1, state, limits, DT)[:2] == (1.0, 0.1)
    assert project(1.0, 0.55, state, limits, DT)[1] == pytest.approx(0.5, abs=1e-8)
    assert project(1.0, 0.55, state, limits, DT)[1] <= 0.5


# -- the closed loop ----------------------------------------------------------------------


def _check_limits(row: RunResult, workspace: Workspace) -> None:
    """Every hard limit of the MPC and the workspace held at every step, exactly."""
    assert row.status == "ok" and row.metrics is not None and row.trajectory is not None
    assert row.metrics["workspace_violations"] == 0
    p = row.trajectory.platform
    cfg = MPCConfig()
    a_max = min(cfg.a_max, workspace.a_max or math.inf)
    v_max = min(cfg.v_max, workspace.v_max or math.inf)
    assert np.max(np.abs(p.y)) <= workspace.y_max
    assert np.max(np.abs(p.v)) <= v_max
    assert np.max(np.abs(p.a)) <= a_max
    assert np.max(np.abs(p.phi)) <= min(cfg.phi_max, workspace.phi_max)
    assert np.max(np.abs(p.omega)) <= min(cfg.omega_max, workspace.omega_max or math.inf)
    # Stoppability: moving outwards, braking at a_brake stops in time.
    a_brake = min(cfg.a_brake, a_max)
    outward = np.sign(p.v) == np.sign(p.y)
    room = workspace.y_max - np.abs(p.y)
    assert np.all(p.v[outward] ** 2 <= 2 * a_brake * room[outward] + 1e-12)


@pytest.mark.parametrize("preview", ["oracle", "hold"])
def test_hard_limits_hold_exactly_on_a_small_platform(dlc: Scenario, preview: str) -> None:
    row = run(MPC(), dlc, preview=preview, config=RunConfig(workspace=TIGHT))
    _check_limits(row, TIGHT)
    assert row.metrics is not None
    # The roll-rate bound is reached, and OSQP's solution overshot the bounds often enough
    # that the projection had work to do.
    assert np.max(np.abs(row.trajectory.platform.omega)) > 0.999 * 0.05
    assert row.metrics["projected_commands"] > 10


@pytest.mark.parametrize("preview", ["oracle", "hold"])
def test_an_impossible_reference_stays_inside(preview: str) -> None:
    # 5 m/s^2 for 30 s: beyond tilt (g sin 0.35 = 3.4 m/s^2) and beyond any sway.
    n = round(31.0 / DT)
    t = np.arange(n) * DT
    scenario = Scenario("impossible", DT, np.where(t >= 1.0, 5.0, 0.0), np.zeros(n))
    row = run(MPC(), scenario, preview=preview)
    _check_limits(row, Workspace())
    p = row.trajectory.platform
    # The sustained part is held by the largest tilt allowed, the sway washes back.
    assert p.phi[-1] == pytest.approx(MPCConfig().phi_max, abs=1e-3)
    assert abs(p.y[-1]) < 0.2 and abs(p.v[-1]) < 1e-3
    # OSQP may miss its tolerance at the onset; those cycles are counted and followed the plan.
    assert 0 <= row.metrics["solver_failures"] <= 5


class _FailsAfter:
    """Counts the solves; every one after the first ``n_ok`` is reported as unconverged."""

    def __init__(self, n_ok: int) -> None:
        self.n_ok, self.calls = n_ok, 0


class _FailingMPC(MPC):
    status = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE)

    def reset(self, *, setup: CueingSetup) -> None:
        super().reset(setup=setup)
        self.stub = _FailsAfter(n_ok=300)

    def _solve(self, z0: Any, y0: Any) -> Any:
        status, iters, x, y = super()._solve(z0, y0)
        self.stub.calls += 1
        if self.stub.calls > self.stub.n_ok:
            status = self.status
        return status, iters, x, y


class _CappedMPC(_FailingMPC):
    status = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)


def test_solver_failures_follow_the_last_plan_then_brake(dlc: Scenario) -> None:
    alg = _FailingMPC()
    row = run(alg, dlc, preview="oracle")
    _check_limits(row, Workspace())
    m = row.metrics
    assert m is not None
    failures = alg.stub.calls - 300
    assert m["solver_failures"] == failures > 1000
    # The last plan covers 202 cycles; from the 202nd failure on, the platform brakes.
    n_cycles = sum(MPCConfig().blocks(DT))
    assert m["braking_fallbacks"] == failures - (n_cycles - 1)
    assert abs(row.trajectory.platform.v[-1]) < 1e-3


def test_an_iterate_at_the_iteration_cap_is_applied_and_counted(dlc: Scenario) -> None:
    # With use_capped (the default), a solve stopped at max_iter is no failure: its
    # iterate, projected, is the command, so the platform does not brake.
    alg = _CappedMPC()
    row = run(alg, dlc, preview="oracle")
    _check_limits(row, Workspace())
    m = row.metrics
    assert m is not None
    assert m["solver_capped"] == alg.stub.calls - 300 > 1000
    assert m["solver_failures"] == m["braking_fallbacks"] == 0
    free = _CappedMPC(MPCConfig(use_capped=False))  # the same status is a failure there
    assert run(free, dlc, preview="oracle").metrics["solver_failures"] > 1000


def test_zero_reference_gives_exactly_zero_motion() -> None:
    zeros = np.zeros(300)
    row = run(MPC(), Scenario("zero", DT, zeros, zeros), preview="oracle")
    p = row.trajectory.platform
    for signal in (p.y, p.v, p.a, p.phi, p.omega):
        assert np.all(signal == 0.0)
    assert row.metrics["solver_failures"] == 0


def test_oracle_preview_beats_the_washout_and_the_held_preview(dlc: Scenario) -> None:
    oracle = run(MPC(), dlc, preview="oracle").metrics
    hold = run(MPC(), dlc, preview="hold").metrics
    washout = run(ClassicalWashout(), dlc, preview="none").metrics
    assert oracle is not None and hold is not None and washout is not None
    assert oracle["sensed_f_y_rmse"] < 0.2 * washout["sensed_f_y_rmse"]
    assert oracle["sensed_f_y_rmse"] < 0.5 * hold["sensed_f_y_rmse"]
    assert oracle["tuning_cost"] < hold["tuning_cost"]
    assert oracle["tuning_cost"] < washout["tuning_cost"]
    assert oracle["solver_failures"] == hold["solver_failures"] == 0
    # Held preview with the tilt rate at 3 deg/s: a force believed to last 2.5 s can no
    # longer be made by a fast tilt, and the sensed force is worse than the washout's.
    free_hold = run(MPCFreeTilt(), dlc, preview="hold").metrics
    assert free_hold is not None
    assert free_hold["tuning_cost"] < washout["tuning_cost"] < hold["tuning_cost"]


def test_cue_scale_plans_the_scaled_reference(dlc: Scenario) -> None:
    """``cue_scale`` k is MPC on the reference with its force scaled by k, to the bit; the
    run is scored against the reference itself, whose force the cue then undershoots."""
    from dataclasses import replace

    k = 0.7
    scaled_dlc = replace(dlc, f_v=k * dlc.f_v)
    aimed = run(MPC(MPCConfig(cue_scale=k)), dlc, preview="oracle")
    plain = run(MPC(), scaled_dlc, preview="oracle")
    full = run(MPC(), dlc, preview="oracle")
    tracks = [r.trajectory.tracks["lateral"].platform for r in (aimed, plain)]  # type: ignore[union-attr]
    for name in ("a", "omega"):
        assert np.array_equal(getattr(tracks[0], name), getattr(tracks[1], name)), name
    assert aimed.metrics is not None and full.metrics is not None
    assert aimed.metrics["sensed_f_y_gain"] < full.metrics["sensed_f_y_gain"]
    assert aimed.metrics["max_abs_y"] < full.metrics["max_abs_y"]
    with pytest.raises(ValueError, match="cue_scale"):
        MPCConfig(cue_scale=0.0)


# -- configuration and packaging ----------------------------------------------------------


def test_config_rejects_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ValueError, match="unknown MPCConfig keys: w_ff"):
        MPCConfig.from_dict({"w_ff": 1.0})
    with pytest.raises(ValueError, match="a_brake"):
        MPCConfig(a_brake=8.0, a_max=6.0)
    with pytest.raises(ValueError, match="lead_steps"):
        MPCConfig(lead_steps=1.5)
    assert MPCConfig.from_dict({"w_y": 0.1}).w_y == 0.1


def test_missing_extra_names_the_install_command(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in [m for m in sys.modules if m.startswith("mcabench.algorithms.mpc")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "osqp", None)  # what a missing package looks like
    with pytest.raises(ImportError, match=r"osqp is missing.*pip install mcabench\[mpc\]"):
        importlib.import_module("mcabench.algorithms.mpc")


def test_the_qp_read_from_the_cache_folder_is_the_derived_one_bit_for_bit(
    dlc: Scenario, tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mcabench.algorithms.mpc import qp_files

    monkeypatch.setenv("MCABENCH_CACHE", str(tmp_path))
    built = _qp(TIGHT)
    path = tmp_path / "qp.npz"
    qp_files.save_qp(built, path)
    read = qp_files.load_qp(path)
    assert read.symbolic is None and read.limits == built.limits and read.blocks == built.blocks
    for name in ("P", "A", "M"):
        a, b = getattr(read, name), getattr(built, name)
        assert type(a) is type(b) and a.shape == b.shape and (a != b).nnz == 0, name
    for name in ("l_in", "u_in", "X_from_b", "X_from_u", "Av", "Bv", "tilt_rows", "tilt_starts"):
        np.testing.assert_array_equal(getattr(read, name), getattr(built, name), err_msg=name)
        assert getattr(read, name).dtype == getattr(built, name).dtype, name
    with pytest.raises(ValueError, match="cache folder"):
        reference_solve(read, np.zeros(read.n_p))

    # A row reset from an empty cache derives and writes the QP; the next process (here:
    # an emptied in-memory cache) reads it back and gives the same commands exactly.
    rows = []
    for _ in range(2):
        monkeypatch.setattr(qp_files, "_QP_CACHE", {})
        rows.append(run(MPC(), dlc, preview="oracle"))
    files = list((tmp_path / "mpc-qp").glob("*.npz"))
    assert len(files) == 1
    np.testing.assert_array_equal(rows[0].trajectory.platform.a, rows[1].trajectory.platform.a)
    np.testing.assert_array_equal(
        rows[0].trajectory.platform.omega, rows[1].trajectory.platform.omega
    )

    # An unreadable file is derived again and replaced.
    files[0].write_bytes(b"not a QP")
    monkeypatch.setattr(qp_files, "_QP_CACHE", {})
    again = run(MPC(), dlc, preview="oracle")
    np.testing.assert_array_equal(again.trajectory.platform.a, rows[0].trajectory.platform.a)
    assert qp_files.load_qp(files[0]).n_p == built.n_p


def test_the_cache_key_follows_every_input_of_the_qp() -> None:
    from mcabench.algorithms.mpc.qp_files import qp_key

    base = (MPCConfig(), DT, VestibularModel(), "lateral", Workspace(), G)
    key = qp_key(*base)
    assert qp_key(*base) == key
    changed = [
        (MPCConfig(w_f=2.0), *base[1:]),
        (base[0], 0.01, *base[2:]),
        (*base[:2], VestibularModel("reid-nahon"), *base[3:]),
        (*base[:3], "longitudinal", *base[4:]),
        (*base[:4], TIGHT, G),
        (*base[:5], 9.8),
    ]
    assert len({qp_key(*c) for c in changed} | {key}) == len(changed) + 1


def test_the_cache_key_follows_the_vestibular_models_numbers_not_only_its_name(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An edit of a preset's transfer function (same name) must not read the old QP."""
    from dataclasses import replace

    from mcabench import vestibular
    from mcabench.algorithms.mpc.qp_files import qp_key

    model = VestibularModel()
    key = qp_key(MPCConfig(), DT, model, "lateral", Workspace(), G)
    original = vestibular.PRESETS["telban2005"]

    def slower(pair: str) -> vestibular.VestibularPreset:
        preset = original(pair)
        return replace(preset, otolith=preset.otolith * 0.9)

    monkeypatch.setitem(vestibular.PRESETS, "telban2005", slower)  # the same name, edited
    edited = VestibularModel()
    assert edited.name == model.name
    assert qp_key(MPCConfig(), DT, edited, "lateral", Workspace(), G) != key
