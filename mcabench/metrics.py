"""Scoring: the same metrics for every row, computed from a whole run.

Names and units (docs/metrics.md explains each):

=============================  ==========================================================
sensed_f_rmse                  RMS of sensed simulator minus sensed vehicle f_y, m/s^2
sensed_omega_rmse_deg_s        the same for roll rate, deg/s
sensed_f_pearson               Pearson r of the two sensed f_y signals (null if constant)
sensed_omega_pearson           Pearson r of the two sensed roll rates (null if constant)
raw_f_rmse, raw_omega_rmse_deg_s, raw_f_pearson, raw_omega_pearson
                               the same on the signals before the vestibular model
tuning_cost                    1.0 * MSE(sensed f) + 20.0 * MSE(sensed omega in rad/s), the
                               seed paper's optimisation cost J (the board's primary score)
false_cue_fraction             share of steps where the sensed simulator force is
                               perceptible (> 0.17 m/s^2) and does not point the way the
                               sensed vehicle force does (opposite, or vehicle imperceptible)
over_threshold_fraction        share of steps where |sensed f error| > 0.17 m/s^2 or
                               |sensed roll-rate error| > 3 deg/s
max_abs_y, max_abs_v, max_abs_a, max_abs_phi_deg, max_abs_omega_deg_s
                               peak platform motion (m, m/s, m/s^2, deg, deg/s)
workspace_violations           steps whose state is outside the workspace
step_latency_us                {"p50", "p99", "max"} of step() wall time after warm-up, us; on
                               a board: from sending the input to receiving the command,
                               timed by the trusted side (the channel's cost included)
step_cpu_us                    the same for the algorithm thread's CPU time in step() (the
                               kernel's count on a board): a wall p99 far above it means the
                               machine preempted the run, not a slow step
deadline_misses                timed steps whose step() took longer than dt
step_self_reported_us          the same percentiles as the algorithm's process timed them
                               itself: secondary, the algorithm could report anything
sensed_f_gain                  RMS of the sensed simulator f_y over RMS of the sensed
                               vehicle f_y: 1 for a pass-through, 0 for no motion (null if
                               the vehicle's sensed force is zero)
sensed_f_excess_rmse           RMS of max(|sensed f error| - 0.17 m/s^2, 0), m/s^2: only
                               the part of the error beyond the perception threshold
sensed_omega_excess_rmse_deg_s the same for roll rate beyond 3 deg/s, deg/s
paper_reward                   the seed MDP's reward (Scheidel et al. 2024) summed over the run,
                               from the raw signals of the trajectory (:func:`paper_reward`)
omega_cue_perceptible          share of steps where the vehicle's sensed roll rate is above
                               3 deg/s (0: the rotational metrics score imperceptible motion)
tilt_rate_over_limit_fraction  share of steps where the platform's roll rate beyond the
                               vehicle's, |omega - omega_v|, is above 3 deg/s
=============================  ==========================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mcabench.constants import ROLL_RATE_THRESHOLD, SF_THRESHOLD
from mcabench.platform import breach_mask
from mcabench.trajectory import Trajectory
from mcabench.types import Workspace
from mcabench.vestibular import VestibularModel

FloatArray = NDArray[np.float64]

W_F = 1.0
"""Weight of the sensed specific-force MSE in the tuning cost (seed paper)."""
W_OMEGA = 20.0
"""Weight of the sensed roll-rate MSE (rad/s) in the tuning cost (seed paper)."""

METRIC_NAMES: tuple[str, ...] = (
    "tuning_cost",
    "sensed_f_rmse",
    "sensed_omega_rmse_deg_s",
    "sensed_f_pearson",
    "sensed_omega_pearson",
    "raw_f_rmse",
    "raw_omega_rmse_deg_s",
    "raw_f_pearson",
    "raw_omega_pearson",
    "false_cue_fraction",
    "over_threshold_fraction",
    "max_abs_y",
    "max_abs_v",
    "max_abs_a",
    "max_abs_phi_deg",
    "max_abs_omega_deg_s",
    "workspace_violations",
    "step_latency_us",
    "step_cpu_us",
    "deadline_misses",
    "sensed_f_gain",
    "sensed_f_excess_rmse",
    "sensed_omega_excess_rmse_deg_s",
    "paper_reward",
    "omega_cue_perceptible",
    "tilt_rate_over_limit_fraction",
    "step_self_reported_us",
)

TIMING_METRICS: tuple[str, ...] = (
    "step_latency_us",
    "step_cpu_us",
    "step_self_reported_us",
    "deadline_misses",
)
"""The metrics that time the run rather than score it: they differ between two runs of the
same row, every other metric is the same to the last bit."""

TILT_RATE_TOLERANCE = 1e-9
"""Relative slack of the tilt-rate test: a limiter that holds |omega - omega_v| at exactly
3 deg/s must not count as over the limit by a rounding error."""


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


@dataclass(frozen=True)
class SensedSignals:
    """Vestibular outputs of a run, shape (n,): vehicle (``_v``) and simulator (``_m``)."""

    f_v: FloatArray
    omega_v: FloatArray
    f_m: FloatArray
    omega_m: FloatArray

    @property
    def f_error(self) -> FloatArray:
        """Sensed simulator minus sensed vehicle specific force, m/s^2."""
        return self.f_m - self.f_v

    @property
    def omega_error(self) -> FloatArray:
        """Sensed simulator minus sensed vehicle roll rate, rad/s."""
        return self.omega_m - self.omega_v


def sense(traj: Trajectory, vestibular: VestibularModel) -> SensedSignals:
    """Pass reference and simulator motion of ``traj`` through the same vestibular model."""
    if abs(vestibular.dt - traj.dt) > 1e-12:
        raise ValueError(
            f"vestibular model is discretised at dt={vestibular.dt}, run has {traj.dt}"
        )
    f_v, omega_v = vestibular.sense(traj.f_v, traj.omega_v)
    f_m, omega_m = vestibular.sense(traj.f_m, traj.omega_m)
    return SensedSignals(f_v=f_v, omega_v=omega_v, f_m=f_m, omega_m=omega_m)


def rms(x: FloatArray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


def _spread(x: FloatArray) -> tuple[FloatArray, float]:
    """Centred signal and its norm; the norm is 0.0 for a signal constant up to rounding."""
    xc = x - x.mean()
    norm = float(np.sqrt(np.dot(xc, xc)))
    # Relative to the signal's own size: a constant's centred values are rounding noise.
    scale = max(1.0, float(np.abs(x).max())) * np.sqrt(len(x))
    return xc, (norm if norm > 1e-12 * scale else 0.0)


def pearson(x: FloatArray, y: FloatArray) -> float | None:
    """Pearson correlation, or ``None`` when either signal is constant (r is undefined)."""
    xc, sx = _spread(x)
    yc, sy = _spread(y)
    if sx == 0.0 or sy == 0.0:
        return None
    return float(np.clip(np.dot(xc, yc) / (sx * sy), -1.0, 1.0))


def _gain(x: FloatArray, reference: FloatArray) -> float | None:
    """``rms(x) / rms(reference)``, or ``None`` when the reference is zero."""
    r = rms(reference)
    return rms(x) / r if r > 0.0 else None


def tuning_cost(sensed: SensedSignals) -> float:
    """The seed paper's cost J = 1.0 * MSE(sensed f) + 20.0 * MSE(sensed omega, rad/s)."""
    return W_F * float(np.mean(sensed.f_error**2)) + W_OMEGA * float(np.mean(sensed.omega_error**2))


