"""The washout family: classical washout filters with tilt coordination."""

from __future__ import annotations

from mcabench.algorithms.washout.classical import (
    ClassicalWashout,
    WashoutConfig,
    WashoutFilters,
    commands,
    design_filters,
    honoured_limits,
)
from mcabench.algorithms.washout.optimised import (
    OptimisedWashout,
    OptimisedWashoutTrain,
    OptimisedWashoutWide,
)

__all__ = [
    "ClassicalWashout",
    "OptimisedWashout",
    "OptimisedWashoutTrain",
    "OptimisedWashoutWide",
    "WashoutConfig",
    "WashoutFilters",
    "commands",
    "design_filters",
    "honoured_limits",
]
