"""Built-in scenarios, installed as ``mcabench.scenarios``.

``BUILTIN_SCENARIOS`` maps a scenario id to the ``module:attribute`` of its
:class:`mcabench.ScenarioGenerator` instance; the registry imports it only when used.
"""

from __future__ import annotations

BUILTIN_SCENARIOS: dict[str, str] = {
    "lane-change-random": "mcabench.scenarios.lane_change:LANE_CHANGE_RANDOM",
    "iso3888-1-dlc": "mcabench.scenarios.iso3888:ISO3888_DLC",
    "iso3888-2-lc": "mcabench.scenarios.iso3888_2:ISO3888_2_LC",
    "slalom": "mcabench.scenarios.slalom:SLALOM",
    "brake-random": "mcabench.scenarios.longitudinal:BRAKE_RANDOM",
    "emergency-brake": "mcabench.scenarios.longitudinal:EMERGENCY_BRAKE",
    "lane-change-braking": "mcabench.scenarios.longitudinal:LANE_CHANGE_BRAKING",
}

NOT_ON_DEFAULT_BOARD: frozenset[str] = frozenset({"iso3888-2-lc", "slalom", "brake-random"})
"""Registered scenarios a default board leaves out, named with ``--scenarios``: harsh
manoeuvres for latency and limit checks, and ``brake-random``, five 100 s runs per row
that would double the default board's time (the committed board in results/ has it)."""
