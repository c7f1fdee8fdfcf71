"""Projection of a command onto the hard limits of the next state: what makes every
applied command of ``mpc`` exactly admissible, whatever the solver returned.

One pair (:func:`project`): each limit of the next state is linear in the command, so the
admissible commands are a box. Both pairs of a joint run on the disc (:class:`JointProjection`):
each pair's box and the inscribed polygon at the next position and stopping point, a small
convex set in the two accelerations.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from mcabench.algorithms.mpc.problem import Limits
from mcabench.types import PlatformState

FloatArray = NDArray[np.float64]

SAFETY = 1e-9
"""Relative slack of the projection's bounds, so that the platform's own float arithmetic
(which sums in another order) cannot land a hair outside a limit."""

PAIR_ORDER = ("longitudinal", "lateral")
"""The joint projection's first coordinate is the longitudinal position x, its second the
lateral y."""


def project(
    a: float,
    omega: float,
    state: PlatformState,
    limits: Limits,
    dt: float,
    omega_ref: float | None = None,
) -> tuple[float, float, bool]:
    """Closest command to ``(a, omega)`` whose next state is inside the hard limits.

    The limits are the bounds on a, omega, v, phi and y of the next state and the
    stoppability condition |y + v t_stop| <= y_max; each is linear in the command, so the
    admissible set is a box. From any state that satisfies them, braking at a = -v/t_stop
    with omega = 0 stays inside, so the box is never empty (up to rounding, where the
    braking command is returned).

    With ``omega_ref`` (the vehicle's roll rate, rad/s) and a tilt-rate limit, ``omega`` is
    also kept within ``limits.tilt_rate_max`` of it where the hard roll limits allow; where
    they do not, the admissible roll rate nearest to that band is returned.

    Returns
    -------
    a, omega : float
        The command, m/s^2 and rad/s.
    feasible : bool
        False when the box was empty and braking was returned instead.
    """
    bounds = command_bounds(state, limits, dt)
    if bounds is None:
        return brake(state, limits, dt), 0.0, False
    lo, hi, w_lo, w_hi = bounds
    return min(max(a, lo), hi), clamp_rate(omega, w_lo, w_hi, limits, omega_ref), True


def clamp_rate(
    omega: float, w_lo: float, w_hi: float, limits: Limits, omega_ref: float | None
) -> float:
    """``omega`` within ``tilt_rate_max`` of ``omega_ref`` (when both are given), then
    within the hard bounds ``[w_lo, w_hi]``, which win."""
    if omega_ref is not None and limits.tilt_rate_max is not None:
        r = limits.tilt_rate_max * (1.0 - SAFETY)
        omega = min(max(omega, omega_ref - r), omega_ref + r)
    return min(max(omega, w_lo), w_hi)


def command_bounds(
    state: PlatformState, limits: Limits, dt: float
) -> tuple[float, float, float, float] | None:
    """The box of commands ``(a_lo, a_hi, omega_lo, omega_hi)`` whose next state is inside
    the hard limits (:func:`project`), or None when it is empty (up to rounding)."""
    y, v, phi = state.y, state.v, state.phi
    s = 1.0 - SAFETY
    ym, vm, T = limits.y_max * s, limits.v_max * s, limits.t_stop
    lo, hi = -limits.a_max * s, limits.a_max * s
    # v' = v + a dt
    lo, hi = max(lo, (-vm - v) / dt), min(hi, (vm - v) / dt)
    # y' = y + v dt + a dt^2 / 2
    k = 0.5 * dt * dt
    lo, hi = max(lo, (-ym - y - v * dt) / k), min(hi, (ym - y - v * dt) / k)
    # y' + T v' = y + v (dt + T) + a (dt^2 / 2 + T dt)
    k2 = k + T * dt
    c = y + v * (dt + T)
    lo, hi = max(lo, (-ym - c) / k2), min(hi, (ym - c) / k2)
    pm, wm = limits.phi_max * s, limits.omega_max * s
    w_lo, w_hi = max(-wm, (-pm - phi) / dt), min(wm, (pm - phi) / dt)
    if lo > hi or w_lo > w_hi:
        return None
    return lo, hi, w_lo, w_hi


def brake(state: PlatformState, limits: Limits, dt: float) -> float:
    """Braking acceleration a = -v / t_stop (at most a_max), m/s^2: it keeps y + v t_stop
    constant while v decays, so a stoppable state stays stoppable."""
    return min(max(-state.v / max(limits.t_stop, dt), -limits.a_max), limits.a_max)


def closest_admissible(target: FloatArray, G: FloatArray, h: FloatArray) -> FloatArray | None:
    """The point of ``{u : G u <= h}`` (2-D, bounded) nearest to ``target``; None when empty.

    Exact: the nearest point is the target itself, its projection onto one constraint's
    line, or a vertex (two lines' intersection); the admissible candidate nearest to the
    target is it.
    """
    tol = 1e-12 * (1.0 + np.abs(h))
    r = G @ target - h
    if (r <= tol).all():
        return target
    norm2 = np.einsum("ij,ij->i", G, G)
    on_lines = target - (r / norm2)[:, None] * G
    i, j = np.triu_indices(len(h), 1)
    det = G[i, 0] * G[j, 1] - G[i, 1] * G[j, 0]
    ok = np.abs(det) > 1e-12 * np.sqrt(norm2[i] * norm2[j])
    i, j, det = i[ok], j[ok], det[ok]
    vertices = np.column_stack(
        ((h[i] * G[j, 1] - h[j] * G[i, 1]) / det, (G[i, 0] * h[j] - G[j, 0] * h[i]) / det)
    )
    candidates = np.vstack((on_lines, vertices))
    admissible = (candidates @ G.T <= h + tol).all(axis=1)
    if not admissible.any():
        return None
    inside = candidates[admissible]
    return np.asarray(inside[np.argmin(((inside - target) ** 2).sum(axis=1))])


class JointProjection:
    """Projection of both pairs' commands on a joint run (the disc): the closest commands
    to the targets whose next states are inside every pair's hard limits and inside the
    polygon of ``normals`` and ``apothem`` (:func:`~mcabench.algorithms.mpc.joint.polygon`)
    at the next position and the next stopping point; braking on both pairs when that set
    is empty.

    The roll and pitch rates are each pair's own (as :func:`project`); the accelerations
    are the point of the convex set nearest to the targets'. From any state whose position
    and stopping point are inside, braking both pairs at ``a = -v / t_stop`` (one ``t_stop``
    for both) moves both along the segment between them, so the set is never empty. The
    constraint directions are fixed for a run and built once; each cycle sets their bounds.
    """

    def __init__(
        self, limits: Mapping[str, Limits], dt: float, normals: FloatArray, apothem: float
    ) -> None:
        self.limits = [limits[p] for p in PAIR_ORDER]
        self.dt = dt
        lx, ly = self.limits
        k = 0.5 * dt * dt
        c, s = normals[:, 0], normals[:, 1]
        self._c, self._s = c, s
        self._reach = apothem * (1.0 - SAFETY)
        # Rows G a <= h: the two boxes, the polygon at the next position, at the next stop.
        self._G = np.vstack((
            [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
            np.column_stack((c * k, s * k)),
            np.column_stack((c * (k + lx.t_stop * dt), s * (k + ly.t_stop * dt))),
        ))  # fmt: skip

    def __call__(
        self,
        targets: Mapping[str, tuple[float, float]],
        states: Mapping[str, PlatformState],
        omega_refs: Mapping[str, float],
    ) -> tuple[dict[str, tuple[float, float]], bool]:
        """``(a, omega)`` per pair, and False when both pairs had to brake instead."""
        dt, (lx, ly) = self.dt, self.limits
        x, y = (states[p] for p in PAIR_ORDER)
        bx, by = command_bounds(x, lx, dt), command_bounds(y, ly, dt)
        a = None
        if bx is not None and by is not None:
            c, s, reach = self._c, self._s, self._reach
            h = np.concatenate((
                [bx[1], -bx[0], by[1], -by[0]],
                reach - c * (x.y + x.v * dt) - s * (y.y + y.v * dt),
                reach - c * (x.y + x.v * (dt + lx.t_stop)) - s * (y.y + y.v * (dt + ly.t_stop)),
            ))  # fmt: skip
            target = np.array([targets[p][0] for p in PAIR_ORDER])
            a = closest_admissible(target, self._G, h)
        if a is None or bx is None or by is None:
            braking = zip(PAIR_ORDER, self.limits, strict=True)
            return {p: (brake(states[p], lim, dt), 0.0) for p, lim in braking}, False
        out = {}
        for p, acc, lim, bounds in zip(PAIR_ORDER, a, self.limits, (bx, by), strict=True):
            w = clamp_rate(targets[p][1], bounds[2], bounds[3], lim, omega_refs[p])
            out[p] = (float(acc), w)
        return out, True
