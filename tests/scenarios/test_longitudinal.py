"""Tests of the longitudinal and combined scenarios: pitch model, driver, the three runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mcabench import Scenario, ScenarioGenerator
from mcabench.constants import GRAVITY
from mcabench.scenarios.longitudinal import (
    BRAKE_RANDOM,
    EMERGENCY_BRAKE,
    LANE_CHANGE_BRAKING,
    PitchParams,
    PowertrainParams,
    combined_trajectory,
    emergency_trajectory,
    sample_speed_change,
    simulate_longitudinal,
)

P = PitchParams()
H = 0.001

# Hand-evaluated from the defaults (m_s 1300, h 0.5, I_yy 2300, k_theta 190e3, c_theta 17.5e3).
K_EFF = 190e3 - 1300 * GRAVITY * 0.5  # net pitch stiffness, N m/rad
J = 2300 + 1300 * 0.5**2  # pitch inertia about the pitch axis, kg m^2
GRADIENT = 1300 * 0.5 / K_EFF  # rad of nose-down pitch per m/s^2 of deceleration
WN = math.sqrt(K_EFF / J)
ZETA = 17.5e3 / (2 * math.sqrt(K_EFF * J))


def _profile(v0: float, accel: float, start: float, duration: float):
    """A step of ``accel`` from ``start`` s on, with the speed it implies, on the 1 ms grid."""
    t = np.arange(round(duration / H) + 1) * H
    a_ref = np.where(t >= start, accel, 0.0)
    return v0 + accel * np.clip(t - start, 0.0, None), a_ref


# --- pitch model -------------------------------------------------------------------------


def test_pitch_parameter_oracles() -> None:
    assert P.pitch_gradient == pytest.approx(GRADIENT, rel=1e-12)
    assert P.pitch_natural_frequency == pytest.approx(WN, rel=1e-12)
    assert P.pitch_damping_ratio == pytest.approx(ZETA, rel=1e-12)
    # a plausible passenger car: 1-3 deg/g, 1.2-1.8 Hz, damping 0.3-0.5
    assert math.degrees(GRADIENT * GRAVITY) == pytest.approx(1.990, abs=1e-3)
    assert WN / (2 * math.pi) == pytest.approx(1.331, abs=1e-3)
    assert ZETA == pytest.approx(0.3985, abs=1e-4)


def test_pitch_eigenvalues() -> None:
    a, b = P.matrices()
    lam = np.linalg.eigvals(a)
    assert np.all(lam.real < 0) and np.all(lam.imag != 0)
    assert np.abs(lam) == pytest.approx([WN, WN], rel=1e-12)
    assert -lam.real / np.abs(lam) == pytest.approx([ZETA, ZETA], rel=1e-12)
    assert b[1] == pytest.approx(-1300 * 0.5 / J)  # braking (a_x < 0) pushes the nose down


@pytest.mark.parametrize("decel", [1.0, 3.0, 6.0])
def test_steady_braking_pitch_gradient(decel: float) -> None:
    """Hold a deceleration until the pitch settles: theta_ss = m_s h decel / (k - m_s g h)."""
    v0 = 10.0 + 10.0 * decel  # a long straight: 10 s of braking, 10 m/s left
    tr = simulate_longitudinal(*_profile(v0, -decel, 1.0, 11.0))
    theta_ss = 1300 * 0.5 * decel / K_EFF
    assert tr.v[-1] == pytest.approx(10.0, abs=1e-6)  # the driver tracks v_ref
    assert tr.a_x[-1] == pytest.approx(-decel, rel=1e-7)
    assert tr.theta[-1] == pytest.approx(theta_ss, rel=1e-7)  # nose down
    assert tr.theta_dot[-1] == pytest.approx(0.0, abs=1e-9)
    assert tr.f_x[-1] == pytest.approx(-decel - GRAVITY * math.sin(theta_ss), rel=1e-7)
    assert np.all(tr.f_x <= 1e-12) and np.all(tr.theta >= -1e-12)  # braking: f_x < 0, dive
    # the pitch amplifies the braking cue: |f_x| / |a_x| = 1 + g * gradient (+3.5 %)
    assert tr.f_x[-1] / tr.a_x[-1] == pytest.approx(1 + GRAVITY * GRADIENT, rel=1e-4)


def test_acceleration_squats_and_traction_limit() -> None:
    tr = simulate_longitudinal(*_profile(10.0, 2.0, 0.5, 8.0))
    assert tr.theta[-1] == pytest.approx(-2.0 * GRADIENT, rel=1e-6)  # nose up
    assert tr.f_x[-1] > 2.0 and np.all(tr.f_x >= -1e-12)
    hard = simulate_longitudinal(*_profile(10.0, 6.0, 0.5, 3.0))
    assert np.max(hard.a_cmd) == 4.0 and np.max(hard.a_x) <= 4.0  # max traction 4 m/s^2
    brake = simulate_longitudinal(*_profile(30.0, -12.0, 0.5, 2.0))
    assert np.min(brake.a_cmd) == -9.5 and np.min(brake.a_x) >= -9.5  # max braking


def test_speed_never_negative_and_the_stop_ends_the_deceleration() -> None:
    """A profile that asks for negative speed: the car stops and stays stopped."""
    tr = simulate_longitudinal(*_profile(5.0, -3.0, 0.5, 6.0))
    assert np.all(tr.v >= 0.0)
    stop = int(np.argmax(tr.v == 0.0))
    assert 0 < stop and np.all(tr.v[stop:] == 0.0)
    assert tr.t[stop] == pytest.approx(0.5 + 5.0 / 3.0, abs=0.2)
    assert np.all(tr.a_x[stop:] == 0.0) and tr.a_x[stop - 1] < -2.5  # ends abruptly


def test_free_pitch_after_the_stop_matches_the_eigenvalues() -> None:
    """After the stop a_x = 0: the pitch rings freely at the damped frequency of the model."""
    tr = emergency_trajectory()
    stop = int(np.argmax(tr.v == 0.0))
    rate = tr.theta_dot[stop + 1 :]
    ext = np.where(np.diff(np.sign(rate)) != 0)[0][:4]  # extrema of theta
    wd = WN * math.sqrt(1 - ZETA**2)
    assert np.diff(tr.t[stop + 1 :][ext]) == pytest.approx(np.full(3, math.pi / wd), abs=2e-3)
    peaks = tr.theta[stop + 1 :][ext]
    assert np.all(peaks[:-1] * peaks[1:] < 0)  # alternate signs, the first nose up
    decrement = math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2))  # 0.255 per half period
    assert np.abs(peaks[1:3] / peaks[:2]) == pytest.approx([decrement] * 2, rel=0.01)


# --- emergency-brake ---------------------------------------------------------------------


def test_emergency_brake() -> None:
    sc = EMERGENCY_BRAKE.generate(seed=0, dt=0.012)
    assert isinstance(EMERGENCY_BRAKE, ScenarioGenerator) and isinstance(sc, Scenario)
    assert sc.name == "emergency-brake" and not EMERGENCY_BRAKE.seeded and sc.seed is None
    assert sc.axis_pairs == ("longitudinal",) and sc.f_v is None and sc.omega_v is None
    assert EMERGENCY_BRAKE.generate(seed=9, dt=0.012).content_hash() == sc.content_hash()
    assert sc.n_steps == 729  # 2 s + 0.125 s + 0.15 s lag + 27.78 / 8 s + 3 s = 8.747 s
    json.dumps(sc.provenance)
    tr = emergency_trajectory()
    assert tr.v[0] == pytest.approx(100 / 3.6) and tr.v[-1] == 0.0  # standstill
    stop = int(np.argmax(tr.v == 0.0))
    assert tr.t[-1] - tr.t[stop] == pytest.approx(3.0, abs=0.02)  # 3 s at rest
    assert np.min(tr.a_x) == pytest.approx(-8.0, abs=1e-6) and np.min(tr.a_cmd) == -8.0
    # measured: f_x -8.28 m/s^2, omega_y +4.95 deg/s at the onset, -8.19 deg/s at the stop
    assert 8.0 <= np.max(np.abs(sc.f_x)) <= 8.6
    assert np.min(sc.f_x) == pytest.approx(-8.0 - GRAVITY * math.sin(8.0 * GRADIENT), abs=0.02)
    onset, rebound = tr.omega_y[:stop], tr.omega_y[stop:]
    assert math.degrees(np.max(onset)) == pytest.approx(4.95, abs=0.05)
    assert math.degrees(np.min(rebound)) == pytest.approx(-8.19, abs=0.05)
    assert np.argmax(onset) < 2700  # the dive starts within 0.7 s of the brake onset (2 s)
    assert np.max(tr.theta) == pytest.approx(math.radians(1.75), abs=math.radians(0.01))
    assert np.min(tr.theta[stop:]) < -math.radians(0.4)  # rebound: nose up after the stop
    assert np.max(sc.f_x) < 0.1  # only the rebound's -g sin(theta) is ever positive


# --- brake-random ------------------------------------------------------------------------


def test_brake_random_shape_and_determinism() -> None:
    a = BRAKE_RANDOM.generate(seed=3, dt=0.012)
    assert BRAKE_RANDOM.seeded and a.name == "brake-random" and a.seed == 3
    assert a.axis_pairs == ("longitudinal",) and a.f_v is None
    assert a.n_steps == 5 * 1667 and a.provenance["section_steps"] == 1667
    assert np.all(np.isfinite(a.f_x)) and np.all(np.isfinite(a.omega_y))
    b = BRAKE_RANDOM.generate(seed=3, dt=0.012)
    assert np.array_equal(a.f_x, b.f_x) and np.array_equal(a.omega_y, b.omega_y)
    c = BRAKE_RANDOM.generate(seed=4, dt=0.012)
    assert not np.array_equal(a.f_x, c.f_x)
    json.dumps(a.provenance)
    assert len(a.provenance["sections"]) == 5


def test_brake_random_sections_follow_provenance() -> None:
    dt = 0.012
    sc = BRAKE_RANDOM.generate(seed=11, dt=dt)
    secs = sc.provenance["sections"]
    assert secs[0]["v_start"] == sc.provenance["start_speed_m_s"]
    assert 15.0 <= secs[0]["v_start"] <= 25.0
    for i, s in enumerate(secs):
        lo, hi = (1.0, 6.0) if s["kind"] == "braking" else (1.0, 3.5)
        assert lo <= s["peak"] <= hi and 2.0 <= s["duration"] <= 5.0
        assert 0.0 <= s["start_time"] and s["start_time"] + s["duration"] + 3.0 <= 20.004
        assert (s["v_end"] < s["v_start"]) == (s["kind"] == "braking")
        assert s["peak"] == pytest.approx(1.875 * abs(s["v_end"] - s["v_start"]) / s["duration"])
        if i:
            assert s["v_start"] == secs[i - 1]["v_end"]  # the speed runs on across sections
        # the cue peaks midway with the manoeuvre's sign: |a_x| (1 + g gradient)
        mid = round((i * 1667 * dt + s["start_time"] + s["duration"] / 2) / dt)
        sign = -1.0 if s["kind"] == "braking" else 1.0
        expected = sign * s["peak"] * (1 + GRAVITY * GRADIENT)
        assert sc.f_x[mid] == pytest.approx(expected, rel=2e-3)
        quiet = sc.f_x[i * 1667 : i * 1667 + round(s["start_time"] / dt)]
        assert np.all(np.abs(quiet) < 1e-5)  # nothing before the section's manoeuvre


def test_brake_random_speed_range() -> None:
    # the profile: 2,000 episodes of draws stay inside 5-40 m/s
    v_all = []
    for seed in range(2000):
        rng = np.random.default_rng(seed)
        v = float(rng.uniform(15.0, 25.0))
        for _ in range(5):
            v = sample_speed_change(rng, v).v_end
            v_all.append(v)
    assert 5.0 <= min(v_all) and max(v_all) <= 40.0
    assert min(v_all) < 5.5 and max(v_all) > 38.0  # the range is used, not just the middle
    # the car: speed rebuilt from the scenario's signals (theta = int omega_y,
    # a_x = f_x + g sin theta, v = v0 + int a_x) follows the profile and stays in range
    for seed in (1, 2):
        sc = BRAKE_RANDOM.generate(seed=seed, dt=0.006)
        theta = np.concatenate(([0.0], np.cumsum(sc.omega_y[:-1]) * sc.dt))
        a_x = sc.f_x + GRAVITY * np.sin(theta)
        v = sc.provenance["start_speed_m_s"] + np.concatenate(([0.0], np.cumsum(a_x[:-1]))) * sc.dt
        assert 4.9 <= np.min(v) and np.max(v) <= 40.1
        for i, s in enumerate(sc.provenance["sections"]):
            assert v[(i + 1) * 3334 - 1] == pytest.approx(s["v_end"], abs=0.05)


def test_brake_random_dt_independence() -> None:
    a = BRAKE_RANDOM.generate(seed=5, dt=0.012)
    b = BRAKE_RANDOM.generate(seed=5, dt=0.006)
    assert a.provenance["sections"] == b.provenance["sections"]  # times drawn in seconds
    assert b.n_steps == 2 * a.n_steps == 16670
    np.testing.assert_allclose(b.f_x[::2], a.f_x, atol=1e-9)
    np.testing.assert_allclose(b.omega_y[::2], a.omega_y, atol=1e-9)
    c = BRAKE_RANDOM.generate(seed=5, dt=0.024)  # 834-step sections of 20.016 s
    assert c.provenance["sections"] == a.provenance["sections"] and c.n_steps == 5 * 834
    assert np.max(np.abs(c.f_x)) == pytest.approx(np.max(np.abs(a.f_x)), rel=0.01)


# --- lane-change-braking -----------------------------------------------------------------


def test_lane_change_braking_channels_and_manoeuvre() -> None:
    sc = LANE_CHANGE_BRAKING.generate(seed=0, dt=0.012)
    assert sc.axis_pairs == ("longitudinal", "lateral") and not LANE_CHANGE_BRAKING.seeded
    assert sc.name == "lane-change-braking" and sc.seed is None and sc.n_steps == 751
    json.dumps(sc.provenance)
    tr = combined_trajectory()
    assert tr is combined_trajectory()  # cached
    assert tr.y is not None and tr.f_y is not None and tr.phi is not None
    assert tr.v[0] == 25.0 and tr.v[-1] == pytest.approx(10.0, abs=0.01)
    assert tr.y[0] == 0.0 and tr.y[-1] == pytest.approx(3.5, abs=0.01)  # one lane, to the left
    # the scenario samples the run
    np.testing.assert_allclose(sc.f_v, np.interp(sc.t, tr.t, tr.f_y), atol=1e-12)
    np.testing.assert_allclose(sc.f_x, np.interp(sc.t, tr.t, tr.f_x), atol=1e-12)
    # measured: f_y +2.49 / -1.88 m/s^2, f_x -3.64, omega_x 2.17, omega_y 1.78 deg/s
    assert 2.0 < np.max(np.abs(sc.f_v)) <= 4.0
    assert np.max(sc.f_v) == pytest.approx(2.49, abs=0.02)
    assert np.min(sc.f_v) == pytest.approx(-1.88, abs=0.02)
    assert sc.f_v[np.argmax(np.abs(sc.f_v) > 0.1)] > 0  # to the left: positive f_y first
    # braking at 3.5 m/s^2 plus the dive's g sin(theta), which overshoots theta_ss a little
    steady = -3.5 - GRAVITY * math.sin(3.5 * GRADIENT)  # -3.62 m/s^2
    assert np.min(sc.f_x) == pytest.approx(-3.64, abs=0.005) and np.min(sc.f_x) < steady
    assert np.min(tr.a_x) == pytest.approx(-3.5, abs=0.01)  # the driver follows the profile
    assert math.degrees(np.max(np.abs(sc.omega_v))) == pytest.approx(2.17, abs=0.02)
    assert math.degrees(np.max(np.abs(sc.omega_y))) == pytest.approx(1.78, abs=0.02)
    braking = (tr.t > 2.0) & (tr.t < 5.0)
    assert np.all(tr.f_x[braking] < -3.5) and np.all(tr.theta[braking] > 0)


def test_lane_change_braking_head_signals_from_the_states() -> None:
    tr = combined_trajectory()
    assert tr.a_y is not None and tr.phi is not None and tr.phi_dot is not None
    assert tr.f_y is not None and tr.omega_x is not None and tr.r is not None
    f_y = tr.a_y + GRAVITY * np.cos(tr.theta) * np.sin(tr.phi)  # h_head = 0
    np.testing.assert_allclose(tr.f_y, f_y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.f_x, tr.a_x - GRAVITY * np.sin(tr.theta), rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.omega_y, tr.theta_dot * np.cos(tr.phi), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tr.omega_x, tr.phi_dot)
    # roll and pitch integrate their rates
    np.testing.assert_allclose(np.diff(tr.phi) / 0.001, tr.phi_dot[:-1], atol=2e-3)
    # the yaw-rate terms the body rates leave out stay below 0.15 deg/s
    assert np.max(np.abs(tr.r * np.sin(tr.theta))) < math.radians(0.15)
    assert np.max(np.abs(tr.r * np.cos(tr.theta) * np.sin(tr.phi))) < math.radians(0.15)
    # the body rolls out of the turn: positive roll while f_y peaks positive
    k = int(np.argmax(tr.f_y))
    assert tr.phi[k] > 0 and tr.a_y[k] > 0


def test_params_validation() -> None:
    with pytest.raises(ValueError):
        PitchParams(k_theta=1000.0)  # below m_s g h: no restoring pitch moment
    with pytest.raises(ValueError):
        PitchParams(I_yy=-1.0)
    with pytest.raises(ValueError):
        PowertrainParams(lag=0.0)
    with pytest.raises(ValueError):
        PowertrainParams(speed_gain=-1.0)
    open_loop = PowertrainParams(speed_gain=0.0, anticipation=0.0)  # allowed: no feedback
    assert open_loop.speed_gain == open_loop.anticipation == 0.0


def test_feed_forward_lead_removes_the_overshoot() -> None:
    """With the lead equal to the lag the car follows a_ref; without it the P loop overshoots."""
    t = np.arange(8001) * H
    a_ref = -4.0 * np.clip(t - 1.0, 0.0, 0.5) / 0.5  # a 0.5 s ramp to 4 m/s^2 and hold
    v_ref = 30.0 + np.concatenate(([0.0], np.cumsum(0.5 * H * (a_ref[1:] + a_ref[:-1]))))
    led = simulate_longitudinal(v_ref, a_ref)
    assert np.max(np.abs(led.a_x - a_ref)) < 0.01
    plain = simulate_longitudinal(v_ref, a_ref, powertrain=PowertrainParams(anticipation=0.0))
    assert np.min(plain.a_x) < -4.2 and plain.a_x[-1] == pytest.approx(-4.0, abs=1e-6)
