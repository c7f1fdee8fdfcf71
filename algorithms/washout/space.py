"""The search spaces of the optimised washout: which parameters are tuned, over which ranges.

A :class:`SearchSpace` names the tuned parameters of :class:`WashoutConfig` (each a
:class:`TunedParameter` with its range and scale) and fixes the others. The search runs on
the unit cube: :meth:`SearchSpace.config` maps a vector ``u`` in [0, 1]^n to a washout, and
:meth:`SearchSpace.position` back.

:data:`PUBLISHED` holds the typical car-simulator ranges of a classical washout as published
(after Reid & Nahon 1985 and Nahon & Reid 1990): what ``optimised-washout``
and ``optimised-washout-train`` search, fixed before any result with them was seen.
:meth:`SearchSpace.for_pair` gives a space on another axis pair: on the longitudinal pair
(:data:`PUBLISHED_LONGITUDINAL`) the tilt-rate limit is the pitch threshold, 3.6 deg/s,
instead of roll's 3 deg/s, and the ranges are the same.
:data:`WIDE` is the space the first optimised washout searched: ranges far beyond a washout
filter's usual ones, wide enough to let the optimum sit close to a pass-through of f_y on a
short run (``optimised-washout-wide``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mcabench.algorithms.washout.classical import WashoutConfig
from mcabench.axes import AXIS_PAIRS
from mcabench.constants import ROLL_RATE_THRESHOLD

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TunedParameter:
    """One tuned parameter of :class:`WashoutConfig` and its search range.

    Attributes
    ----------
    name : str
        Field of :class:`WashoutConfig`.
    lower, upper : float
        Bounds of the search, in ``unit``.
    log : bool
        Whether the search is uniform in ``log(value)`` (frequencies span decades) rather
        than in ``value``.
    unit : str
        Unit of the value.
    meaning : str
        What it does, for people.
    """

    name: str
    lower: float
    upper: float
    log: bool
    unit: str
    meaning: str

    def value(self, u: float) -> float:
        """The parameter at position ``u`` in [0, 1] of its range."""
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            v = self.lower * (self.upper / self.lower) ** u
        else:
            v = self.lower + u * (self.upper - self.lower)
        return min(self.upper, max(self.lower, v))

    def position(self, value: float) -> float:
        """Inverse of :meth:`value`: where ``value`` lies in [0, 1] of the range."""
        if self.log:
            return math.log(value / self.lower) / math.log(self.upper / self.lower)
        return (value - self.lower) / (self.upper - self.lower)

    def as_dict(self) -> dict[str, Any]:
        """The range as recorded in rows and tuned files."""
        return {
            "lower": self.lower,
            "upper": self.upper,
            "scale": "log" if self.log else "linear",
            "unit": self.unit,
        }


@dataclass(frozen=True)
class SearchSpace:
    """The tuned parameters, their ranges, and the fixed rest of :class:`WashoutConfig`.

    Attributes
    ----------
    name : str
        Short name, recorded in tuned files and rows (``"wide"``, ``"reid-nahon"``).
    parameters : tuple of TunedParameter
        The tuned parameters, in the order of the search vector.
    fixed : dict
        The :class:`WashoutConfig` fields that are not tuned.
    source : str
        Where the ranges come from.
    """

    name: str
    parameters: tuple[TunedParameter, ...]
    fixed: dict[str, float | str | None] = field(hash=False)
    source: str = ""

    @property
    def dim(self) -> int:
        """Number of tuned parameters."""
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the tuned parameters."""
        return tuple(p.name for p in self.parameters)

    def config(self, u: ArrayLike) -> WashoutConfig:
        """The :class:`WashoutConfig` at the search vector ``u`` (shape (dim,), in [0, 1])."""
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (self.dim,):
            raise ValueError(f"search vector must have shape ({self.dim},), got {u.shape}")
        values: dict[str, Any] = {
            p.name: p.value(x) for p, x in zip(self.parameters, u, strict=True)
        }
        return WashoutConfig(**values, **self.fixed)

    def position(self, config: WashoutConfig) -> FloatArray:
        """Position of ``config``'s tuned parameters in the search cube (inverse of
        :meth:`config`)."""
        return np.array([p.position(float(getattr(config, p.name))) for p in self.parameters])

    def ranges(self) -> dict[str, Any]:
        """The space as recorded in ``describe()`` and tuned files: name, ranges, fixed."""
        return {
            "name": self.name,
            "tuned": {p.name: p.as_dict() for p in self.parameters},
            "fixed": dict(self.fixed),
            "source": self.source,
        }

    def for_pair(self, pair: str) -> SearchSpace:
        """This space on axis pair ``pair`` (:mod:`mcabench.axes`): the same name and ranges,
        with the tilt-rate limit at that pair's rate threshold.

        The spaces are defined for the lateral pair (the roll threshold, 3 deg/s), which gets
        the space itself; the longitudinal pair gets the pitch threshold, 3.6 deg/s, and
        everything else unchanged.
        """
        if pair == "lateral":
            return self
        rate = AXIS_PAIRS[pair].rate_threshold
        return replace(
            self,
            fixed=self.fixed | {"tilt_rate_max": rate},
            source=f"{self.source}; on the {pair} pair the tilt-rate limit is its rate "
            f"threshold, {math.degrees(rate):g} deg/s",
        )


