"""The washout family: classical washout filters with tilt coordination."""

from __future__ import annotations

from mcabench.algorithms.washout.classical import (
    ClassicalWashout,
    WashoutConfig,
    WashoutFilters,
    commands,
    design_filters,
)

__all__ = ["ClassicalWashout", "WashoutConfig", "WashoutFilters", "commands", "design_filters"]
