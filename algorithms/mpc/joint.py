"""Both axis pairs in one QP, for a workspace that couples them: the disc over x and y.

On a combined run with the seed's disc workspace, ``sqrt(x^2 + y^2) <= radius``, the two
pairs' problems share one constraint, so ``mpc`` solves them together
(:attr:`~mcabench.types.CueingAlgorithm.cues_jointly`). The joint QP stacks the two pairs'
condensed QPs (:mod:`.condensed`) block-diagonally and adds, at every prediction node, the
disc as an inscribed regular polygon of ``MPCConfig.disc_sides`` sides over the two pairs'
stopping points ``(x + t_stop v_x, y + t_stop v_y)``::

    c_j sx_i + s_j sy_i <= R cos(pi / n) - margin_i      (c_j, s_j) = (cos, sin)(2 pi j / n)

Inscribed, so that a plan inside the polygon is inside the disc (the polygon gives up at
most ``1 - cos(pi / n)`` of the radius: 1.9 % with 16 sides). States are affine in the
commands (``z = T w + S b``), so each row is dense in the two pairs' accelerations up to its
node and its bound moves with the state every cycle, like the condensed bounds. The
positions themselves get no polygon rows (each pair's box rows still hold them to the
radius): the stopping point leads the position, and on ``lane-change-braking`` rows for both
took 1.7 times the solve time of the stopping points alone for a slightly higher J
(docs/algorithms/mpc.md).

The first command is then projected onto the exact hard limits of the next state
(:class:`~.projection.JointProjection`): each pair's box and the polygon at the next position
and the next stopping point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from mcabench.algorithms.mpc.osqp_backend import OSQP_INFTY, core_solver, osqp_settings
from mcabench.algorithms.mpc.projection import PAIR_ORDER, JointProjection
from mcabench.types import PlatformCommand

if TYPE_CHECKING:
    from mcabench.algorithms.mpc.controller import MPC
    from mcabench.types import CueingInput

FloatArray = NDArray[np.float64]


def polygon(n_sides: int, radius: float) -> tuple[FloatArray, float]:
    """Outward normals ``(n_sides, 2)`` and apothem of the regular polygon inscribed in the
    disc of ``radius`` (its vertices on the circle)."""
    if n_sides < 3:
        raise ValueError(f"a polygon needs at least 3 sides, got {n_sides}")
    angles = 2.0 * np.pi * np.arange(n_sides) / n_sides
    return np.column_stack((np.cos(angles), np.sin(angles))), radius * math.cos(math.pi / n_sides)


class JointQP:
    """The two pairs' condensed QPs stacked, with the polygon rows, solved by one OSQP.

    Parameters
    ----------
    controllers : mapping of str to MPC
        Each pair's controller, reset for its pair (its condensed QP, parameters, bounds
        and warm starts are used; its own solver is not).
    radius : float
        The disc's radius, m.
    n_sides : int
        Sides of the inscribed polygon.
    """

    def __init__(self, controllers: Mapping[str, MPC], radius: float, n_sides: int) -> None:
        self.controllers = [controllers[p] for p in PAIR_ORDER]
        self.by_pair = dict(zip(PAIR_ORDER, self.controllers, strict=True))
        for c in self.controllers:
            if c._cqp is None:
                raise ValueError("joint cueing needs the condensed QP (MPCConfig.condensed)")
        self.normals, self.apothem = polygon(n_sides, radius)
        first = self.controllers[0]
        qp, config = first._qp, first._active
        assert qp is not None
        n_nodes = qp.n_blocks
        # The stopping point of every node as affine maps of each pair's w and p:
        # z = T w + S B p, the state part of S B p being X_from_b B p.
        maps = []
        for c in self.controllers:
            cq, cqp = c._qp, c._cqp
            assert cq is not None and cqp is not None
            n_u, nx = c._n_u, cq.n_x
            pos = n_u + nx * np.arange(n_nodes)
            B = cq.M[cq.n_var :].toarray()
            X = cq.X_from_b
            T_stop = cq.limits.t_stop
            w_pos, w_vel = cqp.T[pos], cqp.T[pos + 1]
            p_pos, p_vel = X[pos - n_u] @ B, X[pos - n_u + 1] @ B
            maps.append((w_pos + T_stop * w_vel, p_pos + T_stop * p_vel))
        (wx, self._px), (wy, self._py) = maps
        c_, s_ = self.normals[:, 0], self.normals[:, 1]
        # Rows: side j, then node i.
        rows_x = (c_[:, None, None] * wx[None, :, :]).reshape(-1, wx.shape[1])
        rows_y = (s_[:, None, None] * wy[None, :, :]).reshape(-1, wy.shape[1])
        poly = np.hstack((rows_x, rows_y))
        poly[np.abs(poly) < 1e-14 * np.abs(poly).max()] = 0.0
        margin = np.where(np.arange(n_nodes) < config.lead_steps, 0.0, config.y_margin)
        self._reach = self.apothem - margin  # per node
        self.n_poly = poly.shape[0]
        P = sp.block_diag([c._cqp.P for c in self.controllers], format="csc")
        A = sp.vstack(
            (sp.block_diag([c._cqp.A for c in self.controllers]), sp.csc_matrix(poly)),
            format="csc",
        )
        self.n_w = [c._cqp.n_w for c in self.controllers]
        self.n_rows = [len(c._l) for c in self.controllers]
        self._l = np.full(A.shape[0], -OSQP_INFTY)
        self._u = np.full(A.shape[0], OSQP_INFTY)
        self._q = np.zeros(P.shape[0])
        self._z0 = np.zeros(P.shape[0])
        self._y0 = np.zeros(A.shape[0])
        self._y_poly = np.zeros(self.n_poly)
        self._poly_idx = self._node_shift(qp.blocks)
        self.solver = osqp.OSQP()
        self.solver.setup(P, self._q, A, self._l, self._u, **osqp_settings(config))
        self.core = core_solver(self.solver)
        self.project = JointProjection(
            {p: c._limits for p, c in zip(PAIR_ORDER, self.controllers, strict=True)},
            first._dt, self.normals, self.apothem,
        )  # fmt: skip

    def _node_shift(self, blocks: tuple[int, ...]) -> NDArray[np.intp]:
        """Index map of the polygon rows' duals from one cycle to the next: each node takes
        the old node whose end is nearest in time (as the pairs' own rows, ``_Shift``)."""
        ends = np.cumsum(blocks)
        nb = len(blocks)
        nearest = np.array([min(int(np.argmin(np.abs(ends - (e + 1)))), nb - 1) for e in ends])
        return np.concatenate([j * nb + nearest for j in range(len(self.normals))])

    def solve(self) -> tuple[int, int, list[FloatArray], list[FloatArray]]:
        """Solve this cycle's joint QP from the pairs' posed data (their ``_pose``).

        Returns OSQP's status value, its iterations, and each pair's primal and dual iterate.
        """
        cx, cy = self.controllers
        nx_w = self.n_w[0]
        nx_r, ny_r = self.n_rows
        q, z0, y0, lo, hi = self._q, self._z0, self._y0, self._l, self._u
        q[:nx_w], q[nx_w:] = cx._q, cy._q
        z0[:nx_w], z0[nx_w:] = cx._z0, cy._z0
        lo[:nx_r], lo[nx_r : nx_r + ny_r] = cx._l, cy._l
        hi[:nx_r], hi[nx_r : nx_r + ny_r] = cx._u, cy._u
        y0[:nx_r], y0[nx_r : nx_r + ny_r], y0[nx_r + ny_r :] = cx._y, cy._y, self._y_poly
        # The polygon's bounds: reach minus the offsets of the state (S B p) of each pair.
        off_x = self._px @ cx._p
        off_y = self._py @ cy._p
        c, s = self.normals[:, 0], self.normals[:, 1]
        bound = self._reach[None, :] - c[:, None] * off_x[None, :] - s[:, None] * off_y[None, :]
        hi[nx_r + ny_r :] = np.minimum(bound.ravel(), OSQP_INFTY)
        core = self.core
        core.update_data_vec(q, lo, hi)
        core.warm_start(z0, y0)
        core.solve()
        info, sol = core.info, core.solution
        x, y = sol.x, sol.y
        self._y_poly = y[nx_r + ny_r :][self._poly_idx]
        return (
            int(info.status_val),
            int(info.iter),
            [x[:nx_w], x[nx_w:]],
            [y[:nx_r], y[nx_r : nx_r + ny_r]],
        )


def step_joint(joint: JointQP, inputs: Mapping[str, CueingInput]) -> dict[str, PlatformCommand]:
    """One cycle of both pairs: load, pose, solve together, take each pair's plan, project
    jointly; each pair's controller counts what happened to its command."""
    controllers = joint.by_pair
    moving = [controllers[p]._load(inputs[p]) for p in PAIR_ORDER]
    if not any(moving):
        for c in joint.controllers:
            c._rest()
        joint._y_poly[:] = 0.0
        return dict.fromkeys(PAIR_ORDER, PlatformCommand(a=0.0, omega=0.0))
    for c in joint.controllers:
        c._pose()
    status, iters, xs, ys = joint.solve()
    targets = {
        p: controllers[p]._accept(status, iters, x, y, inputs[p].platform)
        for p, x, y in zip(PAIR_ORDER, xs, ys, strict=True)
    }
    states = {p: inputs[p].platform for p in PAIR_ORDER}
    refs = {p: inputs[p].omega_v for p in PAIR_ORDER}
    projected, feasible = joint.project(targets, states, refs)
    for p in PAIR_ORDER:
        (a, w), (a_p, w_p) = targets[p], projected[p]
        controllers[p]._count_projection(a, w, a_p, w_p, feasible, refs[p])
    return {p: PlatformCommand(a=a_p, omega=w_p) for p, (a_p, w_p) in projected.items()}
