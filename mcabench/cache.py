"""The per-user cache folder, where algorithms keep what they derive once and reuse.

``$MCABENCH_CACHE`` if set, else ``$XDG_CACHE_HOME/mcabench``, else ``~/.cache/mcabench``.
Inside a board row's algorithm process ``$MCABENCH_CACHE`` names that algorithm's own folder
(``<cache>/algorithms/<id>``, docs/security.md), the only place besides its working folder
it may write; so an algorithm that keeps files under :func:`user_cache_dir` finds them again
in its next row, and never sees another algorithm's.
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_VARIABLE = "MCABENCH_CACHE"
"""Environment variable that names the cache folder."""


def user_cache_dir() -> Path:
    """The cache folder: ``$MCABENCH_CACHE``, else ``$XDG_CACHE_HOME/mcabench``, else
    ``~/.cache/mcabench``."""
    if os.environ.get(CACHE_VARIABLE):
        return Path(os.environ[CACHE_VARIABLE])
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "mcabench"
