"""The optional C build of ``ppo``'s step (``_kernels.c``): its actor and two functions, or ``None``
where the extension was not built (no compiler at install time); the callers then run the
same arithmetic in Python and NumPy.

The extension is loaded by name: it imports nothing of mcabench, and a plain relative import
of it would read, to the import-cycle check, as an import of this package's ``__init__``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ._kernels import TanhActor as CTanhActor


def _extension() -> ModuleType | None:
    try:
        return importlib.import_module(f"{__package__}._kernels")
    except ImportError:  # pragma: no cover - exercised where no compiler was at hand
        return None


_EXTENSION = _extension()

TanhActor: type[CTanhActor] | None = None if _EXTENSION is None else _EXTENSION.TanhActor
"""The one-pass odd actor in one call (``TanhActor(w0, w1, w2).mean(head, src, idx)``)."""

sway_can_stop: Callable[[float, float, float, float, float, float, float], bool] | None = (
    None if _EXTENSION is None else _EXTENSION.sway_can_stop
)
""":meth:`.guard.SwayGuard.filter`'s test, ``(y, v, a, da, y_limit, da_max, dt) -> bool``."""

sway_largest_safe: Callable[[float, float, float, float, float, float, float], float] | None = (
    None if _EXTENSION is None else _EXTENSION.sway_largest_safe
)
""":meth:`.guard.SwayGuard.filter`'s search where its test fails, ``(y, v, a, da, y_limit,
da_max, dt) -> float``."""