FIXED: dict[str, float | str | None] = {
    # Critically damped, as usual (Reid & Nahon 1985); the tilt is rate limited anyway, and a
    # 9-parameter search found J insensitive to it (it ended at either bound).
    "lp_zeta": 1.0,
    # The vehicle's roll rate unscaled: the 9-parameter search put it at its upper bound 1.0.
    "k_roll": 1.0,
    # The roll perception threshold, 3 deg/s: the tilt-rate limit of the paper's problem.
    "tilt_rate_max": ROLL_RATE_THRESHOLD,
    "f_limit": None,
    # The limit on |omega - omega_v|, the platform's roll rate beyond the vehicle's.
    "limit_mode": "relative",
}
"""The washout settings that are not tuned. Seven tuned parameters, not all nine of the
structure, because SHGO triangulates its samples (Delaunay) and that cost grows steeply with
the dimension: 128 Sobol points take 3 s to triangulate in 7-D and 77 s in 9-D."""

WIDE = SearchSpace(
    name="wide",
    parameters=(
        TunedParameter("k_hp", 0.0, 1.0, False, "-", "scale of f_y into the translational channel"),
        TunedParameter(
            "hp_wn", 0.2, 5.0, True, "rad/s", "natural frequency of the 2nd-order high-pass"
        ),
        TunedParameter("hp_zeta", 0.5, 2.0, False, "-", "damping ratio of the 2nd-order high-pass"),
        TunedParameter("hp_wb", 0.01, 2.0, True, "rad/s", "break frequency of the 3rd-order term"),
        TunedParameter("k_tilt", 0.0, 1.0, False, "-", "scale of f_y into tilt coordination"),
        TunedParameter("lp_wn", 0.5, 20.0, True, "rad/s", "natural frequency of the tilt low-pass"),
        TunedParameter(
            "roll_wr", 0.01, 5.0, True, "rad/s", "break frequency of the roll high-pass"
        ),
    ),
    # As first shipped: the rate limit on the tilt channel alone (classical.py).
    fixed=FIXED | {"limit_mode": "tilt"},
    source="mcabench's first optimised washout: ranges chosen wide, not from the literature",
)
"""The first optimised washout's search space (``optimised-washout-wide``)."""

PUBLISHED = SearchSpace(
    name="published",
    parameters=(
        # The literature scales f_y once, before both channels; mcabench's washout has a scale
        # per channel, and each is searched over the published scale range.
        TunedParameter("k_hp", 0.5, 1.0, False, "-", "scale of f_y into the translational channel"),
        TunedParameter(
            "hp_wn", 1.0, 2.5, True, "rad/s", "natural frequency of the 2nd-order high-pass"
        ),
        TunedParameter("hp_zeta", 0.7, 1.0, False, "-", "damping ratio of the 2nd-order high-pass"),
        TunedParameter("hp_wb", 0.1, 0.5, True, "rad/s", "break frequency of the 3rd-order term"),
        TunedParameter("k_tilt", 0.5, 1.0, False, "-", "scale of f_y into tilt coordination"),
        TunedParameter("lp_wn", 2.0, 5.0, True, "rad/s", "natural frequency of the tilt low-pass"),
        TunedParameter("roll_wr", 1.0, 2.5, True, "rad/s", "break frequency of the roll high-pass"),
    ),
    # lp_zeta 1 is the published value; k_roll 1 lies in the published scale range.
    fixed=FIXED,
    source=(
        "typical car-simulator values of the classical washout (Reid & Nahon "
        "1985, UTIAS Report 296; Nahon & Reid 1990, J. Guidance 13(2)): wn 1-2.5 rad/s, "
        "zeta 0.7-1, wb 0.1-0.5 rad/s, wLP 2-5 rad/s, zetaLP 1, wr 1-2.5 rad/s, scale 0.5-1"
    ),
)
"""The published classical-washout ranges (``optimised-washout``, ``optimised-washout-train``)."""

PUBLISHED_LONGITUDINAL = PUBLISHED.for_pair("longitudinal")
"""The published ranges on the longitudinal pair: the tilt rate at the pitch threshold."""

SPACES: dict[str, SearchSpace] = {s.name: s for s in (PUBLISHED, WIDE)}
"""The search spaces by name."""

PARAMETERS = WIDE.parameters
"""The tuned parameters of :data:`WIDE`, in the order of the search vector."""


def washout_config(u: ArrayLike, space: SearchSpace = WIDE) -> WashoutConfig:
    """The :class:`WashoutConfig` at the search vector ``u`` of ``space``."""
    return space.config(u)


def search_vector(config: WashoutConfig, space: SearchSpace = WIDE) -> FloatArray:
    """Position of ``config`` in the search cube of ``space`` (inverse of
    :func:`washout_config`)."""
    return space.position(config)


__all__ = [
    "FIXED",
    "PARAMETERS",
    "PUBLISHED",
    "PUBLISHED_LONGITUDINAL",
    "SPACES",
    "WIDE",
    "SearchSpace",
    "TunedParameter",
    "search_vector",
    "washout_config",
]
