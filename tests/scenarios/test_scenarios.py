"""Tests of the built-in scenarios: vehicle model, driver, ISO 3888-1 track, lane changes."""

from __future__ import annotations

import importlib
import json
import math

import numpy as np
import pytest

from mcabench import Scenario, ScenarioGenerator
from mcabench.constants import GRAVITY
from mcabench.scenarios import BUILTIN_SCENARIOS
from mcabench.scenarios.driver import DriverParams, ReferencePath, drive
from mcabench.scenarios.iso3888 import (
    ISO3888_DLC,
    Iso3888Track,
    dlc_run,
    dlc_trajectory,
    lane_clearances,
)
from mcabench.scenarios.lane_change import (
    LANE_CHANGE_RANDOM,
    lane_change_section,
    lane_change_template,
    lane_change_trajectory,
    sample_section,
    section_steps,
)
from mcabench.scenarios.vehicle import SingleTrackRollModel, VehicleParams

P = VehicleParams()

# Hand-evaluated from the vehicle's parameters (m 1500, l_f 1.2, l_r 1.5, C_f 90e3,
# C_r 110e3, m_s 1300, h 0.5, k_phi 80e3, c_phi 5e3, I_xx 500).
K_US = 1500 / 2.7 * (1.5 / 90e3 - 1.2 / 110e3)  # understeer gradient, rad/(m/s^2)
ROLL_GRADIENT = 1300 * 0.5 / (80e3 - 1300 * GRAVITY * 0.5)  # rad/(m/s^2)


# --- vehicle model -----------------------------------------------------------------------


def test_parameter_oracles() -> None:
    assert P.understeer_gradient == pytest.approx(K_US, rel=1e-12)
    assert K_US == pytest.approx(3.1987e-3, rel=1e-4)  # understeer: K > 0
    # ~5 deg/g, ~1.5 Hz, damping ~0.3 (the passenger car of docs/scenarios.md)
    assert math.degrees(P.roll_gradient * GRAVITY) == pytest.approx(4.962, abs=1e-3)
    assert P.roll_natural_frequency / (2 * math.pi) == pytest.approx(1.503, abs=1e-3)
    assert P.roll_damping_ratio == pytest.approx(0.321, abs=1e-3)


@pytest.mark.parametrize("speed", [5.0, 10.0, 25.0])
def test_steady_state_gains_match_bicycle_formula(speed: float) -> None:
    """Integrate a constant steer to steady state and compare with the analytic gains."""
    model = SingleTrackRollModel(P, speed)
    delta = 0.01
    x = model.simulate(np.full(15_000, delta), h=0.001)  # 15 s at 1 ms
    r, phi = x[-1, 1], x[-1, 2]
    a_y = float(model.lateral_acceleration(x[-1:], [delta])[0])
    yaw_gain = speed / (2.7 + K_US * speed**2)
    assert r / delta == pytest.approx(yaw_gain, rel=1e-6)
    assert a_y / delta == pytest.approx(speed * yaw_gain, rel=1e-6)
    # steady roll: m_s h a_y / (k_phi - m_s g h)
    assert phi / a_y == pytest.approx(ROLL_GRADIENT, rel=1e-6)
    # steady motion: the derivative of the state is zero there
    assert np.allclose(model.A @ x[-1] + model.B * delta, 0.0, atol=1e-9)


def test_roll_eigenvalues() -> None:
    lam = np.linalg.eigvals(SingleTrackRollModel(P, 10.0).A)
    assert np.all(lam.real < 0)
    k_eff, inertia = 80e3 - 1300 * GRAVITY * 0.5, 500 + 1300 * 0.5**2  # N m/rad, kg m^2
    wn = math.sqrt(k_eff / inertia)
    roll = lam[np.argmin(np.abs(np.abs(lam) - wn))]
    assert abs(roll) == pytest.approx(wn, rel=1e-9)
    assert -roll.real / abs(roll) == pytest.approx(5e3 / (2 * math.sqrt(k_eff * inertia)), rel=1e-9)


def test_left_steer_signs() -> None:
    """ISO 8855: left steer turns left (r, a_y > 0), the body rolls out (phi > 0), and the
    driver feels more than a_y (f_y = a_y + g sin phi)."""
    model = SingleTrackRollModel(P, 10.0)
    x = model.steady_state(0.02)
    a_y = float(model.lateral_acceleration(x[None], [0.02])[0])
    assert x[1] > 0 and a_y > 0 and x[2] > 0
    f_y = a_y + GRAVITY * math.sin(x[2])
    assert f_y / a_y == pytest.approx(1 + GRAVITY * ROLL_GRADIENT, rel=1e-4)  # +8.7 %


