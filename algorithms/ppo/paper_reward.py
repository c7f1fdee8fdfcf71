"""The seed paper's reward R_t (Scheidel et al., IEEE TVT 2024) and the board metric of it.

:class:`PaperReward` holds the reward as printed; its weights are the defaults of the MDP
(:class:`~.config.MDPConfig`), which trains on the same terms (:func:`~.mdp.reward_terms`).
:func:`paper_reward_metric` is the metric ``paper_reward`` that this package registers
(``BUILTIN_METRICS`` of :mod:`mcabench.algorithms`): every board row, PPO's and the others',
compared on the RL agent's own objective (docs/metrics.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mcabench.constants import ROLL_RATE_THRESHOLD, SF_THRESHOLD
from mcabench.trajectory import Trajectory
from mcabench.vestibular import VestibularModel
from mcabench.workspace import PlatformWorkspace

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PaperReward:
    """The seed paper's reward R_t (Scheidel et al., IEEE TVT 2024), as printed.

    ``R_t = 1 - r_f - r_w - r_F - r_x - r_ws,x - r_ws,phi`` with ``r_f = w_f |f_m - f_v|``,
    ``r_w = w_omega |w_m - w_v|`` only where that exceeds ``omega_tolerance``, ``r_F =
    w_direction`` where the two forces disagree in direction (each force counts as zero
    within ``direction_tolerance``), ``r_x = w_y |y|`` and ``w_ws`` each where ``|y| >=
    y_max`` or ``|phi| >= phi_max``.

    Attributes
    ----------
    w_f : float
        Per m/s^2 of specific-force error (0.33).
    w_omega : float
        Per rad/s of roll-rate error beyond the tolerance (18.91).
    omega_tolerance : float
        Penalty-free roll-rate error, rad/s (the 3 deg/s threshold).
    w_direction : float
        Penalty of a disagreeing direction (0.67).
    direction_tolerance : float
        |f| below which a force counts as zero, m/s^2. The paper says "within a tolerance"
        without a number; the 0.17 m/s^2 perception threshold is used, as in the false-cue
        metric.
    w_y : float
        Per m of sway (0.1).
    w_ws : float
        Penalty of a step at the sway or roll limit (10,000 each).
    y_max, phi_max : float
        The seed platform's limits, m and rad (1.2, pi/2).

    Examples
    --------
    >>> zero = np.zeros(1)
    >>> float(PAPER_REWARD.per_step(zero, zero, zero, zero, np.array([0.5]), zero)[0])
    0.95
    """

    w_f: float = 0.33
    w_omega: float = 18.91
    omega_tolerance: float = ROLL_RATE_THRESHOLD
    w_direction: float = 0.67
    direction_tolerance: float = SF_THRESHOLD
    w_y: float = 0.1
    w_ws: float = 10_000.0
    y_max: float = 1.2
    phi_max: float = math.pi / 2

    def per_step(
        self,
        f_m: FloatArray,
        omega_m: FloatArray,
        f_v: FloatArray,
        omega_v: FloatArray,
        y: FloatArray,
        phi: FloatArray,
    ) -> FloatArray:
        """R_t of every step, shape (n,).

        Parameters
        ----------
        f_m, omega_m : ndarray, shape (n,)
            Simulator specific force of the step (m/s^2, ``a + g sin(phi)`` after it) and
            roll rate (rad/s).
        f_v, omega_v : ndarray, shape (n,)
            Vehicle reference of the step, m/s^2 and rad/s.
        y, phi : ndarray, shape (n,)
            Sway (m) and roll (rad) after the step.
        """
        e_w = np.abs(omega_m - omega_v)
        tol = self.direction_tolerance
        dir_m = np.where(np.abs(f_m) > tol, np.sign(f_m), 0.0)
        dir_v = np.where(np.abs(f_v) > tol, np.sign(f_v), 0.0)
        r = (
            self.w_f * np.abs(f_m - f_v)
            + np.where(e_w > self.omega_tolerance, self.w_omega * e_w, 0.0)
            + np.where(dir_m != dir_v, self.w_direction, 0.0)
            + self.w_y * np.abs(y)
            + np.where(np.abs(y) >= self.y_max, self.w_ws, 0.0)
            + np.where(np.abs(phi) >= self.phi_max, self.w_ws, 0.0)
        )
        return np.asarray(1.0 - r, dtype=np.float64)


PAPER_REWARD = PaperReward()
"""The reward with the paper's weights."""


def paper_reward(traj: Trajectory, reward: PaperReward = PAPER_REWARD) -> float:
    """The seed MDP's reward summed over the run, from the raw signals of ``traj``; on a run
    of several pairs, summed over the pairs, each in its cueing frame.

    Step ``k`` compares ``f_m[k] = a_k + g sin(phi_{k+1})`` and ``omega_k`` with the
    reference ``f_v[k]``, ``omega_v[k]`` it was commanded for (the MDP's own timing). The
    board does not stop a run at a limit as the MDP's episode does: every step at a limit
    costs the penalty.
    """
    total = 0.0
    for pair, track in traj.tracks.items():
        f_m, omega_m = traj.head(pair)
        p = track.platform
        total += float(np.sum(reward.per_step(f_m, omega_m, track.f_v, track.omega_v, p.y, p.phi)))
    return total


def paper_reward_metric(
    traj: Trajectory, vestibular: VestibularModel, workspace: PlatformWorkspace
) -> float:
    """The metric ``paper_reward``: :func:`paper_reward` with the paper's weights (the
    reward uses neither the vestibular model nor the board's workspace: its limits are the
    paper's platform's)."""
    return paper_reward(traj)
