"""mcabench: an open benchmark suite for motion cueing algorithms.

The public interface that algorithms, scenarios and outside code rely on is exported here.
"""

from __future__ import annotations

from mcabench.types import (
    DEFAULT_DT,
    GRAVITY,
    NEUTRAL,
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    PlatformCommand,
    PlatformState,
    Scenario,
    ScenarioGenerator,
    Workspace,
)

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_DT",
    "GRAVITY",
    "NEUTRAL",
    "CueingAlgorithm",
    "CueingInput",
    "CueingSetup",
    "PlatformCommand",
    "PlatformState",
    "Scenario",
    "ScenarioGenerator",
    "Workspace",
    "__version__",
]