# --- driver ------------------------------------------------------------------------------


def test_driver_converges_to_a_straight_path_and_is_deterministic() -> None:
    x = np.linspace(0.0, 200.0, 2001)
    path = ReferencePath(x, np.zeros_like(x))
    runs = [drive(path, speed=10.0, duration=10.0, y0=1.0) for _ in range(2)]
    tr = runs[0]
    assert np.array_equal(tr.f_y, runs[1].f_y) and np.array_equal(tr.y, runs[1].y)
    assert tr.y[0] == 1.0
    assert abs(tr.y[-1]) < 0.01
    assert tr.delta[0] == 0.0  # the first-order lag starts from straight wheels
    assert tr.delta_cmd[0] < 0  # the driver steers right, back to the path


def test_reference_path_projection() -> None:
    s = np.linspace(0, math.pi, 2000)
    path = ReferencePath(10 * np.cos(s), 10 * np.sin(s), ds=0.01)  # half circle, r = 10
    assert path.length == pytest.approx(10 * math.pi, abs=0.01)
    # a point outside the arc projects to the same angle
    s_near, _ = path.project(12 * math.cos(1.0), 12 * math.sin(1.0), hint=0)
    assert s_near == pytest.approx(10.0, abs=0.02)


# --- ISO 3888-1 --------------------------------------------------------------------------


def test_track_geometry_from_table() -> None:
    trk = Iso3888Track()
    s1, s3, s5, s6 = trk.sections
    assert [s.number for s in trk.sections] == [1, 3, 5, 6]
    assert [(s.x_start, s.x_end) for s in trk.sections] == [
        (0, 15),
        (45, 70),
        (95, 110),
        (110, 125),
    ]
    assert s1.width == pytest.approx(1.1 * 1.68 + 0.25)
    assert s3.width == pytest.approx(1.2 * 1.68 + 0.25)
    assert s5.width == s6.width == pytest.approx(1.3 * 1.68 + 0.25)
    # right-edge convention: right cone lines 3.5 m apart, lanes 1 and 5-6 share theirs
    assert s3.y_right - s1.y_right == pytest.approx(3.5)
    assert s5.y_right == s1.y_right == pytest.approx(-(1.1 * 1.68 + 0.25) / 2)
    assert s3.centre == pytest.approx(3.584)
    centre = Iso3888Track(offset_convention="centre").sections
    assert centre[1].centre - centre[0].centre == pytest.approx(3.5)
    cones = trk.cones()
    assert cones.shape == (26, 2)
    assert len(np.unique(cones, axis=0)) == len(cones)


def test_dlc_car_passes_every_gate() -> None:
    run = dlc_run()
    traj, clear = run.trajectory, run.clearances
    assert run.trajectory is dlc_trajectory()  # cached: one simulation per process
    assert [c.section for c in clear] == [1, 3, 5, 6]
    assert all(c.passed for c in clear), clear
    # measured: section 1 left 0.180 / right 0.208, 3: 0.281 / 0.248, 5: 0.333 / 0.348 m
    assert min(min(c.left, c.right) for c in clear) > 0.15
    # independent check, point by point: no cone is ever inside the body rectangle
    p = traj.params
    cones = run.cones
    dx = cones[:, 0, None] - traj.x[None]
    dy = cones[:, 1, None] - traj.y[None]
    c, s = np.cos(traj.psi), np.sin(traj.psi)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    alongside = (lx <= p.l_f + p.front_overhang) & (lx >= -(p.l_r + p.rear_overhang))
    assert alongside.any(axis=1).all()  # the car passes every cone
    lateral_gap = np.where(alongside, np.abs(ly) - p.width / 2, np.inf).min()
    assert lateral_gap > 0.15


def test_dlc_lane_clearance_detects_a_hit() -> None:
    """The clearance check is not vacuous: a wider car on the same run hits lane 1."""
    traj = dlc_trajectory()
    wide = dlc_trajectory(vehicle=VehicleParams(width=2.1))
    assert all(c.passed for c in lane_clearances(traj))
    assert not all(c.passed for c in lane_clearances(wide))


