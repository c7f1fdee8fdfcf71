"""Axis pairs: a translation and the tilt that renders its sustained part (ISO 8855).

A motion cueing algorithm cues one *axis pair* at a time: the lateral pair (sway y, roll
phi, cues f_y and omega_x) or the longitudinal pair (surge x, pitch theta, cues f_x and
omega_y). Each pair is seen through its **cueing frame**, in which the tilt is signed so
that gravity adds to the force on every pair::

    f = a + g sin(tilt)        lateral: tilt = phi          (f_y = a_y + g sin(phi))
                               longitudinal: tilt = -theta  (f_x = a_x - g sin(theta))

The frame's tilt rate and the reference rate carry the same sign (``tilt_sign``). An
algorithm written for the lateral pair therefore cues the longitudinal pair unchanged:
braking (f_x < 0) asks for a negative frame tilt, that is theta > 0, nose down, which is
how tilt coordination renders braking. Only what is shown to a person (plots, trajectory
columns named ``theta``) is turned back into ISO 8855 signs; every metric is the same in
both, since it depends on |values| or on both signals' signs together.
"""

from __future__ import annotations

from dataclasses import dataclass

from mcabench.constants import PITCH_RATE_THRESHOLD, ROLL_RATE_THRESHOLD, SF_THRESHOLD


@dataclass(frozen=True)
class AxisPair:
    """One translational axis and its tilt.

    Attributes
    ----------
    name : str
        ``"lateral"`` or ``"longitudinal"``.
    position, angle : str
        ISO 8855 names of the platform's translation and tilt (``"y"``, ``"phi"``).
    force, rate : str
        Names of the cued channels: specific force and angular rate (``"f_y"``,
        ``"omega_x"``); they suffix the per-channel metric names.
    tilt_sign : float
        +1 or -1: the cueing frame's tilt is ``tilt_sign * angle`` and its rates are
        ``tilt_sign`` times the ISO 8855 rates.
    force_threshold : float
        Perception threshold of the force, m/s^2 (Reid & Nahon 1985).
    rate_threshold : float
        Perception threshold of the angular rate, rad/s; also the tilt-rate limit of tilt
        coordination on this pair.
    """

    name: str
    position: str
    angle: str
    force: str
    rate: str
    tilt_sign: float
    force_threshold: float
    rate_threshold: float

    def __post_init__(self) -> None:
        if self.tilt_sign not in (1.0, -1.0):
            raise ValueError(f"axis pair {self.name!r}: tilt_sign must be +1 or -1")

    @property
    def channels(self) -> tuple[str, str]:
        """The pair's two reference channels, ``(force, rate)``."""
        return self.force, self.rate


LONGITUDINAL = AxisPair(
    name="longitudinal",
    position="x",
    angle="theta",
    force="f_x",
    rate="omega_y",
    tilt_sign=-1.0,
    force_threshold=SF_THRESHOLD,
    rate_threshold=PITCH_RATE_THRESHOLD,
)
LATERAL = AxisPair(
    name="lateral",
    position="y",
    angle="phi",
    force="f_y",
    rate="omega_x",
    tilt_sign=1.0,
    force_threshold=SF_THRESHOLD,
    rate_threshold=ROLL_RATE_THRESHOLD,
)

AXIS_PAIRS: dict[str, AxisPair] = {p.name: p for p in (LONGITUDINAL, LATERAL)}
"""Every axis pair by name, in the canonical order (x before y) of arrays and files."""

PAIR_ALIASES: dict[str, str] = {"lat": "lateral", "long": "longitudinal"}
"""Short names accepted wherever a pair is named (``--axis-pairs lat,long``)."""


def axis_pair(name: str) -> AxisPair:
    """The pair called ``name`` (or one of :data:`PAIR_ALIASES`); ValueError otherwise."""
    pair = AXIS_PAIRS.get(PAIR_ALIASES.get(name, name))
    if pair is None:
        known = ", ".join([*AXIS_PAIRS, *PAIR_ALIASES])
        raise ValueError(f"unknown axis pair {name!r}; choose one of {known}")
    return pair


def canonical(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``names`` as full pair names in the canonical order, each once."""
    wanted = {axis_pair(n).name for n in names}
    return tuple(n for n in AXIS_PAIRS if n in wanted)
