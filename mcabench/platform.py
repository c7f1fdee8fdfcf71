"""The shared platform model: per axis pair, a translation and a tilt integrator.

One step of length ``dt`` with command (a, omega) held over the step, on each axis pair in
its cueing frame (:mod:`mcabench.axes`; the lateral pair's names)::

    v'   = v + a dt
    y'   = y + v dt + a dt^2 / 2
    phi' = phi + omega dt

The head's specific force and body rates (:func:`head_signals`) rotate gravity exactly with
Z-Y-X Euler angles without yaw; the translational acceleration acts in the head frame as
commanded, the usual MCA simplification (docs/metrics.md).

The model never clips: a state outside the :class:`~mcabench.types.Workspace` is kept as it
is and reported as a breach, so every algorithm's real motion is what gets scored.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mcabench.constants import GRAVITY
from mcabench.types import NEUTRAL, PlatformCommand, PlatformState

FloatArray = NDArray[np.float64]
T = TypeVar("T", float, FloatArray)


def advance(y: T, v: T, phi: T, a: T, omega: T, dt: float) -> tuple[T, T, T]:
    """One step of the integrator on floats or on numpy arrays (batched environments).

    Returns the new ``(y, v, phi)``; the new acceleration and roll rate are the command's.

    Examples
    --------
    >>> y, v, phi = advance(0.0, 0.0, 0.0, 1.0, 0.1, 0.01)
    >>> round(y, 6), round(v, 6), round(phi, 6)
    (5e-05, 0.01, 0.001)
    """
    return y + v * dt + 0.5 * a * dt * dt, v + a * dt, phi + omega * dt


def discrete_model(dt: float) -> tuple[FloatArray, FloatArray]:
    """``(A, B)`` of the integrator as a linear system, for model-based controllers.

    State ``x = [y, v, phi]``, input ``u = [a, omega]``: ``x[k+1] = A x[k] + B u[k]``, the
    same arithmetic as :func:`advance`.

    Examples
    --------
    >>> A, B = discrete_model(0.01)
    >>> A.shape, B.shape
    ((3, 3), (3, 2))
    """
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([[0.5 * dt * dt, 0.0], [dt, 0.0], [0.0, dt]])
    return A, B


class Platform:
    """Step-by-step platform simulation.

    Parameters
    ----------
    dt : float
        Step length, s.

    Examples
    --------
    >>> platform = Platform(0.01)
    >>> state = platform.apply(PlatformCommand(a=1.0, omega=0.1))
    >>> round(state.y, 6), round(state.v, 6), round(state.phi, 6)
    (5e-05, 0.01, 0.001)
    """

    def __init__(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.dt = float(dt)
        self.state = NEUTRAL

    def reset(self, state: PlatformState = NEUTRAL) -> None:
        """Put the platform at ``state`` (neutral by default)."""
        self.state = state

    def apply(self, command: PlatformCommand) -> PlatformState:
        """Integrate one step of ``command``; returns (and keeps) the new state."""
        s, a, w = self.state, command.a, command.omega
        y, v, phi = advance(s.y, s.v, s.phi, a, w, self.dt)
        self.state = PlatformState(y=y, v=v, a=a, phi=phi, omega=w)
        return self.state


@dataclass(frozen=True)
class PlatformTrajectory:
    """Platform states of one axis pair after each step of a command sequence, arrays of
    shape (n,), in the pair's cueing frame: translation ``y`` (m), ``v``, ``a``; tilt
    ``phi`` (rad) and tilt rate ``omega`` (rad/s).

    Examples
    --------
    >>> track = integrate(np.ones(100), np.zeros(100), 0.01)
    >>> track.y.shape, round(float(track.y[-1]), 4), round(float(track.v[-1]), 4)
    ((100,), 0.5, 1.0)
    """

    y: FloatArray
    v: FloatArray
    a: FloatArray
    phi: FloatArray
    omega: FloatArray


def integrate(
    a: ArrayLike, omega: ArrayLike, dt: float, initial: PlatformState = NEUTRAL
) -> PlatformTrajectory:
    """Vectorised :class:`Platform` over a whole command sequence.

    Parameters
    ----------
    a, omega : array_like, shape (n,)
        Sway acceleration (m/s^2) and roll rate (rad/s) commands, one per step.
    dt : float
        Step length, s.
    initial : PlatformState
        State before the first step.

    Returns
    -------
    PlatformTrajectory
        State after step k at index k (the same numbers as stepping :class:`Platform`,
        up to floating-point summation order).

    Examples
    --------
    >>> track = integrate(np.ones(100), np.full(100, 0.01), 0.01)
    >>> round(float(track.v[-1]), 4), round(float(track.phi[-1]), 4)
    (1.0, 0.01)
    """
    a = np.asarray(a, dtype=np.float64)
    omega = np.asarray(omega, dtype=np.float64)
    v = initial.v + dt * np.cumsum(a)
    v_before = np.concatenate(([initial.v], v[:-1]))
    y = initial.y + np.cumsum(v_before * dt + 0.5 * a * dt * dt)
    phi = initial.phi + dt * np.cumsum(omega)
    return PlatformTrajectory(y=y, v=v, a=a.copy(), phi=phi, omega=omega.copy())


def head_signals(
    tracks: Mapping[str, PlatformTrajectory], g: float = GRAVITY
) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Specific force (m/s^2) and body rate (rad/s) at the head of every pair, frame signs.

    With tilts ``tilt_x = -theta`` and ``phi`` after each step (Z-Y-X Euler angles, no
    yaw), gravity in the head frame gives::

        f_x = a_x - g sin(theta)          = a_x + g sin(tilt_x)
        f_y = a_y + g cos(theta) sin(phi)
        omega_x = phi'                    omega_y = theta' cos(phi)

    A run of one pair reduces to ``f = a + g sin(tilt)`` and ``omega = tilt rate``.

    Examples
    --------
    >>> track = integrate(np.ones(10), np.zeros(10), 0.01)
    >>> f, omega = head_signals({"lateral": track})["lateral"]
    >>> f.shape, round(float(f[-1]), 4), round(float(omega[-1]), 4)
    ((10,), 1.0, 0.0)
    """
    long, lat = tracks.get("longitudinal"), tracks.get("lateral")
    out: dict[str, tuple[FloatArray, FloatArray]] = {}
    if long is not None:
        rate = long.omega if lat is None else long.omega * np.cos(lat.phi)
        out["longitudinal"] = (long.a + g * np.sin(long.phi), rate)
    if lat is not None:
        gravity = g * np.sin(lat.phi) if long is None else g * np.cos(long.phi) * np.sin(lat.phi)
        out["lateral"] = (lat.a + gravity, lat.omega)
    return out
