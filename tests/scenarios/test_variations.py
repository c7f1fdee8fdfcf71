"""Held-out variations of the built-in scenarios (scenarios/variation.py, docs/scenarios.md).

A variation is drawn from a generator in a fixed order, stays inside its documented
physical ranges, is recorded in the provenance, and changes the run; a generator left at
its public values reproduces the public scenario.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from mcabench.scenarios.driver import DriverParams
from mcabench.scenarios.iso3888 import (
    DLC_SPEED,
    HELD_OUT_LEAD_IN,
    HELD_OUT_SPEED,
    ISO3888_DLC,
    DlcVariation,
    Iso3888Track,
    dlc_trajectory,
    lane_clearances,
)
from mcabench.scenarios.lane_change import (
    AMPLITUDE_RANGE,
    LANE_CHANGE_RANDOM,
    LaneChangeVariation,
    lane_change_template,
    lane_change_trajectory,
)
from mcabench.scenarios.lane_change import HELD_OUT_SPEED as LANE_CHANGE_SPEED
from mcabench.scenarios.longitudinal import (
    BRAKE_RANDOM,
    EMERGENCY_BRAKE,
    LANE_CHANGE_BRAKING,
    EmergencyVariation,
    LaneChangeBrakingVariation,
    combined_trajectory,
    emergency_trajectory,
)
from mcabench.scenarios.variation import LOOK_AHEAD_RANGE, STEERING_LAG_RANGE, draw_driver

DT = 0.012


def _within(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


def test_a_drawn_driver_stays_in_its_ranges_and_uses_two_draws() -> None:
    rng = np.random.default_rng(5)
    drivers = [draw_driver(rng) for _ in range(200)]
    assert all(_within(d.look_ahead_time, LOOK_AHEAD_RANGE) for d in drivers)
    assert all(_within(d.steering_lag, STEERING_LAG_RANGE) for d in drivers)
    assert all(d.min_look_ahead == DriverParams().min_look_ahead for d in drivers)
    again = np.random.default_rng(5)
    first = (again.uniform(*LOOK_AHEAD_RANGE), again.uniform(*STEERING_LAG_RANGE))
    assert (drivers[0].look_ahead_time, drivers[0].steering_lag) == first


def test_the_dlc_variation_is_drawn_in_its_documented_order() -> None:
    rng = np.random.default_rng(11)
    var = DlcVariation.draw(rng)
    ref = np.random.default_rng(11)
    speed, lead_in = ref.uniform(*HELD_OUT_SPEED), ref.uniform(*HELD_OUT_LEAD_IN)
    convention = "right-edge" if ref.random() < 0.5 else "centre"
    assert (var.speed, var.lead_in, var.offset_convention) == (speed, lead_in, convention)
    assert var.driver == draw_driver(ref)
    assert rng.random() == ref.random()  # exactly six draws


def test_a_held_out_dlc_is_reproducible_recorded_and_differs_from_the_public_run() -> None:
    a = ISO3888_DLC.generate_varied(rng=np.random.default_rng(3), dt=DT)
    b = ISO3888_DLC.generate_varied(rng=np.random.default_rng(3), dt=DT)
    public = ISO3888_DLC.generate(seed=0, dt=DT)
    assert a.f_v is not None and b.f_v is not None and public.f_v is not None
    assert np.array_equal(a.f_v, b.f_v) and np.array_equal(a.omega_v, b.omega_v)
    var = a.provenance["variation"]
    assert a.provenance["speed_m_s"] == var["speed"] and a.provenance["lead_in_m"] == var["lead_in"]
    assert a.provenance["track"]["offset_convention"] == var["offset_convention"]
    # The run lasts the lead-in and the track at its speed, plus the 3 s run-out.
    duration = (var["lead_in"] + Iso3888Track().length) / var["speed"] + 3.0
    assert a.n_steps == pytest.approx(duration / DT, abs=1.5)
    assert a.content_hash() != public.content_hash()
    assert "variation" not in public.provenance
    # Starts at rest and ends settled, as the public run does.
    assert a.f_v[0] == 0.0 and abs(a.f_v[-1]) < 1e-3 and abs(a.omega_v[-1]) < 1e-3


def test_the_public_variation_is_the_public_dlc() -> None:
    default = DlcVariation()
    assert (default.speed, default.offset_convention, default.driver) == (
        DLC_SPEED, "right-edge", DriverParams()
    )  # fmt: skip
    traj = dlc_trajectory(
        Iso3888Track(offset_convention=default.offset_convention), driver=default.driver,
        speed=default.speed, lead_in=default.lead_in,
    )  # fmt: skip
    assert traj is dlc_trajectory()  # the same cached simulation


@pytest.mark.parametrize("speed", HELD_OUT_SPEED)
def test_the_held_out_speeds_keep_the_dlc_a_physical_run(speed: float) -> None:
    # At either end of the speed range the car still drives the track: roughly the public
    # run's lateral force scaled by the speed squared, and within 10 cm of every cone line.
    traj = dlc_trajectory(speed=speed)
    public = dlc_trajectory()
    ratio = np.max(np.abs(traj.f_y)) / np.max(np.abs(public.f_y))
    assert ratio == pytest.approx((speed / DLC_SPEED) ** 2, rel=0.25)
    assert min(min(c.left, c.right) for c in lane_clearances(traj)) > -0.10


def test_a_held_out_lane_change_episode_keeps_the_public_distribution() -> None:
    rng = np.random.default_rng(8)
    sc = LANE_CHANGE_RANDOM.generate_varied(rng=rng, dt=DT)
    public = LANE_CHANGE_RANDOM.generate(seed=0, dt=DT)
    assert sc.n_steps == public.n_steps and sc.seed is None
    var = sc.provenance["variation"]
    assert _within(var["speed"], LANE_CHANGE_SPEED)
    sections = sc.provenance["sections"]
    assert len(sections) == 5
    assert all(_within(s["amplitude"], AMPLITUDE_RANGE) for s in sections)
    # Each section holds the varied template, scaled and signed.
    driver = DriverParams(**{k: var["driver"][k] for k in ("look_ahead_time", "steering_lag")})
    tpl = lane_change_trajectory(driver=driver, speed=var["speed"]).sample(DT)["f_y"]
    n = sc.n_steps // 5
    first = sections[0]
    start = first["start_step"]
    expected = first["direction"] * first["amplitude"] * tpl
    assert sc.f_v is not None
    np.testing.assert_array_equal(sc.f_v[start : start + len(tpl)], expected)
    assert not np.array_equal(tpl, lane_change_template(DT)[0])
    assert np.all(sc.f_v[:start] == 0.0) and n == 1667


def test_the_lane_change_variation_draws_speed_then_driver() -> None:
    rng = np.random.default_rng(2)
    var = LaneChangeVariation.draw(rng)
    ref = np.random.default_rng(2)
    assert var.speed == ref.uniform(*LANE_CHANGE_SPEED)
    assert var.driver == draw_driver(ref)


@pytest.mark.parametrize("generator", [EMERGENCY_BRAKE, LANE_CHANGE_BRAKING])
def test_a_held_out_longitudinal_run_is_reproducible_and_recorded(generator: Any) -> None:
    a = generator.generate_varied(rng=np.random.default_rng(6), dt=DT)
    b = generator.generate_varied(rng=np.random.default_rng(6), dt=DT)
    public = generator.generate(seed=0, dt=DT)
    assert a.content_hash() == b.content_hash() != public.content_hash()
    assert a.axis_pairs == public.axis_pairs and "variation" not in public.provenance
    assert a.f_x is not None and public.f_x is not None
    # A braking still: the deceleration within 15 % of the public run's.
    assert a.f_x.min() == pytest.approx(public.f_x.min(), rel=0.15)


def test_the_longitudinal_variations_are_drawn_in_their_documented_order() -> None:
    rng = np.random.default_rng(9)
    stop = EmergencyVariation.draw(rng)
    ref = np.random.default_rng(9)
    assert stop == EmergencyVariation(
        ref.uniform(90.0, 110.0) / 3.6, ref.uniform(1.0, 3.0), ref.uniform(7.0, 9.0),
        ref.uniform(0.15, 0.35),
    )  # fmt: skip
    both = LaneChangeBrakingVariation.draw(rng)
    assert both == LaneChangeBrakingVariation(
        ref.uniform(23.0, 27.0), ref.uniform(9.0, 11.0), ref.uniform(3.0, 4.0),
        ref.uniform(0.5, 1.5), ref.uniform(30.0, 50.0), draw_driver(ref),
    )  # fmt: skip
    # The public values give the public runs, the same cached simulations.
    assert emergency_trajectory(None, EmergencyVariation()).f_x.tolist() == (
        emergency_trajectory().f_x.tolist()
    )
    assert combined_trajectory(variation=LaneChangeBrakingVariation()).f_y.tolist() == (
        combined_trajectory().f_y.tolist()
    )


def test_a_generator_without_a_variation_draws_its_seed() -> None:
    assert not BRAKE_RANDOM.varied
    assert ISO3888_DLC.varied and LANE_CHANGE_RANDOM.varied and EMERGENCY_BRAKE.varied
    drawn = BRAKE_RANDOM.generate_varied(rng=np.random.default_rng(4), dt=DT)
    seed = int(np.random.default_rng(4).integers(2**63))
    assert drawn.content_hash() == BRAKE_RANDOM.generate(seed=seed, dt=DT).content_hash()
