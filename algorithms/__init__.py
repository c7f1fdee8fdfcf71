"""Built-in motion cueing algorithms, installed as ``mcabench.algorithms``.

Each family lives in its own subpackage. ``BUILTIN_ALGORITHMS`` maps an algorithm id to the
``module:attribute`` of its class; the registry imports a class only when it is used.
"""

from __future__ import annotations

BUILTIN_ALGORITHMS: dict[str, str] = {
    "no-motion": "mcabench.algorithms.no_motion:NoMotion",
    "classical-washout": "mcabench.algorithms.washout:ClassicalWashout",
    "optimised-washout": "mcabench.algorithms.washout:OptimisedWashout",
    "optimised-washout-train": "mcabench.algorithms.washout:OptimisedWashoutTrain",
    "optimised-washout-wide": "mcabench.algorithms.washout:OptimisedWashoutWide",
    "mpc": "mcabench.algorithms.mpc:MPC",
    "mpc-free-tilt": "mcabench.algorithms.mpc:MPCFreeTilt",
    "ppo": "mcabench.algorithms.ppo:PPOCueing",
    "ppo-paper": "mcabench.algorithms.ppo:PPOPaperCueing",
    "ppo-preview": "mcabench.algorithms.ppo:PPOPreviewCueing",
    "ppo-guarded": "mcabench.algorithms.ppo:PPOGuardedCueing",
    "ppo-sensed": "mcabench.algorithms.ppo:PPOSensedCueing",
}

NOT_ON_DEFAULT_BOARD: frozenset[str] = frozenset(
    {"mpc-free-tilt", "optimised-washout-wide", "ppo-guarded"}
)
"""Registered ids a default board leaves out (variants kept for comparison); name them with
``--algorithms``."""