def false_cue_mask(
    f_m: FloatArray, f_v: FloatArray, threshold: float = SF_THRESHOLD
) -> NDArray[np.bool_]:
    """True where the simulator cue is perceptible and not in the vehicle cue's direction."""
    dir_m = np.where(np.abs(f_m) > threshold, np.sign(f_m), 0.0)
    dir_v = np.where(np.abs(f_v) > threshold, np.sign(f_v), 0.0)
    return (dir_m != 0.0) & (dir_m != dir_v)


def excess_rms(error: FloatArray, threshold: float) -> float:
    """RMS of the part of ``|error|`` beyond ``threshold``: ``rms(max(|e| - thr, 0))``."""
    return rms(np.maximum(np.abs(error) - threshold, 0.0))


def paper_reward(traj: Trajectory, reward: PaperReward = PAPER_REWARD) -> float:
    """The seed MDP's reward summed over the run, from the raw signals of ``traj``.

    Step ``k`` compares ``f_m[k] = a_k + g sin(phi_{k+1})`` and ``omega_k`` with the
    reference ``f_v[k]``, ``omega_v[k]`` it was commanded for (the MDP's own timing). The
    board does not stop a run at a limit as the MDP's episode does: every step at a limit
    costs the penalty.
    """
    p = traj.platform
    r = reward.per_step(traj.f_m, p.omega, traj.f_v, traj.omega_v, p.y, p.phi)
    return float(np.sum(r))


