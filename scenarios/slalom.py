"""A slalom at 14 m/s: a periodic, harsh manoeuvre with force reversals every 1.3 s.

No ISO standard fixes a slalom; this one has six cones on a straight line ``y = 0``,
:data:`CONE_SPACING` = 18 m apart (a common handling-test spacing), passed alternately on
the left and on the right. The reference path is ``y = A sin(pi x / 18 m)``,
``A`` = :data:`PATH_AMPLITUDE` = 1.4 m, crossing the cone line midway between cones, faded
in and out over one spacing by quintic smoothsteps. The car
(:class:`~mcabench.scenarios.vehicle.VehicleParams`) starts 30 m before the first cone in
straight running and is driven at a constant 14 m/s by the default pure-pursuit driver; its
``f_y`` peaks at +7.2 / -7.2 m/s^2 and its roll rate at 8.8 deg/s, at 0.39 Hz. The run ends
3 s after the fade-out.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from mcabench import Scenario, ScenarioGenerator

from .driver import INTERNAL_STEP, DriverParams, ReferencePath, drive, smoothstep
from .vehicle import VehicleParams, VehicleTrajectory

__all__ = ["SLALOM", "SLALOM_SPEED", "Slalom", "slalom_path", "slalom_trajectory"]

SLALOM_SPEED = 14.0
"""Speed of the reference run, m/s."""

CONE_SPACING = 18.0
"""Distance between cones, m."""

N_CONES = 6
"""Cones of the slalom."""

PATH_AMPLITUDE = 1.4
"""Lateral amplitude of the path around the cone line, m."""

LEAD_IN = 30.0
"""Straight run before the first cone, m."""

RUN_OUT_TIME = 3.0
"""Time driven after the path's fade-out, s."""


def slalom_path(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Path ``y(x)``, m; the first cone at ``x = 0``, the last at ``(N_CONES - 1) * 18 m``.

    The sine is faded in before the first cone and out after the last, each over one
    spacing, so the path starts and ends straight on ``y = 0``.
    """
    s = CONE_SPACING
    end = (N_CONES - 1) * s
    fade = smoothstep((x + s) / s) * smoothstep((end + s - x) / s)
    # cos puts the path's extreme beside each cone; alternate sides from cone to cone.
    return np.asarray(PATH_AMPLITUDE * np.cos(np.pi * x / s) * fade, dtype=np.float64)


def _length() -> float:
    return (N_CONES + 1) * CONE_SPACING  # fade-in, the cones, fade-out


@functools.lru_cache(maxsize=2)
def slalom_trajectory(vehicle: VehicleParams | None = None) -> VehicleTrajectory:
    """The simulated slalom on the 1 ms internal grid (cached); time 0 is the start."""
    vp = vehicle if vehicle is not None else VehicleParams()
    dp = DriverParams()
    start = -LEAD_IN - CONE_SPACING
    end = _length() - CONE_SPACING + RUN_OUT_TIME * SLALOM_SPEED
    x = np.arange(start, end + dp.look_ahead(SLALOM_SPEED) + 10.0, 0.05)
    path = ReferencePath(x, slalom_path(x))
    return drive(path, speed=SLALOM_SPEED, duration=(end - start) / SLALOM_SPEED, vehicle=vp)


class Slalom(ScenarioGenerator):
    """Slalom through six cones 18 m apart at 14 m/s, 1.68 m car (deterministic)."""

    id = "slalom"
    description = (
        "slalom through six cones 18 m apart at 14 m/s, peaks of f_y about 7 m/s^2 "
        "(a harsh periodic manoeuvre for latency and limits)"
    )
    seeded = False

    def generate(self, *, seed: int, dt: float) -> Scenario:
        """The driver's ``f_y`` (m/s^2) and roll rate (rad/s) every ``dt`` s (``seed`` is
        ignored), by linear interpolation of the 1 ms run."""
        del seed
        traj = slalom_trajectory()
        return traj.to_scenario(
            self.id,
            dt,
            {
                "generator": "mcabench.scenarios.slalom:SLALOM",
                "speed_m_s": SLALOM_SPEED,
                "cone_spacing_m": CONE_SPACING,
                "cones": N_CONES,
                "path_amplitude_m": PATH_AMPLITUDE,
                "lead_in_m": LEAD_IN,
                "run_out_s": RUN_OUT_TIME,
                "driver": {"model": "pure pursuit", **DriverParams().to_dict()},
                "internal_step_s": INTERNAL_STEP,
            },
        )


SLALOM = Slalom()
"""The registered instance (``BUILTIN_SCENARIOS["slalom"]``)."""
