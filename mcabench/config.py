"""Algorithm settings: frozen dataclasses built from mappings, where a typo must not pass."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def config_from_dict(cls: type[T], values: Mapping[str, Any]) -> T:
    """``cls(**values)`` for a dataclass ``cls``; unknown keys raise ValueError naming them."""
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} keys: {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    return cls(**values)
