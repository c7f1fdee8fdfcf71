"""Physical constants and defaults shared by every part of mcabench.

Kept apart from the types so that low-level modules (vestibular models, scenario files,
the vehicle model) can use them without importing the cueing interface.
"""

from __future__ import annotations

import math

GRAVITY = 9.81
"""Standard gravity used throughout mcabench, m/s^2 (ISO 8855 axes, docs/metrics.md)."""

DEFAULT_DT = 0.012
"""The seed platform's control cycle, s."""

SF_THRESHOLD = 0.17
"""Perception threshold of specific force, m/s^2 (Reid & Nahon 1985)."""

ROLL_RATE_THRESHOLD = math.radians(3.0)
"""Perception threshold of roll rate, rad/s (3 deg/s, Reid & Nahon 1985)."""

PITCH_RATE_THRESHOLD = math.radians(3.6)
"""Perception threshold of pitch rate, rad/s (3.6 deg/s, Reid & Nahon 1985)."""

VESTIBULAR_PRESETS: tuple[str, ...] = ("telban2005", "scheidel2024-printed", "reid-nahon")
"""Names of the vestibular model presets (:data:`mcabench.vestibular.PRESETS` defines them;
the option parser lists them without importing python-control)."""

DEFAULT_VESTIBULAR = "telban2005"
"""The preset every board uses unless told otherwise."""
