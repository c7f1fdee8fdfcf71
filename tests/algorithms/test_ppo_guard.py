"""The sway guard of ``ppo-guarded``: its stopping peak against the platform's integrator, any
action sequence kept inside, safe actions left alone, the shipped policy in a small workspace."""

from __future__ import annotations

import numpy as np
import pytest

from mcabench.algorithms.ppo import PPOConfig, PPOCueing
from mcabench.runner import RunConfig, run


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
    """The policy of ``ppo-guarded`` on a lane change in a 0.5 m workspace: it leaves it
    unguarded; guarded it stays inside the margin, and in the full workspace it moves as
    unguarded."""
    from mcabench import Workspace
    from mcabench.algorithms.ppo.policy import WIDE_POLICY
    from mcabench.registry import scenario_generator

    lane = scenario_generator("lane-change-random").generate(seed=1, dt=0.012)
    small = RunConfig(workspace=Workspace(y_max=0.5))
    name = WIDE_POLICY.name
    plain = run(PPOCueing(PPOConfig(policy=name)), lane, config=small)
    guarded = run(PPOCueing(PPOConfig(policy=name, guard=True, guard_margin=0.02)), lane,
                  config=small)  # fmt: skip
    assert plain.metrics is not None and guarded.metrics is not None
    assert plain.status == "violated" and plain.metrics["max_abs_y"] > 0.5
    assert guarded.status == "ok" and guarded.metrics["max_abs_y"] <= 0.48 + 1e-9
    full = run(PPOCueing(PPOConfig(policy=name, guard=True)), lane)
    unguarded = run(PPOCueing(PPOConfig(policy=name)), lane)
    assert full.metrics is not None and unguarded.metrics is not None
    assert full.metrics["sensed_f_y_rmse"] == unguarded.metrics["sensed_f_y_rmse"]
    with pytest.raises(ValueError, match="guard_margin"):
        PPOConfig(guard_margin=-1.0)


def test_batched_guard_equals_the_guard_row_by_row() -> None:
    """filter_batch (the training VecEnv) gives filter's value (the board) to the last bit,
    on states near and at the limit on both sides."""
    from mcabench.algorithms.ppo.guard import SwayGuard

    guard = SwayGuard(0.8, 0.1, 0.012)
    rng = np.random.default_rng(7)
    n = 3000
    y = rng.uniform(-0.8, 0.8, n)
    y[: n // 3] = np.sign(y[: n // 3]) * 0.8 * rng.uniform(0.97, 1.0, n // 3)
    v = rng.uniform(-1.0, 1.0, n)
    a = rng.uniform(-2.0, 2.0, n)
    da = rng.uniform(-0.1, 0.1, n)
    batch = guard.filter_batch(y, v, a, da)
    rows = np.array([guard.filter(*s) for s in zip(y, v, a, da, strict=True)])
    np.testing.assert_array_equal(batch, rows)
    assert 300 < np.count_nonzero(batch != da) < n  # both branches taken
    assert np.any((batch != da) & (y > 0)) and np.any((batch != da) & (y < 0))