def test_dlc_scenario_signals() -> None:
    sc = ISO3888_DLC.generate(seed=0, dt=0.012)
    assert isinstance(ISO3888_DLC, ScenarioGenerator) and isinstance(sc, Scenario)
    assert ISO3888_DLC.id == sc.name == "iso3888-1-dlc" and not ISO3888_DLC.seeded
    assert sc.seed is None and sc.dt == 0.012
    # 20 m lead-in + 125 m track + 3 s run-out at 10 m/s = 17.5 s
    assert sc.n_steps == 1459
    # starts at rest: the driver first steers at 2.7 s, when the look-ahead point (8 m)
    # reaches the end of section 1
    assert np.all(sc.f_v[: round(2.0 / 0.012)] == 0) and np.all(sc.omega_v[:100] == 0)
    assert abs(sc.f_v[-1]) < 1e-3 and abs(sc.omega_v[-1]) < 1e-4
    # measured: f_y +2.42 / -2.34 m/s^2, |omega_x| 2.56 deg/s
    assert 1.5 < np.max(np.abs(sc.f_v)) < 4.0
    assert np.max(sc.f_v) == pytest.approx(2.42, abs=0.05)
    assert np.min(sc.f_v) == pytest.approx(-2.34, abs=0.05)
    assert math.degrees(np.max(np.abs(sc.omega_v))) == pytest.approx(2.56, abs=0.05)
    # first lane change to the left: positive f_y comes first
    assert sc.f_v[np.argmax(np.abs(sc.f_v) > 0.1)] > 0
    json.dumps(sc.provenance)
    assert sc.provenance["track"]["offset_convention"] == "right-edge"
    assert ISO3888_DLC.generate(seed=7, dt=0.012).content_hash() == sc.content_hash()
    # another dt samples the same run
    sc2 = ISO3888_DLC.generate(seed=0, dt=0.024)
    assert sc2.n_steps == 730
    np.testing.assert_allclose(sc2.f_v, sc.f_v[::2][: sc2.n_steps], atol=1e-12)


# --- lane changes ------------------------------------------------------------------------


def test_template_matches_the_recorded_manoeuvre() -> None:
    f, w = lane_change_template(0.012)
    # seed paper: f_y between -1.80 and +1.79 m/s^2; measured +1.804 / -1.804
    assert np.max(f) == pytest.approx(1.8, rel=0.1)
    assert np.min(f) == pytest.approx(-1.8, rel=0.1)
    assert np.argmax(f) < np.argmin(f)  # to the left: left acceleration first
    assert f[0] == 0.0 and w[0] == 0.0
    assert abs(f[-1]) < 1e-4 and abs(w[-1]) < 1e-5
    traj = lane_change_trajectory()
    assert traj.speed == 8.0
    assert traj.y[-1] - traj.y[0] == pytest.approx(2.84, abs=0.005)
    assert not f.flags.writeable


def test_template_driven_faster_is_the_same_lane_change_harsher() -> None:
    """The template at a higher speed is the same 2.84 m path: the car ends 2.84 m to the
    left at every speed, sooner (the force's peak and trough closer together) and with a
    larger force; 8 m/s is the recorded template itself, and speeds outside 8-14 m/s are
    refused."""
    base = lane_change_template(0.012)
    assert lane_change_template(0.012, 8.0)[0] is base[0]  # the same cached arrays
    peaks, spans = [], []
    for v in (8.0, 10.0, 12.0, 14.0):
        traj = lane_change_trajectory(speed=v)
        f, w = lane_change_template(0.012, v)
        assert traj.speed == v and len(f) == len(base[0])
        assert traj.y[-1] - traj.y[0] == pytest.approx(2.84, abs=0.005)
        assert f[0] == 0.0 and w[0] == 0.0 and abs(f[-1]) < 1e-3 and abs(w[-1]) < 2e-5
        peaks.append(np.max(np.abs(f)))
        spans.append(np.argmin(f) - np.argmax(f))
    assert np.all(np.diff(peaks) > 0.3) and np.all(np.diff(spans) < 0)
    assert peaks[2] == pytest.approx(3.08, abs=0.01)  # 12 m/s (1.80 at 8)
    for bad in (7.9, 14.1, float("nan")):
        with pytest.raises(ValueError, match="template speed"):
            lane_change_template(0.012, bad)


def test_lane_change_random_shape_and_determinism() -> None:
    a = LANE_CHANGE_RANDOM.generate(seed=3, dt=0.012)
    assert a.n_steps == 5 * 1667 and a.name == "lane-change-random" and a.seed == 3
    assert LANE_CHANGE_RANDOM.seeded
    b = LANE_CHANGE_RANDOM.generate(seed=3, dt=0.012)
    assert np.array_equal(a.f_v, b.f_v) and np.array_equal(a.omega_v, b.omega_v)
    c = LANE_CHANGE_RANDOM.generate(seed=4, dt=0.012)
    assert not np.array_equal(a.f_v, c.f_v)
    json.dumps(a.provenance)


