"""An example mcabench plugin: two algorithms and one scenario, registered by entry points.

``spring-damper`` reproduces the scaled specific force by sway alone and pulls the platform
back to the centre with a virtual spring and damper on its measured position and velocity.
``brake-tilt`` cues the longitudinal pair (surge and pitch): the same spring-damper on surge
and tilt coordination for the sustained part of braking and accelerating. ``sine-sweep`` is
a chirp of lateral specific force, seeded in its amplitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from mcabench import (
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    PlatformCommand,
    Scenario,
    ScenarioGenerator,
)


@dataclass(frozen=True)
class SpringDamperConfig:
    """scale: share of f_y reproduced; wn (rad/s) and zeta: the centring spring-damper."""

    scale: float = 0.5
    wn: float = 1.5
    zeta: float = 1.0


class SpringDamper(CueingAlgorithm):
    """a = scale * f_v - wn^2 y - 2 zeta wn v;  no roll."""

    id: ClassVar[str] = "spring-damper"
    version: ClassVar[str] = "1"

    def __init__(self, config: SpringDamperConfig | None = None) -> None:
        self.config = config or SpringDamperConfig()

    def reset(self, *, setup: CueingSetup) -> None:
        c = self.config
        self._k, self._c = c.wn * c.wn, 2.0 * c.zeta * c.wn

    def step(self, inp: CueingInput) -> PlatformCommand:
        p = inp.platform
        a = self.config.scale * inp.f_v - self._k * p.y - self._c * p.v
        return PlatformCommand(a=a, omega=0.0)


@dataclass(frozen=True)
class BrakeTiltConfig:
    """scale and wn, zeta: the surge spring-damper; tilt_tau (s): the low-pass of f_x that
    sets the tilt; tilt_rate (rad/s): its rate limit, the pitch threshold 3.6 deg/s."""

    scale: float = 0.4
    wn: float = 1.5
    zeta: float = 1.0
    tilt_tau: float = 1.0
    tilt_rate: float = math.radians(3.6)


class BrakeTilt(CueingAlgorithm):
    """Surge: a = scale * f_v - wn^2 x - 2 zeta wn v. Pitch: the tilt follows
    asin(lowpass(f_v) / g) at most ``tilt_rate`` fast.

    It declares the longitudinal pair only, and sees it in the pair's cueing frame
    (docs/metrics.md): ``inp.f_v`` is f_x, ``inp.platform.y`` the surge x, and the tilt
    ``inp.platform.phi`` is -theta, signed so that f_x = a + g sin(tilt). So the tilt toward
    a braking force (f_x < 0) is negative: the nose pitches down.
    """

    id: ClassVar[str] = "brake-tilt"
    version: ClassVar[str] = "1"
    axis_pairs = ("longitudinal",)

    def __init__(self, config: BrakeTiltConfig | None = None) -> None:
        self.config = config or BrakeTiltConfig()

    def reset(self, *, setup: CueingSetup) -> None:
        c = self.config
        self._k, self._c = c.wn * c.wn, 2.0 * c.zeta * c.wn
        self._alpha = setup.dt / (c.tilt_tau + setup.dt)
        self._dt, self._g = setup.dt, setup.g
        self._f_low = 0.0

    def step(self, inp: CueingInput) -> PlatformCommand:
        c, p = self.config, inp.platform
        self._f_low += self._alpha * (inp.f_v - self._f_low)
        target = math.asin(max(-1.0, min(1.0, self._f_low / self._g)))
        rate = max(-c.tilt_rate, min(c.tilt_rate, (target - p.phi) / self._dt))
        a = c.scale * (inp.f_v - self._f_low) - self._k * p.y - self._c * p.v
        return PlatformCommand(a=a, omega=rate)


class SineSweep(ScenarioGenerator):
    """A 30 s chirp of f_y from 0.05 to 1 Hz; the seed picks the amplitude (1-2 m/s^2)."""

    id: ClassVar[str] = "sine-sweep"
    description: ClassVar[str] = "chirp of lateral specific force, 0.05-1 Hz, 30 s"
    seeded: ClassVar[bool] = True

    def generate(self, *, seed: int, dt: float) -> Scenario:
        amplitude = float(np.random.default_rng(seed).uniform(1.0, 2.0))
        t = np.arange(round(30.0 / dt)) * dt
        f = amplitude * np.sin(2 * np.pi * (0.05 * t + (1.0 - 0.05) * t**2 / 60.0))
        return Scenario(
            "sine-sweep", dt, f, np.zeros_like(f), seed=seed,
            provenance={"generator": "mcabench_example_plugin.SineSweep", "amplitude": amplitude},
        )  # fmt: skip


SINE_SWEEP = SineSweep()
