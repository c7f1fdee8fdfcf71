"""The OSQP side of the controller: its settings, its status codes and its solver object.

The controller calls the extension-level solver behind ``osqp.OSQP`` directly: the
wrapper's ``update()`` and ``solve()`` add about 50 us per cycle (docs/algorithms/mpc.md).
"""

from __future__ import annotations

from typing import Any

import osqp

from mcabench.algorithms.mpc.config import MPCConfig

SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
CAPPED = (
    int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
    int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE),
)


def osqp_settings(config: MPCConfig) -> dict[str, Any]:
    """OSQP settings of the controller (osqp 1.x names).

    No polishing: it refactorises a reduced KKT system every cycle, and the projection
    (:func:`project`) already makes the applied command respect the limits exactly.
    """
    return {
        "eps_abs": config.eps,
        "eps_rel": config.eps,
        "max_iter": config.max_iter,
        "check_termination": config.check_termination,
        "rho": config.rho,
        "check_dualgap": config.check_dualgap,
        "polishing": False,
        "warm_starting": True,
        "verbose": False,
    }


OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))
"""OSQP's infinity: bounds beyond it are clipped to it."""


def core_solver(solver: Any) -> Any:
    """The extension-level solver behind ``osqp.OSQP`` (set up).

    Its ``update_data_vec``, ``warm_start``, ``solve``, ``info`` and ``solution`` are what
    the wrapper's ``update()``, ``warm_start()`` and ``solve()`` call; the wrapper adds about
    50 us per cycle around them (clipping the bounds to OSQP's infinity and copying every
    info field into a fresh namespace on each solve). Only reachable through its private
    attribute (osqp 1.x); an osqp without it raises here rather than mid-run.
    """
    core = getattr(solver, "_solver", None)
    for name in ("update_data_vec", "warm_start", "solve", "info", "solution"):
        if not hasattr(core, name):
            raise RuntimeError(
                f"osqp {getattr(osqp, '__version__', '?')}: the solver object has no "
                f"{name!r}; mcabench's mpc needs osqp 1.x"
            )
    return core