def test_lane_change_random_sections_follow_provenance() -> None:
    sc = LANE_CHANGE_RANDOM.generate(seed=11, dt=0.012)
    f_tpl = lane_change_template(0.012)[0]
    secs = sc.provenance["sections"]
    assert len(secs) == 5 and sc.provenance["section_steps"] == 1667
    for i, s in enumerate(secs):
        assert 0.3 <= s["amplitude"] <= 1.0 and s["direction"] in (1, -1)
        assert 0 <= s["start_step"] <= 1667 - len(f_tpl)
        part = sc.f_v[i * 1667 : (i + 1) * 1667]
        k = s["start_step"]
        np.testing.assert_array_equal(
            part[k : k + len(f_tpl)], s["direction"] * s["amplitude"] * f_tpl
        )
        assert np.all(part[:k] == 0) and np.all(part[k + len(f_tpl) :] == 0)
        assert np.max(np.abs(part)) == pytest.approx(1.804 * s["amplitude"], rel=1e-3)


def test_lane_change_distribution() -> None:
    rng = np.random.default_rng(0)
    draws = [sample_section(rng, 0.012) for _ in range(4000)]
    amp = np.array([d.amplitude for d in draws])
    side = np.array([d.direction for d in draws])
    start = np.array([d.start_step for d in draws])
    n_free = 1667 - len(lane_change_template(0.012)[0])
    assert amp.min() >= 0.3 and amp.max() <= 1.0
    assert amp.mean() == pytest.approx(0.65, abs=0.01)  # U(0.3, 1): mean 0.65
    assert amp.std() == pytest.approx(0.7 / math.sqrt(12), abs=0.01)
    assert np.mean(side == 1) == pytest.approx(0.5, abs=0.03)
    assert start.min() >= 0 and start.max() <= n_free
    assert start.mean() == pytest.approx(n_free / 2, rel=0.03)


def test_lane_change_random_dt() -> None:
    a = LANE_CHANGE_RANDOM.generate(seed=5, dt=0.012)
    b = LANE_CHANGE_RANDOM.generate(seed=5, dt=0.024)
    assert section_steps(0.024) == round(20.004 / 0.024) == 834
    assert b.n_steps == 5 * 834
    assert abs(b.n_steps - a.n_steps / 2) <= 2.5  # half the steps, up to rounding
    # same seed, same physical episode: start times agree to within a step
    for sa, sb in zip(a.provenance["sections"], b.provenance["sections"], strict=True):
        assert sa["amplitude"] == sb["amplitude"] and sa["direction"] == sb["direction"]
        assert abs(sa["start_step"] * 0.012 - sb["start_step"] * 0.024) <= 0.024
    assert np.max(np.abs(b.f_v)) == pytest.approx(np.max(np.abs(a.f_v)), rel=0.01)


def test_lane_change_section_helper() -> None:
    f, w = lane_change_section(dt=0.012, amplitude=0.5, direction=-1, start_step=100)
    tpl = lane_change_template(0.012)[0]
    assert f.shape == w.shape == (1667,)
    assert np.min(f[100:]) == pytest.approx(-0.5 * np.max(tpl))
    assert np.all(f[:100] == 0)
    with pytest.raises(ValueError, match="does not fit"):
        lane_change_section(dt=0.012, amplitude=1.0, direction=1, start_step=1667 - 10)
    with pytest.raises(ValueError, match="direction"):
        lane_change_section(dt=0.012, amplitude=1.0, direction=0, start_step=0)


@pytest.mark.parametrize("scenario_id", sorted(BUILTIN_SCENARIOS))
def test_builtin_registry_entries_resolve(scenario_id: str) -> None:
    module, attr = BUILTIN_SCENARIOS[scenario_id].split(":")
    gen = getattr(importlib.import_module(module), attr)
    assert isinstance(gen, ScenarioGenerator) and gen.id == scenario_id and gen.description


def test_driver_params_validation() -> None:
    with pytest.raises(ValueError):
        DriverParams(look_ahead_time=0.0)
    with pytest.raises(ValueError):
        VehicleParams(k_phi=1000.0)  # below m_s g h: no restoring roll moment
