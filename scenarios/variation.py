"""Held-out variations of the built-in scenarios: what a held-out board may change, and why.

A public scenario is fixed (its seed is published, or it has none): an algorithm can learn
it by heart. A held-out board (``mcabench run --held-out``) draws each scenario's seed and a
*variation* from a secret (:mod:`mcabench.held_out`), with a ``numpy.random.Generator``
handed to :meth:`mcabench.ScenarioGenerator.generate_varied`. A variation changes what the
standard or the recording leaves open, inside what a real drive of the same manoeuvre would
show; the ranges were fixed from the physics below before any board was run on them.

The driver (every generated lateral scenario):

- look-ahead time ``Uniform(0.7, 0.9)`` s: the range in which the pure-pursuit driver of
  :class:`~mcabench.scenarios.driver.DriverParams` neither rings (below about 0.6 s) nor cuts
  a lane change into an asymmetric one (1.0 s and more); 0.8 s is the public value.
- steering lag ``Uniform(0.10, 0.20)`` s: the neuromuscular and steering-system lag of a
  driver's arm, typically 0.1-0.2 s; 0.15 s is the public value.
"""

from __future__ import annotations

import numpy as np

from .driver import DriverParams

__all__ = ["LOOK_AHEAD_RANGE", "STEERING_LAG_RANGE", "draw_driver"]

LOOK_AHEAD_RANGE = (0.7, 0.9)
"""Bounds of the held-out driver's look-ahead time, s."""

STEERING_LAG_RANGE = (0.10, 0.20)
"""Bounds of the held-out driver's steering lag, s."""


def draw_driver(rng: np.random.Generator) -> DriverParams:
    """A driver drawn for a held-out run: two draws of ``rng``, look-ahead time then lag."""
    look_ahead = float(rng.uniform(*LOOK_AHEAD_RANGE))
    lag = float(rng.uniform(*STEERING_LAG_RANGE))
    return DriverParams(look_ahead_time=look_ahead, steering_lag=lag)
