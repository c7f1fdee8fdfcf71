"""Built-in scenarios, installed as ``mcabench.scenarios``.

``BUILTIN_SCENARIOS`` maps a scenario id to the ``module:attribute`` of its
:class:`mcabench.ScenarioGenerator` instance; the registry imports it only when used.
"""

from __future__ import annotations

BUILTIN_SCENARIOS: dict[str, str] = {
    "lane-change-random": "mcabench.scenarios.lane_change:LANE_CHANGE_RANDOM",
    "iso3888-1-dlc": "mcabench.scenarios.iso3888:ISO3888_DLC",
}
