"""mcabench: an open benchmark suite for motion cueing algorithms.

The public interface that algorithms, scenarios and outside code rely on is exported here.
"""

from __future__ import annotations

from mcabench.constants import DEFAULT_DT, GRAVITY
from mcabench.types import (
    NEUTRAL,
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    JointSetup,
    PlatformCommand,
    PlatformState,
    Scenario,
    ScenarioGenerator,
    Workspace,
)
from mcabench.version import __version__


def __getattr__(name: str) -> object:
    # The board API pulls in the registry, executors and plotting: loaded on first use so
    # that `import mcabench` stays light for algorithm and plugin code.
    if name in ("run_board", "Board"):
        from mcabench import board

        return getattr(board, name)
    raise AttributeError(f"module 'mcabench' has no attribute {name!r}")


__all__ = [
    "DEFAULT_DT",
    "GRAVITY",
    "NEUTRAL",
    "Board",
    "CueingAlgorithm",
    "CueingInput",
    "CueingSetup",
    "JointSetup",
    "PlatformCommand",
    "PlatformState",
    "Scenario",
    "ScenarioGenerator",
    "Workspace",
    "__version__",
    "run_board",
]
