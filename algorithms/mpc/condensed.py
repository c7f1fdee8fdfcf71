"""The cueing QP with the platform states eliminated (what ``mpc`` solves each cycle).

:func:`condense` turns a :class:`~mcabench.algorithms.mpc.problem.CueingQP` into a
:class:`CondensedQP` of the commands alone: fewer variables and no equality rows, so that
an OSQP iteration costs about half as much (docs/algorithms/mpc.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mcabench.algorithms.mpc.problem import N_U, CueingQP

FloatArray = NDArray[np.float64]

CACHE_SIZE = 8
"""Condensed problems kept (one per cached QP of the controller)."""


@dataclass(frozen=True)
class CondensedQP:
    """The cueing QP with the states eliminated: decision vector ``w = [u, s]``.

    The dynamics rows of :class:`CueingQP` give the states of a command sequence exactly,
    ``x = X_from_b b - X_from_u u`` with ``b = -G p``, so ``z = T w + S b`` and the QP is::

        min 1/2 w' P w + (Q p)' w   s.t.  l_in - F p <= A w <= u_in - F p

    with ``P = T' P_z T``, ``Q p = T' (q_z + P_z S b)``, ``A = A_in T`` and ``F p = A_in S b``.
    The same problem (same minimiser, costs equal up to a constant), a third of the
    variables (48 instead of 160 for ``mpc``), no equality rows, and a dense but small
    Hessian: an OSQP iteration costs about half as much, and a warm start needs no states.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n_w, n_w)
        Upper triangle of the condensed Hessian.
    A : scipy.sparse.csc_matrix, shape (n_in, n_w)
        The inequality rows in ``w``.
    M : scipy.sparse.csr_matrix, shape (n_w + n_in, n_p)
        ``[Q; F]``: ``p`` to the linear cost and the shift of the bounds.
    T : ndarray, shape (n_var, n_w)
        ``z`` of ``w`` (with ``S b`` added): the full plan of a condensed one.
    """

    P: sp.csc_matrix
    A: sp.csc_matrix
    M: sp.csr_matrix
    T: FloatArray

    @property
    def n_w(self) -> int:
        """Decision variables: commands and slacks."""
        return int(self.P.shape[0])


def condense(qp: CueingQP) -> CondensedQP:
    """Eliminate the states of ``qp`` (:class:`CondensedQP`), exactly up to rounding."""
    n_u, n_xs, n_s, n = N_U * qp.n_blocks, qp.n_eq, qp.n_slack, qp.n_var
    T = np.zeros((n, n_u + n_s))
    T[:n_u, :n_u] = np.eye(n_u)
    T[n_u : n_u + n_xs, :n_u] = -qp.X_from_u
    T[n_u + n_xs :, n_u:] = np.eye(n_s)
    S = np.zeros((n, n_xs))  # z of b, at w = 0
    S[n_u : n_u + n_xs] = qp.X_from_b
    P_z = (qp.P + sp.triu(qp.P, 1).T).toarray()
    M = qp.M.toarray()
    Q_z, B = M[:n], M[n:]  # q_z = Q_z p, b = B p
    SB = S @ B
    P = T.T @ P_z @ T
    Q = T.T @ (Q_z + P_z @ SB)
    A_in = qp.A[qp.n_eq :].toarray()
    A = A_in @ T
    F = A_in @ SB
    P_c = sp.csc_matrix(np.triu(0.5 * (P + P.T)))
    A_c = sp.csc_matrix(A)
    M_c = sp.csr_matrix(np.vstack((Q, F)))
    for m in (P_c, A_c, M_c):
        m.eliminate_zeros()
    return CondensedQP(P=P_c, A=A_c, M=M_c, T=T)


_CONDENSED: dict[int, tuple[CueingQP, CondensedQP]] = {}


def condensed_for(qp: CueingQP) -> CondensedQP:
    """The condensed form of a cached QP, derived once (a few ms)."""
    hit = _CONDENSED.get(id(qp))
    if hit is None or hit[0] is not qp:
        if len(_CONDENSED) >= CACHE_SIZE:
            _CONDENSED.pop(next(iter(_CONDENSED)))
        hit = _CONDENSED[id(qp)] = (qp, condense(qp))
    return hit[1]
