"""Classical washout: analytic properties of its filters and tilt coordination."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from mcabench import Scenario
from mcabench.algorithms.washout import ClassicalWashout, WashoutConfig, commands, design_filters
from mcabench.runner import run

DT = 0.012
G = 9.81
TILT_RATE = math.radians(3.0)


def _step_scenario(f: float = 1.0, seconds: float = 80.0) -> Scenario:
    n = round(seconds / DT)
    t = np.arange(n) * DT
    return Scenario("step", DT, np.where(t >= 1.0, f, 0.0), np.zeros(n))


def test_zero_input_gives_exactly_zero_motion() -> None:
    zeros = np.zeros(2000)
    row = run(ClassicalWashout(), Scenario("zero", DT, zeros, zeros))
    assert row.trajectory is not None
    p = row.trajectory.platform
    for signal in (p.y, p.v, p.a, p.phi, p.omega):
        assert np.all(signal == 0.0)


@pytest.mark.parametrize("f", [1.0, -2.0])
def test_step_washes_sway_out_and_settles_the_tilt(f: float) -> None:
    cfg = WashoutConfig()
    row = run(ClassicalWashout(cfg), _step_scenario(f))
    assert row.trajectory is not None
    p = row.trajectory.platform
    assert abs(p.y[-1]) < 1e-3 and abs(p.v[-1]) < 1e-4 and abs(p.a[-1]) < 1e-4
    assert p.phi[-1] == pytest.approx(math.asin(cfg.k_tilt * f / G), abs=1e-9)
    assert np.max(np.abs(p.omega)) <= TILT_RATE + 1e-12
    # The tilt moves in the direction of the force: the cue's sign is right.
    assert np.sign(p.phi[-1]) == np.sign(f)
    f_m = row.trajectory.f_m
    assert f_m[-1] == pytest.approx(cfg.k_tilt * f, abs=1e-6)


def test_second_order_high_pass_leaves_the_analytic_offset() -> None:
    cfg = WashoutConfig(hp_wb=None, k_tilt=0.0)
    row = run(ClassicalWashout(cfg), _step_scenario(1.0, 40.0))
    assert row.trajectory is not None
    assert row.trajectory.platform.y[-1] == pytest.approx(cfg.k_hp / cfg.hp_wn**2, rel=1e-3)


def test_discrete_filters_match_the_continuous_ones_in_the_driving_band() -> None:
    cfg = WashoutConfig()
    flt = design_filters(cfg, DT)
    w = 2 * np.pi * np.array([0.1, 0.5, 1.0, 2.0])
    wn, z, wb = cfg.hp_wn, cfg.hp_zeta, cfg.hp_wb
    assert wb is not None
    cont = {
        "hp": (
            [1, 0, 0, 0],
            np.polymul([1, 2 * z * wn, wn * wn], [1, wb]),
        ),
        "lp": ([cfg.lp_wn**2], [1, 2 * cfg.lp_zeta * cfg.lp_wn, cfg.lp_wn**2]),
        "roll": ([1, 0], [1, cfg.roll_wr]),
    }
    for name, (num, den) in cont.items():
        _, h_c = scipy.signal.freqs(num, den, worN=w)
        _, h_d = scipy.signal.freqz(*getattr(flt, name), worN=w * DT)
        # Bilinear frequency warping is (w dt / 2)^2 / 3 ~ 0.2% at 2 Hz, more near cut-offs.
        np.testing.assert_allclose(np.abs(h_d), np.abs(h_c), rtol=5e-3, err_msg=name)


@pytest.mark.parametrize("mode", ["relative", "tilt"])
def test_vectorised_commands_equal_the_step_by_step_replay(mode: str) -> None:
    rng = np.random.default_rng(5)
    n = 3000
    b, a = scipy.signal.butter(2, 1.5, fs=1 / DT)
    f = scipy.signal.lfilter(b, a, rng.normal(0, 3, n))
    w = scipy.signal.lfilter(b, a, rng.normal(0, 0.1, n))
    cfg = WashoutConfig(f_limit=2.5, limit_mode=mode)
    row = run(ClassicalWashout(cfg), Scenario("noise", DT, f, w))
    assert row.trajectory is not None
    a_vec, w_vec = commands(cfg, f, w, DT)
    np.testing.assert_allclose(a_vec, row.trajectory.platform.a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(w_vec, row.trajectory.platform.omega, rtol=0, atol=1e-9)
    excess = np.max(np.abs(w_vec - w))
    if mode == "relative":  # the limit holds on |omega - omega_v| and binds on this input
        assert excess == pytest.approx(cfg.tilt_rate_max, rel=1e-9)
    else:  # the tilt channel alone is limited; the roll high-pass adds to it
        assert excess > 1.2 * cfg.tilt_rate_max  # 0.0640 rad/s on this input


def test_describe_names_the_limit_it_honours() -> None:
    assert ClassicalWashout().describe()["honoured_limits"] == {"tilt_rate_deg_s": 3.0}
    tilt_only = ClassicalWashout(WashoutConfig(limit_mode="tilt")).describe()
    assert tilt_only["honoured_limits"] == {"tilt_coordination_rate_deg_s": 3.0}
    with pytest.raises(ValueError, match="limit_mode"):
        WashoutConfig(limit_mode="none")


def test_config_refuses_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ValueError, match="hp_wm"):
        WashoutConfig.from_dict({"hp_wm": 1.0})
    with pytest.raises(ValueError, match="hp_wn"):
        WashoutConfig(hp_wn=-1.0)
    with pytest.raises(ValueError, match="lp_wn"):
        WashoutConfig(lp_wn=float("nan"))
    assert WashoutConfig.from_dict({"k_hp": 0.3}).k_hp == 0.3
