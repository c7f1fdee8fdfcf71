"""The version of mcabench, recorded in every results.json."""

from __future__ import annotations

__version__ = "0.1.0"
