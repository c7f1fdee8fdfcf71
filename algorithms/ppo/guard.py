"""A sway guard: the smallest change to the policy's action that can still stop in time.

The PPO policy commands the *change* of sway acceleration per step, bounded by
``da_max`` (the MDP's action scale). Its training ended an episode at the sway limit, so it
learnt to stay inside on the training manoeuvres; nothing makes it stay inside on an unseen
one. The guard checks, every step, whether the platform could still stop before the limit
if it braked at the full rate from the next step on, and if not, lowers the action to the
largest one that can. From a state that can stop (neutral can) it keeps the platform inside
for any sequence of policy actions: braking at the full rate is always allowed and keeps a
state that can stop one that can.

Braking at the full rate from ``(y, v, a)`` (after this step's command, moving towards
``+y``) means ``a_k = a - k D`` for the steps ``k = 1, 2, ...`` that follow, with the
platform's integrator (:func:`mcabench.platform.advance`)::

    v_n = v + dt (n a - D n (n + 1) / 2)
    y_n = y + dt (n v + dt (a n (n - 1) / 2 - D (n - 1) n (n + 1) / 6))
            + dt^2 / 2 (n a - D n (n + 1) / 2)

``y_n`` rises while the velocity is positive; its highest value is at the step where
``v_n`` turns negative, the larger root of the quadratic in ``n``. The ``-y`` side is the
mirror image. Only sway is guarded: the roll limit (pi/2 on the seed platform) is far from
anything a cueing policy commands, and optional velocity or acceleration bounds of a
workspace are not considered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mcabench.platform import advance

_BISECTIONS = 12
"""Halvings of the action interval when the guard acts: resolution ``2 D / 4096``."""


@dataclass(frozen=True)
class SwayGuard:
    """Keeps ``|y| <= y_limit`` under a jerk bound.

    Attributes
    ----------
    y_limit : float
        Sway the platform must stay within, m.
    da_max : float
        Largest change of the sway acceleration per step, m/s^2 (``MDPConfig.da_max``).
    dt : float
        Step, s.
    """

    y_limit: float
    da_max: float
    dt: float

    def __post_init__(self) -> None:
        for name in ("y_limit", "da_max", "dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"SwayGuard.{name} must be a positive finite number, got {value}")

    def peak(self, y: float, v: float, a: float) -> float:
        """Highest ``y`` (m) reached from ``(y, v, a)`` when braking at the full rate from
        the next step on (``y`` itself if the platform is not moving towards ``+y``)."""
        d, dt = self.da_max, self.dt
        b = a - 0.5 * d
        disc = b * b + 2.0 * d * v / dt
        if disc < 0.0:
            return y  # the velocity never turns positive: y only falls
        root = (b + math.sqrt(disc)) / d
        if root <= 0.0:
            return y
        # y_n - y_(n-1) = v_(n-1) dt + a_n dt^2 / 2 is positive up to n = floor(root) and
        # negative from floor(root) + 2 on: the highest y_n is one of these two.
        best = y
        n0 = math.floor(root)
        for n in (n0, n0 + 1):
            if n < 1:
                continue
            sum_v = n * v + dt * (a * n * (n - 1) / 2.0 - d * (n - 1) * n * (n + 1) / 6.0)
            sum_a = n * a - d * n * (n + 1) / 2.0
            best = max(best, y + dt * sum_v + 0.5 * dt * dt * sum_a)
        return best

    def safe(self, y: float, v: float, a: float) -> bool:
        """Whether braking from ``(y, v, a)`` keeps ``|y| <= y_limit`` on both sides."""
        return self.peak(y, v, a) <= self.y_limit and self.peak(-y, -v, -a) <= self.y_limit

    def _after(self, y: float, v: float, a: float, da: float) -> tuple[float, float, float]:
        """``(y, v, a)`` one step after commanding ``a + da`` (the platform's integrator)."""
        y1, v1, _ = advance(y, v, 0.0, a + da, 0.0, self.dt)
        return y1, v1, a + da

    def filter(self, y: float, v: float, a: float, da: float) -> float:
        """The change of sway acceleration (m/s^2) to command instead of ``da``.

        ``da`` itself when the state it leads to can still stop inside; otherwise the
        nearest value in ``[-da_max, da_max]`` that can, found by bisection (the peak rises
        with ``da``, so the safe values form an interval).
        """
        y1, v1, a1 = self._after(y, v, a, da)
        # Moving away from a side, the peak there is y1 itself: one comparison, no roots.
        if (self.peak(y1, v1, a1) if v1 > 0.0 or a1 > 0.0 else y1) > self.y_limit:
            return self._largest_safe(y, v, a, da)
        if (self.peak(-y1, -v1, -a1) if v1 < 0.0 or a1 < 0.0 else -y1) > self.y_limit:
            return -self._largest_safe(-y, -v, -a, -da)  # the mirror image
        return da

    def _largest_safe(self, y: float, v: float, a: float, da: float) -> float:
        """The largest change up to ``da`` whose state can still stop below ``+y_limit``
        (``-da_max``, braking at the full rate, when none can)."""
        lo, hi = -self.da_max, min(da, self.da_max)
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if self.peak(*self._after(y, v, a, mid)) > self.y_limit:
                hi = mid
            else:
                lo = mid
        return lo
