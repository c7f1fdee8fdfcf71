"""The washout family: classical washout filters with tilt coordination."""

from __future__ import annotations

from mcabench.algorithms.washout.classical import (
    ClassicalWashout,
    WashoutConfig,
    WashoutFilters,
    commands,
    design_filters,
)
from mcabench.algorithms.washout.optimised import OptimisedWashout, OptimisedWashoutTrain

__all__ = [
    "ClassicalWashout",
    "OptimisedWashout",
    "OptimisedWashoutTrain",
    "WashoutConfig",
    "WashoutFilters",
    "commands",
    "design_filters",
]
