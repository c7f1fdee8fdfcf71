"""A path-following driver and the closed-loop run of the car along a reference path.

The driver is a pure-pursuit steering controller (Coulter 1992) with a first-order lag
between what it decides and the road-wheel angle (the driver's arm and the steering
system), so that the steering angle, and with it ``a_y`` and the roll rate, are smooth.
Speed is held constant (the vehicle model is a constant-speed one).

Pure pursuit, evaluated every internal step at the centre of gravity:

- project the car onto the path (arc length ``s``) and take the target point at
  ``s + L_d`` along the path, ``L_d = t_la v`` (``t_la`` the look-ahead time);
- with the target at ``(l_x, l_y)`` in vehicle axes and ``l^2 = l_x^2 + l_y^2``, the arc
  through it has curvature ``kappa = 2 l_y / l^2``;
- ask for the steady-state steering angle of that curvature, ``(L + K v^2) kappa``
  (``K`` the understeer gradient): a driver who knows the car, so the car runs on the arc
  rather than outside it.

Everything is deterministic: fixed step, no randomness, no adaptive solver.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from mcabench.constants import GRAVITY

from .vehicle import SingleTrackRollModel, VehicleParams, VehicleTrajectory

__all__ = ["DriverParams", "ReferencePath", "drive", "smoothstep"]

INTERNAL_STEP = 0.001
"""Fixed integration step of the closed loop, s."""


@dataclass(frozen=True)
class DriverParams:
    """Settings of the pure-pursuit driver.

    Attributes
    ----------
    look_ahead_time : float
        Look-ahead distance divided by speed, s. Pure pursuit usually looks 1-1.5 s ahead; 0.8 s is
        used because at 1.0 s and more the driver cuts a single lane change so much that
        its second (counter-steer) lobe of ``f_y`` comes out 15-40 % smaller than the first,
        while the recorded manoeuvre of the seed paper is symmetric (+1.79 / -1.80 m/s^2),
        and the ISO 3888-1 gate clearances shrink. Below about 0.6 s the loop starts to
        ring.
    min_look_ahead : float
        Lower bound on the look-ahead distance, m (keeps low speeds stable).
    steering_lag : float
        Time constant of the first-order lag from commanded to road-wheel angle, s
        (neuromuscular and steering-system lag, typically 0.1-0.2 s).
    """

    look_ahead_time: float = 0.8
    min_look_ahead: float = 3.0
    steering_lag: float = 0.15

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"DriverParams.{name} must be positive and finite, got {value!r}")

    def look_ahead(self, speed: float) -> float:
        """Look-ahead distance at ``speed`` (m/s), m."""
        return max(self.look_ahead_time * speed, self.min_look_ahead)

    def to_dict(self) -> dict[str, float]:
        """The settings as a JSON-serialisable dict."""
        return asdict(self)


class ReferencePath:
    """A planar path, resampled uniformly in arc length.

    Parameters
    ----------
    x, y : array_like, shape (n,)
        Points along the path, m (earth axes, y left), in driving order, dense enough that
        straight segments between them represent it (spacing of 0.1 m or less is plenty).
    ds : float
        Arc-length spacing of the resampled path, m.

    Notes
    -----
    Beyond its ends the path continues straight along its end tangents, so a look-ahead
    point past the end is still defined.
    """

    def __init__(self, x: ArrayLike, y: ArrayLike, ds: float = 0.05) -> None:
        px = np.asarray(x, dtype=np.float64)
        py = np.asarray(y, dtype=np.float64)
        if px.ndim != 1 or px.shape != py.shape or len(px) < 2:
            raise ValueError("ReferencePath needs two 1-D arrays of equal length >= 2")
        seg = np.hypot(np.diff(px), np.diff(py))
        if np.any(seg <= 0):
            raise ValueError("ReferencePath: consecutive points must differ")
        s = np.concatenate(([0.0], np.cumsum(seg)))
        n = math.floor(s[-1] / ds) + 1
        self.ds = float(ds)
        """Arc-length spacing, m."""
        self.s: NDArray[np.float64] = np.arange(n) * ds
        """Arc length of the samples, m, shape (n,)."""
        self.x: NDArray[np.float64] = np.asarray(np.interp(self.s, s, px), dtype=np.float64)
        """x of the samples, m, shape (n,)."""
        self.y: NDArray[np.float64] = np.asarray(np.interp(self.s, s, py), dtype=np.float64)
        """y of the samples, m, shape (n,)."""
        # Python lists: the closed loop reads single elements, where lists beat ndarrays.
        self._xl: list[float] = self.x.tolist()
        self._yl: list[float] = self.y.tolist()

    @property
    def length(self) -> float:
        """Arc length, m."""
        return float(self.s[-1])

    def point(self, s: float) -> tuple[float, float]:
        """Position at arc length ``s`` (m), straight extrapolation past the ends."""
        xl, yl, n = self._xl, self._yl, len(self._xl)
        i = int(s / self.ds)
        i = 0 if i < 0 else (n - 2 if i > n - 2 else i)
        f = s / self.ds - i
        return xl[i] + f * (xl[i + 1] - xl[i]), yl[i] + f * (yl[i + 1] - yl[i])

    def project(self, px: float, py: float, hint: int) -> tuple[float, int]:
        """Arc length of the point of the path nearest to ``(px, py)``.

        Searches locally from segment ``hint`` (the previous answer): the car moves a few
        centimetres per step, so this is a walk of zero or one segments.

        Returns
        -------
        s : float
            Arc length, m (may fall before 0 or past the end: straight extrapolation).
        i : int
            Segment index, to pass back as the next ``hint``.
        """
        xl, yl, n = self._xl, self._yl, len(self._xl)
        i = min(max(hint, 0), n - 2)
        # Walk in one direction only: on the outside of a bend a point can lie past the end
        # of one segment and before the start of the next, and a two-way walk would cycle.
        direction = 0
        while True:
            ex, ey = xl[i + 1] - xl[i], yl[i + 1] - yl[i]
            f = ((px - xl[i]) * ex + (py - yl[i]) * ey) / (ex * ex + ey * ey)
            if f > 1.0 and i < n - 2 and direction >= 0:
                i, direction = i + 1, 1
            elif f < 0.0 and i > 0 and direction <= 0:
                i, direction = i - 1, -1
            else:
                break
        # Inside the path the nearest point is on the segment (a vertex, in the gap case);
        # before the start or past the end the straight extension is used.
        if i > 0:
            f = max(f, 0.0)
        if i < n - 2:
            f = min(f, 1.0)
        return (i + f) * self.ds, i


def drive(
    path: ReferencePath,
    *,
    speed: float,
    duration: float,
    vehicle: VehicleParams | None = None,
    driver: DriverParams | None = None,
    x0: float | None = None,
    y0: float | None = None,
    h: float = INTERNAL_STEP,
) -> VehicleTrajectory:
    """Drive the car along ``path`` at constant ``speed`` with the pure-pursuit driver.

    The car starts at the path's first point (or ``(x0, y0)``) heading along its first
    segment, in straight running (all dynamic states zero).

    Parameters
    ----------
    path : ReferencePath
        Path to follow.
    speed : float
        Forward speed, m/s.
    duration : float
        Simulated time, s.
    vehicle : VehicleParams, optional
        The car (default parameters if omitted).
    driver : DriverParams, optional
        The driver (default settings if omitted).
    x0, y0 : float, optional
        Start position of the centre of gravity, m.
    h : float
        Fixed integration step, s.

    Returns
    -------
    VehicleTrajectory
        The run, sampled every ``h`` from 0 to ``duration``.

    Notes
    -----
    The linear states ``[beta, r, phi, phi_dot, delta]`` advance by the exact zero-order-hold
    discretisation of their ODE over each step (the driver's command is held for one step of
    ``h``); heading and position, the only nonlinear part, advance by the trapezoidal rule.
    """
    vp = vehicle if vehicle is not None else VehicleParams()
    dp = driver if driver is not None else DriverParams()
    model = SingleTrackRollModel(vp, speed)
    v = model.speed
    n = round(duration / h) + 1

    # Augment the vehicle with the steering lag: state [beta, r, phi, phi_dot, delta],
    # input the commanded angle.
    tau = dp.steering_lag
    a = np.zeros((5, 5))
    a[:4, :4] = model.A
    a[:4, 4] = model.B
    a[4, 4] = -1.0 / tau
    b = np.zeros(5)
    b[4] = 1.0 / tau
    ad, bd = _zoh(a, b, h)
    # Rows of the step matrix as Python floats, for the product unrolled below: a generator
    # and a sum() per row cost more than the arithmetic.
    rows = [(tuple(row), b_i) for row, b_i in zip(ad.tolist(), bd.tolist(), strict=True)]

    steer_gain = vp.wheelbase + vp.understeer_gradient * v**2
    ld = dp.look_ahead(v)

    px = float(path.x[0]) if x0 is None else float(x0)
    py = float(path.y[0]) if y0 is None else float(y0)
    psi = math.atan2(float(path.y[1] - path.y[0]), float(path.x[1] - path.x[0]))
    state = [0.0, 0.0, 0.0, 0.0, 0.0]
    hint = 0

    out = np.empty((n, 8))  # x, y, psi, beta, r, phi, phi_dot, delta ; delta_cmd separate
    cmd = np.empty(n)
    for k in range(n):
        s_near, hint = path.project(px, py, hint)
        tx, ty = path.point(s_near + ld)
        dx, dy = tx - px, ty - py
        cpsi, spsi = math.cos(psi), math.sin(psi)
        lx = cpsi * dx + spsi * dy
        ly = -spsi * dx + cpsi * dy
        u = steer_gain * 2.0 * ly / (lx * lx + ly * ly)
        out[k] = (px, py, psi, state[0], state[1], state[2], state[3], state[4])
        cmd[k] = u
        if k == n - 1:
            break
        s0, s1, s2, s3, s4 = state
        # Summed left to right from 0.0: the bits of the sum() over the row it replaced.
        new = [
            0.0 + r0 * s0 + r1 * s1 + r2 * s2 + r3 * s3 + r4 * s4 + b_i * u
            for (r0, r1, r2, r3, r4), b_i in rows
        ]
        # Course angle psi + beta carries the centre of gravity; trapezoidal rule.
        psi_new = psi + 0.5 * h * (state[1] + new[1])
        chi = 0.5 * (psi + state[0] + psi_new + new[0])
        px += h * v * math.cos(chi)
        py += h * v * math.sin(chi)
        psi = psi_new
        state = new

    t = np.arange(n, dtype=np.float64) * np.float64(h)
    xs = out[:, 3:7]
    delta = out[:, 7].copy()
    a_y = model.lateral_acceleration(xs, delta)
    phi_ddot = model.roll_acceleration(xs, delta)
    phi = out[:, 5].copy()
    f_y = a_y + GRAVITY * np.sin(phi) - vp.h_head * phi_ddot
    return VehicleTrajectory(
        t=t,
        x=out[:, 0].copy(),
        y=out[:, 1].copy(),
        psi=out[:, 2].copy(),
        beta=out[:, 3].copy(),
        r=out[:, 4].copy(),
        delta=delta,
        delta_cmd=cmd,
        a_y=a_y,
        phi=phi,
        phi_dot=out[:, 6].copy(),
        phi_ddot=phi_ddot,
        f_y=f_y,
        speed=v,
        params=vp,
    )


def smoothstep(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quintic smoothstep ``10 u^3 - 15 u^4 + 6 u^5`` on ``u`` clipped to [0, 1].

    0 below 0, 1 above 1; first and second derivatives vanish at both ends, so a path
    built of it has continuous curvature.
    """
    u = np.clip(u, 0.0, 1.0)
    return np.asarray(u**3 * (10.0 - 15.0 * u + 6.0 * u * u))


def _zoh(
    a: NDArray[np.float64], b: NDArray[np.float64], h: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact zero-order-hold discretisation of ``x' = a x + b u`` at step ``h``."""
    k = len(b)
    m = np.zeros((k + 1, k + 1))
    m[:k, :k] = a * h
    m[:k, k] = b * h
    e = scipy.linalg.expm(m)
    return e[:k, :k], e[:k, k]