def tilt_rate_over_limit(traj: Trajectory, limit: float = ROLL_RATE_THRESHOLD) -> NDArray[np.bool_]:
    """True where the platform's roll rate beyond the vehicle's, |omega - omega_v|, exceeds
    ``limit`` (rad/s; relative slack :data:`TILT_RATE_TOLERANCE`)."""
    tilt_rate = np.abs(traj.platform.omega - traj.omega_v)
    return np.asarray(tilt_rate > limit * (1.0 + TILT_RATE_TOLERANCE))


def _percentiles_us(ns: NDArray[np.int64] | None) -> dict[str, float | None]:
    if ns is None or len(ns) == 0:
        return {"p50": None, "p99": None, "max": None}
    us = ns.astype(np.float64) / 1e3
    return {
        "p50": round(float(np.percentile(us, 50)), 3),
        "p99": round(float(np.percentile(us, 99)), 3),
        "max": round(float(us.max()), 3),
    }


def latency_stats(traj: Trajectory) -> tuple[dict[str, float | None], int]:
    """``({"p50", "p99", "max"} in us, deadline misses)`` of wall time over the timed steps."""
    timed = traj.latency_ns[traj.warmup_steps :]
    return _percentiles_us(timed), int(np.count_nonzero(timed > traj.dt * 1e9))


def compute_metrics(
    traj: Trajectory, vestibular: VestibularModel, workspace: Workspace
) -> dict[str, Any]:
    """Every metric of :data:`METRIC_NAMES` for one run (JSON-serialisable values)."""
    s = sense(traj, vestibular)
    p = traj.platform
    latency, misses = latency_stats(traj)
    over = (np.abs(s.f_error) > SF_THRESHOLD) | (np.abs(s.omega_error) > ROLL_RATE_THRESHOLD)
    out: dict[str, Any] = {
        "tuning_cost": tuning_cost(s),
        "sensed_f_rmse": rms(s.f_error),
        "sensed_omega_rmse_deg_s": float(np.rad2deg(rms(s.omega_error))),
        "sensed_f_pearson": pearson(s.f_m, s.f_v),
        "sensed_omega_pearson": pearson(s.omega_m, s.omega_v),
        "raw_f_rmse": rms(traj.f_m - traj.f_v),
        "raw_omega_rmse_deg_s": float(np.rad2deg(rms(traj.omega_m - traj.omega_v))),
        "raw_f_pearson": pearson(traj.f_m, traj.f_v),
        "raw_omega_pearson": pearson(traj.omega_m, traj.omega_v),
        "false_cue_fraction": float(np.mean(false_cue_mask(s.f_m, s.f_v))),
        "over_threshold_fraction": float(np.mean(over)),
        "max_abs_y": float(np.max(np.abs(p.y))),
        "max_abs_v": float(np.max(np.abs(p.v))),
        "max_abs_a": float(np.max(np.abs(p.a))),
        "max_abs_phi_deg": float(np.rad2deg(np.max(np.abs(p.phi)))),
        "max_abs_omega_deg_s": float(np.rad2deg(np.max(np.abs(p.omega)))),
        "workspace_violations": int(np.count_nonzero(breach_mask(p, workspace))),
        "step_latency_us": latency,
        "step_cpu_us": _percentiles_us(
            None if traj.cpu_ns is None else traj.cpu_ns[traj.warmup_steps :]
        ),
        "deadline_misses": misses,
        "sensed_f_gain": _gain(s.f_m, s.f_v),
        "sensed_f_excess_rmse": excess_rms(s.f_error, SF_THRESHOLD),
        "sensed_omega_excess_rmse_deg_s": float(
            np.rad2deg(excess_rms(s.omega_error, ROLL_RATE_THRESHOLD))
        ),
        "paper_reward": paper_reward(traj),
        "omega_cue_perceptible": float(np.mean(np.abs(s.omega_v) > ROLL_RATE_THRESHOLD)),
        "tilt_rate_over_limit_fraction": float(np.mean(tilt_rate_over_limit(traj))),
        "step_self_reported_us": _percentiles_us(
            None if traj.self_ns is None else traj.self_ns[traj.warmup_steps :]
        ),
    }
    assert tuple(out) == METRIC_NAMES
    return out
