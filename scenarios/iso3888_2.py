"""ISO 3888-2 obstacle-avoidance lane change at 12 m/s: a harsh, short manoeuvre.

The track of ISO 3888-2:2011 ("Passenger cars - Test track for a severe lane-change
manoeuvre - Part 2: Obstacle avoidance", Table 1), 61 m long, for a car of width ``w``;
``x`` from the entry of section 1, ``y`` positive to the left:

======= =============== ========== ==============================
section role            length (m) lane width (m)
======= =============== ========== ==============================
1       entry lane      12         1.1 w + 0.25
2       lane change     13.5       (no cones)
3       side lane       11         w + 1
4       change back     12.5       (no cones)
5       exit lane       12         1.3 w + 0.25, at least 3
======= =============== ========== ==============================

Lateral layout, as read here: lane 3's right cone line lies 1 m to the left of lane 1's
left cone line, and lane 5 shares lane 1's right cone line (it is wider, to the left).
With ``w = 1.68 m`` the lane centres are at 0, 3.389 and 0.451 m.

The reference run: the car (:class:`~mcabench.scenarios.vehicle.VehicleParams`, 1.68 m
wide) starts 30 m before the entry on lane 1's centre line in straight running and is
driven at a constant 12 m/s by the pure-pursuit driver along the lane centres joined by
quintic smoothsteps across sections 2 and 4. The driver looks 0.65 s ahead (the default
0.8 s cuts the short change so much that the car leaves lane 1 too early): the driver's
``f_y`` then peaks at +6.9 / -7.0 m/s^2 and the roll rate at 14 deg/s, and the centre of
gravity keeps the car's half width inside every gated section. The linear model does not
saturate its tyres, so these are the forces of a car at the limit of grip, not beyond it.
The run ends 3 s after the exit.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from mcabench import Scenario, ScenarioGenerator

from .driver import INTERNAL_STEP, DriverParams, ReferencePath, drive, smoothstep
from .vehicle import VehicleParams, VehicleTrajectory

__all__ = ["ISO3888_2_LC", "LC_SPEED", "Iso3888ObstacleAvoidance", "lane_centres", "lc_trajectory"]

LC_SPEED = 12.0
"""Speed of the reference run, m/s."""

LEAD_IN = 30.0
"""Straight run before the entry of section 1, m."""

RUN_OUT_TIME = 3.0
"""Time driven after the exit of section 5, s."""

LANE_OFFSET = 1.0
"""Gap between lane 1's left and lane 3's right cone line, m."""

SECTION_LENGTHS = (12.0, 13.5, 11.0, 12.5, 12.0)
"""Lengths of sections 1-5, m (61 m in all)."""

DRIVER = DriverParams(look_ahead_time=0.65)
"""The driver of the reference run."""


def lane_widths(w: float) -> tuple[float, float, float]:
    """Widths of lanes 1, 3 and 5, m, for a car ``w`` m wide."""
    return 1.1 * w + 0.25, w + 1.0, max(1.3 * w + 0.25, 3.0)


def lane_centres(w: float) -> tuple[float, float, float]:
    """Centre lines of lanes 1, 3 and 5, m (lane 1 on ``y = 0``)."""
    w1, w3, w5 = lane_widths(w)
    return 0.0, w1 / 2 + LANE_OFFSET + w3 / 2, -w1 / 2 + w5 / 2


def centre_line(x: NDArray[np.float64], w: float) -> NDArray[np.float64]:
    """The reference path ``y(x)``, m: lane centres, smoothsteps across sections 2 and 4."""
    c1, c3, c5 = lane_centres(w)
    ends = np.cumsum(SECTION_LENGTHS)
    y = np.full_like(np.asarray(x, dtype=np.float64), c1)
    y += (c3 - c1) * smoothstep((x - ends[0]) / (ends[1] - ends[0]))
    y += (c5 - c3) * smoothstep((x - ends[2]) / (ends[3] - ends[2]))
    return y


@functools.lru_cache(maxsize=2)
def lc_trajectory(vehicle: VehicleParams | None = None) -> VehicleTrajectory:
    """The simulated obstacle-avoidance run on the 1 ms internal grid (cached).

    Time 0 is the start, 30 m before the entry, on lane 1's centre line.
    """
    vp = vehicle if vehicle is not None else VehicleParams()
    end = sum(SECTION_LENGTHS) + RUN_OUT_TIME * LC_SPEED
    x = np.arange(-LEAD_IN, end + DRIVER.look_ahead(LC_SPEED) + 10.0, 0.05)
    path = ReferencePath(x, centre_line(x, vp.width))
    return drive(
        path, speed=LC_SPEED, duration=(LEAD_IN + end) / LC_SPEED, vehicle=vp, driver=DRIVER
    )


class Iso3888ObstacleAvoidance(ScenarioGenerator):
    """ISO 3888-2 obstacle-avoidance lane change at 12 m/s, 1.68 m car (deterministic)."""

    id = "iso3888-2-lc"
    description = (
        "ISO 3888-2 obstacle-avoidance lane change at 12 m/s, 1.68 m wide car, peaks of "
        "f_y about 7 m/s^2 (a harsh manoeuvre for latency and limits)"
    )
    seeded = False

    def generate(self, *, seed: int, dt: float) -> Scenario:
        """The driver's ``f_y`` (m/s^2) and roll rate (rad/s) every ``dt`` s (``seed`` is
        ignored), by linear interpolation of the 1 ms run."""
        del seed
        traj = lc_trajectory()
        return traj.to_scenario(
            self.id,
            dt,
            {
                "generator": "mcabench.scenarios.iso3888_2:ISO3888_2_LC",
                "standard": "ISO 3888-2:2011 Table 1",
                "section_lengths_m": list(SECTION_LENGTHS),
                "lane_centres_m": list(lane_centres(traj.params.width)),
                "speed_m_s": LC_SPEED,
                "lead_in_m": LEAD_IN,
                "run_out_s": RUN_OUT_TIME,
                "driver": {"model": "pure pursuit", **DRIVER.to_dict()},
                "internal_step_s": INTERNAL_STEP,
            },
        )


ISO3888_2_LC = Iso3888ObstacleAvoidance()
"""The registered instance (``BUILTIN_SCENARIOS["iso3888-2-lc"]``)."""
