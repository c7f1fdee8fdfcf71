"""Tuning the optimised washout: the vectorised cost, SHGO + SLSQP, the ``tune`` step.

The search of the seed paper (REFERENCE.md §3) over seven parameters of the classical washout
(:data:`PARAMETERS`; the rest are :data:`FIXED`)::

    minimise   J(p) = 1.0 * MSE(sensed f) + 20.0 * MSE(sensed omega, rad/s)
    subject to |y(p)| < y_max (and every other bound of the workspace) over the whole run

by ``scipy.optimize.shgo`` with Sobol sampling and SLSQP local refinement. The tilt rate is
limited to 0.0524 rad/s (3 deg/s) by the washout's own rate limiter, a fixed setting. Each
cost evaluation is vectorised over the run: the washout's
:func:`~mcabench.algorithms.washout.commands` (``lfilter`` on its bilinear filters), the
platform's :func:`~mcabench.platform.integrate` and :meth:`VestibularModel.sense`, scored by
:func:`mcabench.metrics.tuning_cost`. Nothing here is a second washout, platform or
vestibular model.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform as _platform
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import scipy.optimize
import scipy.signal
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from mcabench.algorithms.washout.classical import WashoutConfig, commands, design_filters
from mcabench.algorithms.washout.optimised import (
    SCHEMA,
    TRAIN_SCENARIO,
    TRAIN_SEEDS,
    TUNED_DIR,
    TunedOn,
    tuned_file_name,
    workspace_json,
)
from mcabench.config import parse_seed_list
from mcabench.metrics import SensedSignals, tuning_cost
from mcabench.platform import PlatformTrajectory, integrate
from mcabench.results import atomic_write_text
from mcabench.trajectory import Trajectory
from mcabench.types import Scenario, Workspace
from mcabench.constants import DEFAULT_DT, GRAVITY
from mcabench.vestibular import DEFAULT_PRESET, PRESETS, VestibularModel
from mcabench.constants import ROLL_RATE_THRESHOLD

FloatArray = NDArray[np.float64]

FD_STEP = 1e-4
"""Finite-difference step of the gradients SLSQP is given, in units of the search cube."""

SHARPNESS = 200.0
"""Sharpness beta of the smooth peak used for the workspace constraint, 1 / (share of limit).

The smooth peak ``logsumexp(beta * [x, -x] / x_max) / beta`` is never below the true peak
``max |x| / x_max`` and exceeds it by ``ln(k) / beta``, k being the number of samples near the
peak: about 0.013 (1.6 cm of 1.2 m) on the 12 ms DLC. The smooth constraint is therefore a
slightly conservative, differentiable form of the true one."""


@dataclass(frozen=True)
class TunedParameter:
    """One tuned parameter of :class:`WashoutConfig` and its search range.

    Attributes
    ----------
    name : str
        Field of :class:`WashoutConfig`.
    lower, upper : float
        Bounds of the search, in ``unit``.
    log : bool
        Whether the search is uniform in ``log(value)`` (frequencies span decades) rather
        than in ``value``.
    unit : str
        Unit of the value.
    meaning : str
        What it does, for people.
    """

    name: str
    lower: float
    upper: float
    log: bool
    unit: str
    meaning: str

    def value(self, u: float) -> float:
        """The parameter at position ``u`` in [0, 1] of its range."""
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            v = self.lower * (self.upper / self.lower) ** u
        else:
            v = self.lower + u * (self.upper - self.lower)
        return min(self.upper, max(self.lower, v))

    def position(self, value: float) -> float:
        """Inverse of :meth:`value`: where ``value`` lies in [0, 1] of the range."""
        if self.log:
            return math.log(value / self.lower) / math.log(self.upper / self.lower)
        return (value - self.lower) / (self.upper - self.lower)


PARAMETERS: tuple[TunedParameter, ...] = (
    TunedParameter("k_hp", 0.0, 1.0, False, "-", "scale of f_y into the translational channel"),
    TunedParameter(
        "hp_wn", 0.2, 5.0, True, "rad/s", "natural frequency of the 2nd-order high-pass"
    ),
    TunedParameter("hp_zeta", 0.5, 2.0, False, "-", "damping ratio of the 2nd-order high-pass"),
    TunedParameter("hp_wb", 0.01, 2.0, True, "rad/s", "break frequency of the 3rd-order term"),
    TunedParameter("k_tilt", 0.0, 1.0, False, "-", "scale of f_y into tilt coordination"),
    TunedParameter("lp_wn", 0.5, 20.0, True, "rad/s", "natural frequency of the tilt low-pass"),
    TunedParameter("roll_wr", 0.01, 5.0, True, "rad/s", "break frequency of the roll high-pass"),
)
"""The tuned parameters p, in the order of the search vector."""

FIXED: dict[str, float | None] = {
    # Critically damped, as usual (REFERENCE.md §4); the tilt is rate limited anyway, and a
    # 9-parameter search found J insensitive to it (it ended at either bound).
    "lp_zeta": 1.0,
    # The vehicle's roll rate unscaled: the 9-parameter search put it at its upper bound 1.0.
    "k_roll": 1.0,
    # The roll perception threshold, 3 deg/s: the tilt-rate limit of the paper's problem.
    "tilt_rate_max": ROLL_RATE_THRESHOLD,
    "f_limit": None,
}
"""The washout settings that are not tuned. Seven tuned parameters, not all nine of the
structure, because SHGO triangulates its samples (Delaunay) and that cost grows steeply with
the dimension: 128 Sobol points take 3 s to triangulate in 7-D and 77 s in 9-D."""

WORKSPACE_FIELDS: tuple[tuple[str, str], ...] = (
    ("y", "y_max"),
    ("phi", "phi_max"),
    ("v", "v_max"),
    ("a", "a_max"),
    ("omega", "omega_max"),
)
"""Platform signal and the :class:`Workspace` bound that limits its magnitude."""


def washout_config(u: ArrayLike) -> WashoutConfig:
    """The :class:`WashoutConfig` at the search vector ``u`` (shape (7,), each in [0, 1])."""
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (len(PARAMETERS),):
        raise ValueError(f"search vector must have shape ({len(PARAMETERS)},), got {u.shape}")
    values: dict[str, Any] = {p.name: p.value(x) for p, x in zip(PARAMETERS, u, strict=True)}
    return WashoutConfig(**values, **FIXED)


def search_vector(config: WashoutConfig) -> FloatArray:
    """Position of ``config``'s tuned parameters in the search cube (inverse of
    :func:`washout_config`)."""
    return np.array([p.position(float(getattr(config, p.name))) for p in PARAMETERS])


# -- the vectorised evaluation ----------------------------------------------------------


def vectorised_trajectory(
    config: WashoutConfig,
    f_v: ArrayLike,
    omega_v: ArrayLike,
    dt: float,
    g: float = GRAVITY,
) -> PlatformTrajectory:
    """Platform motion of the washout ``config`` over a whole run, without the step loop.

    Parameters
    ----------
    config : WashoutConfig
        Washout parameters.
    f_v, omega_v : array_like, shape (n,)
        Vehicle specific force (m/s^2) and roll rate (rad/s).
    dt : float
        Step length, s.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    PlatformTrajectory
        The state after each step, as the runner would record it stepping
        :class:`ClassicalWashout` (tests: equal to 1e-9).
    """
    a, omega = commands(config, f_v, omega_v, dt, g)
    return integrate(a, omega, dt)


def tilt_rate(
    config: WashoutConfig, f_v: ArrayLike, omega_v: ArrayLike, dt: float, g: float = GRAVITY
) -> FloatArray:
    """Tilt-coordination part of the commanded roll rate, rad/s, shape (n,).

    The command is ``omega = roll high-pass + tilt rate``; the tilt rate is what the washout's
    rate limiter bounds by ``config.tilt_rate_max``.
    """
    _, omega = commands(config, f_v, omega_v, dt, g)
    roll = scipy.signal.lfilter(
        *design_filters(config, dt).roll, config.k_roll * np.asarray(omega_v, dtype=np.float64)
    )
    return np.asarray(omega - roll)


WORST_CASE_MAX_STEPS = 500_000
"""Longest impulse response :func:`worst_case_sway` sums (6,000 s at 12 ms)."""

WORST_CASE = "y_worst_case"
"""Name of the worst-case sway constraint in :class:`Evaluation` (share of ``y_max``)."""


def worst_case_sway(config: WashoutConfig, dt: float, f_bound: float) -> float:
    """The largest |y| that any input with ``|f_v| <= f_bound`` can drive the washout to, m.

    The translational channel is linear from ``f_v`` to the sway position ``y`` (scale
    ``k_hp``, the high-pass, the platform's double integration; tilt coordination adds to
    the specific force, never to ``y``), so with ``h`` its impulse response the peak over
    all inputs bounded by ``F`` is ``F * k_hp * sum |h|``, reached by the bang-bang input
    ``F * sign(h)`` run backwards. ``h`` is summed until it has decayed by 1e-15 (the
    high-pass's slowest pole; at most :data:`WORST_CASE_MAX_STEPS` steps). An ``f_limit``
    caps the scaled input, and the bound with it.

    Parameters
    ----------
    config : WashoutConfig
        Washout parameters.
    dt : float
        Step length, s.
    f_bound : float
        Largest |f_v| of the inputs considered, m/s^2.
    """
    gain = config.k_hp * f_bound
    if config.f_limit is not None:
        gain = min(gain, config.f_limit)
    if gain == 0.0:
        return 0.0
    b, a = design_filters(config, dt).hp
    radius = float(np.max(np.abs(np.roots(a))))
    n = WORST_CASE_MAX_STEPS
    if radius < 1.0:
        n = min(n, math.ceil(math.log(1e-15) / math.log(radius)) + 10)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    y = integrate(scipy.signal.lfilter(b, a, impulse), np.zeros(n), dt).y
    return gain * float(np.sum(np.abs(y)))


@dataclass(frozen=True)
class Evaluation:
    """The cost and workspace use of one parameter set over the tuning runs.

    Attributes
    ----------
    cost : float
        J, averaged over the runs.
    peak : dict of str to float
        ``max |x| / x_max`` over all runs for each bounded signal x (``"y"``, ``"phi"``, and
        ``"v"``, ``"a"``, ``"omega"`` where the workspace bounds them), and with a worst-case
        bound (:class:`TuningProblem` ``f_bound``) :data:`WORST_CASE`, the largest |y| any
        input within the bound could cause, over ``y_max``; below 1 is inside.
    smooth_peak : dict of str to float
        The smooth (log-sum-exp) upper bound of ``peak`` that SLSQP is given.
    """

    cost: float
    peak: dict[str, float]
    smooth_peak: dict[str, float]

    @property
    def feasible(self) -> bool:
        """Whether every bounded signal stays strictly inside its limit."""
        return all(v < 1.0 for v in self.peak.values())

    @property
    def admissible(self) -> bool:
        """Whether it meets the constraint as the optimiser sees it: the smooth peak within
        the limit (to SLSQP's tolerance, 1e-6) and the true peak strictly inside."""
        return self.feasible and all(v <= 1.0 + 1e-6 for v in self.smooth_peak.values())


class TuningProblem:
    """J(p) and the workspace constraint over one or more runs, vectorised and cached.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The runs to tune on, all at the vestibular model's dt. With several (a training
        set), J is the mean of the runs' costs (each run starts from rest) and the
        constraint holds over all of them.
    vestibular : VestibularModel
        The model the board scores with.
    workspace : Workspace
        Platform limits.
    g : float
        Gravity, m/s^2.
    sharpness : float
        beta of the smooth peak (:data:`SHARPNESS`).
    f_bound : float, optional
        With a bound F (m/s^2), the sway limit must also hold for every input with
        ``|f_v| <= F``, not only for the runs: a guarantee (:func:`worst_case_sway`) in
        place of a sample. ``None`` (default): the runs only, the seed paper's constraint.
    """

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        *,
        vestibular: VestibularModel,
        workspace: Workspace,
        g: float = GRAVITY,
        sharpness: float = SHARPNESS,
        f_bound: float | None = None,
    ) -> None:
        if not scenarios:
            raise ValueError("tuning needs at least one scenario")
        for sc in scenarios:
            if abs(sc.dt - vestibular.dt) > 1e-12:
                raise ValueError(
                    f"scenario {sc.name!r} has dt={sc.dt}, the vestibular model {vestibular.dt}"
                )
        self.scenarios = tuple(scenarios)
        self.vestibular = vestibular
        self.workspace = workspace
        self.g = float(g)
        self.dt = vestibular.dt
        self.sharpness = float(sharpness)
        # The vehicle's sensed signals do not depend on p: sense them once.
        self._sensed_v = [vestibular.sense(sc.f_v, sc.omega_v) for sc in self.scenarios]
        self.limits: dict[str, float] = {
            signal: float(limit)
            for signal, bound in WORKSPACE_FIELDS
            if (limit := getattr(workspace, bound)) is not None
        }
        if f_bound is not None and not (math.isfinite(f_bound) and f_bound > 0):
            raise ValueError(f"f_bound must be a positive number of m/s^2, got {f_bound!r}")
        self.f_bound = f_bound
        self.constraint_names = [*self.limits, *([WORST_CASE] if f_bound is not None else [])]
        self._cache: dict[bytes, Evaluation] = {}
        self.n_simulations = 0
        self.best: tuple[float, FloatArray] | None = None
        """Lowest J of an admissible search vector evaluated so far, and the vector."""
        self.on_evaluation: Callable[[int, float | None], None] | None = None

    def trajectories(self, config: WashoutConfig) -> list[Trajectory]:
        """The runs under ``config``, as :class:`Trajectory` objects (no step timing)."""
        out = []
        for sc in self.scenarios:
            motion = vectorised_trajectory(config, sc.f_v, sc.omega_v, self.dt, self.g)
            out.append(
                Trajectory(
                    dt=self.dt,
                    f_v=np.asarray(sc.f_v),
                    omega_v=np.asarray(sc.omega_v),
                    platform=motion,
                    latency_ns=np.zeros(sc.n_steps, dtype=np.int64),
                    g=self.g,
                )
            )
        return out

    def evaluate_config(self, config: WashoutConfig) -> Evaluation:
        """J and the peak workspace use of ``config`` (not cached)."""
        self.n_simulations += 1
        costs = []
        signals: dict[str, list[FloatArray]] = {name: [] for name in self.limits}
        for traj, (f_vs, w_vs) in zip(self.trajectories(config), self._sensed_v, strict=True):
            f_ms, w_ms = self.vestibular.sense(traj.f_m, traj.omega_m)
            costs.append(tuning_cost(SensedSignals(f_v=f_vs, omega_v=w_vs, f_m=f_ms, omega_m=w_ms)))
            for name in self.limits:
                signals[name].append(getattr(traj.platform, name))
        peak, smooth = {}, {}
        b = self.sharpness
        for name, limit in self.limits.items():
            x = np.concatenate(signals[name]) / limit
            peak[name] = float(np.max(np.abs(x)))
            smooth[name] = float(logsumexp(np.concatenate((b * x, -b * x))) / b)
        if self.f_bound is not None:
            bound = worst_case_sway(config, self.dt, self.f_bound) / self.workspace.y_max
            peak[WORST_CASE] = smooth[WORST_CASE] = bound  # already smooth in p
        return Evaluation(cost=float(np.mean(costs)), peak=peak, smooth_peak=smooth)

    def evaluate(self, u: ArrayLike) -> Evaluation:
        """:meth:`evaluate_config` at the search vector ``u``, cached.

        SLSQP asks for the cost and each constraint at the same points (its finite
        differences too), so one simulation serves all of them.
        """
        u = np.asarray(u, dtype=np.float64)
        key = u.tobytes()
        ev = self._cache.get(key)
        if ev is None:
            ev = self.evaluate_config(washout_config(u))
            if len(self._cache) >= 256:
                self._cache.pop(next(iter(self._cache)))  # oldest first
            self._cache[key] = ev
            if ev.admissible and (self.best is None or ev.cost < self.best[0]):
                self.best = (ev.cost, np.clip(u, 0.0, 1.0))
            if self.on_evaluation is not None:
                self.on_evaluation(self.n_simulations, None if self.best is None else self.best[0])
        return ev

    def cost(self, u: ArrayLike) -> float:
        """J at ``u`` (the objective)."""
        return self.evaluate(u).cost

    def constraints(self, step: float = FD_STEP) -> list[dict[str, Any]]:
        """One inequality constraint per bounded signal, scipy's form, with its gradient.

        The constraint is ``-log(smooth peak) >= 0``: the logarithm makes it nearly linear
        in ``log k_hp`` and the log-scaled frequencies, so SLSQP's linearisation holds.
        """

        def margin(name: str) -> Callable[[FloatArray], float]:
            # (a zero bound, k_hp = 0, is as far inside as it gets)
            return lambda u: -math.log(max(self.evaluate(u).smooth_peak[name], 1e-12))

        out = []
        for name in self.constraint_names:
            fun = margin(name)
            out.append({"type": "ineq", "fun": fun, "jac": self.gradient(fun, step)})
        return out

    @staticmethod
    def gradient(
        fun: Callable[[FloatArray], float], step: float = FD_STEP
    ) -> Callable[[ArrayLike], FloatArray]:
        """Forward-difference gradient of ``fun`` on the search cube, with step ``step``.

        Why not scipy's default (steps of ~1.5e-8): the tilt rate limiter makes J piecewise
        smooth, with a kink wherever a sample enters or leaves the limit, and at that scale
        the gradient sees kinks rather than the trend; on a 100 s lane change SLSQP then
        wanders outside the workspace until its iteration limit. A step of 1e-4 of the range
        averages the kinks out. The cost and every constraint are differenced at the same
        points, so the cache shares their simulations.
        """

        def grad(u: ArrayLike) -> FloatArray:
            u = np.asarray(u, dtype=np.float64)
            f0 = fun(u)
            out = np.empty(len(u))
            for i in range(len(u)):
                h = step if u[i] + step <= 1.0 else -step  # stay in the cube at the top
                e = u.copy()
                e[i] += h
                out[i] = (fun(e) - f0) / h
            return out

        return grad


# -- SHGO + SLSQP -------------------------------------------------------------------------


@dataclass(frozen=True)
class TuneSettings:
    """Settings of the search.

    Attributes
    ----------
    n : int
        Sobol points per SHGO iteration (rounded up to a power of 2 by SHGO).
    iters : int
        SHGO iterations; each adds ``n`` points and refines the new candidate minima with
        SLSQP. One iteration can stop in a poor local optimum; three are the default.
    ftol : float
        SLSQP's tolerance on J / J(no motion).
    """

    n: int = 64
    iters: int = 3
    ftol: float = 1e-9

    def __post_init__(self) -> None:
        if self.n < 2 or self.iters < 1:
            raise ValueError(f"need n >= 2 and iters >= 1, got n={self.n}, iters={self.iters}")
        if not self.ftol > 0:
            raise ValueError(f"ftol must be positive, got {self.ftol}")


@dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    config : WashoutConfig
        The tuned washout.
    evaluation : Evaluation
        Its cost and workspace use on the tuning runs.
    max_tilt_rate : float
        Largest tilt-coordination rate over the runs, rad/s.
    baseline_costs : dict of str to float
        J of the classical washout's default parameters and of no motion on the same runs.
    n_simulations : int
        Whole-run cost evaluations actually computed (sampling and local search).
    shgo : dict
        SHGO's counters and message (``nfev``, ``nlfev``, ``nit``, ``success``, ``message``,
        ``local_minima``).
    settings : TuneSettings
        The settings used.
    at_bounds : tuple of str
        Tuned parameters that ended on a bound of their range.
    wall_s : float
        Wall time of the search, s (not written to the file, which stays reproducible).
    """

    config: WashoutConfig
    evaluation: Evaluation
    max_tilt_rate: float
    baseline_costs: dict[str, float]
    n_simulations: int
    shgo: dict[str, Any]
    settings: TuneSettings
    at_bounds: tuple[str, ...]
    wall_s: float


class TuningError(RuntimeError):
    """The search found no parameter set that keeps the platform inside its workspace."""


def tune(
    problem: TuningProblem,
    settings: TuneSettings | None = None,
    *,
    progress: Callable[[int, float | None], None] | None = None,
) -> TuneResult:
    """Minimise J over :data:`PARAMETERS` with SHGO (Sobol) and SLSQP refinement.

    ``scipy.optimize.shgo`` with ``sampling_method="sobol"`` and SLSQP local searches gets the
    workspace constraint in its smooth form: its sampler sets J = inf at sample points that
    break it, so that none starts a local search, and (as scipy does whenever shgo has
    constraints) it hands the same constraints to SLSQP, which needs them differentiable.
    The objective is J / J(no motion), so that SLSQP's tolerance means the same on every run;
    the gradients are :meth:`TuningProblem.gradient`. The result is the lowest J of every
    admissible point evaluated (SLSQP's end points among them).

    Deterministic: Sobol sampling is unscrambled and SLSQP has no randomness, so the same
    problem and settings give the same parameters, bit for bit.

    Parameters
    ----------
    problem : TuningProblem
        The cost and the workspace constraint.
    settings : TuneSettings, optional
        Search settings.
    progress : callable, optional
        Called after every new simulation with the number done and the lowest admissible
        J so far (``None`` while there is none).

    Raises
    ------
    TuningError
        If no point found keeps the platform inside the workspace.
    """
    settings = settings or TuneSettings()
    no_motion = problem.evaluate_config(WashoutConfig(k_hp=0.0, k_tilt=0.0, k_roll=0.0)).cost
    default = problem.evaluate_config(WashoutConfig()).cost
    scale = no_motion if no_motion > 0 else 1.0  # an all-zero run: J is 0 everywhere

    def objective(u: FloatArray) -> float:
        return problem.cost(u) / scale

    problem.on_evaluation = progress
    start = time.perf_counter()
    try:
        res = scipy.optimize.shgo(
            objective,
            [(0.0, 1.0)] * len(PARAMETERS),
            constraints=problem.constraints(),
            n=settings.n,
            iters=settings.iters,
            sampling_method="sobol",
            minimizer_kwargs={
                "method": "SLSQP",
                "jac": problem.gradient(objective),
                "options": {"ftol": settings.ftol},
            },
        )
    finally:
        problem.on_evaluation = None
    wall = time.perf_counter() - start
    n_simulations = problem.n_simulations
    if problem.best is None:
        raise TuningError(
            f"no parameter set found that keeps the platform inside the workspace "
            f"({res.message}); try more SHGO iterations (--iters) or points (--n)"
        )
    chosen = problem.best[1]
    config = washout_config(chosen)
    evaluation = problem.evaluate(chosen)
    rates = [
        float(np.max(np.abs(tilt_rate(config, sc.f_v, sc.omega_v, problem.dt, problem.g))))
        for sc in problem.scenarios
    ]
    at_bounds = tuple(
        p.name for p, x in zip(PARAMETERS, chosen, strict=True) if x <= 1e-6 or x >= 1 - 1e-6
    )
    xl = getattr(res, "xl", None)
    counters = {
        "nfev": int(res.nfev),
        "nlfev": int(res.nlfev),
        "nit": int(res.nit),
        "success": bool(res.success),
        "message": str(res.message),
        "local_minima": 0 if xl is None else len(np.atleast_2d(xl)),
    }
    return TuneResult(
        config=config,
        evaluation=evaluation,
        max_tilt_rate=max(rates),
        baseline_costs={"classical-washout": default, "no-motion": no_motion},
        n_simulations=n_simulations,
        shgo=counters,
        settings=settings,
        at_bounds=at_bounds,
        wall_s=wall,
    )


def tuned_document(
    result: TuneResult,
    problem: TuningProblem,
    *,
    tuned_on: TunedOn,
    algorithm: str,
    command: str,
) -> dict[str, Any]:
    """The JSON document of a tuned-parameter file (reproducible: no times, no host)."""
    from mcabench import __version__

    bounds = {
        p.name: {
            "value": getattr(result.config, p.name),
            "lower": p.lower,
            "upper": p.upper,
            "scale": "log" if p.log else "linear",
            "unit": p.unit,
        }
        for p in PARAMETERS
    }
    ev = result.evaluation
    limits = problem.limits
    return {
        "schema": SCHEMA,
        "algorithm": algorithm,
        "tuned_on": tuned_on,
        "runs": [
            {"scenario": sc.name, "seed": sc.seed, "hash": sc.content_hash(), "n_steps": sc.n_steps}
            for sc in problem.scenarios
        ],
        "dt": problem.dt,
        "g": problem.g,
        "vestibular": problem.vestibular.name,
        "workspace": workspace_json(problem.workspace),
        "parameters": asdict(result.config),
        "tuned": bounds,
        "at_bounds": list(result.at_bounds),
        "result": {
            "cost": ev.cost,
            "baseline_costs": result.baseline_costs,
            "peak": {name: ev.peak[name] * limits[name] for name in limits},
            **(
                {"worst_case_y": ev.peak[WORST_CASE] * problem.workspace.y_max}
                if WORST_CASE in ev.peak
                else {}
            ),
            "peak_share_of_limit": ev.peak,
            "max_tilt_rate": result.max_tilt_rate,
            "simulations": result.n_simulations,
            "shgo": result.shgo,
        },
        "search": {
            "method": "scipy.optimize.shgo, sampling_method='sobol', local SLSQP",
            "n": result.settings.n,
            "iters": result.settings.iters,
            "slsqp_ftol": result.settings.ftol,
            "objective": "J / J(no motion)",
            "gradient": f"forward differences, step {FD_STEP} of each range",
            "constraint": "-log(logsumexp(beta [x, -x] / x_max) / beta) >= 0 per bounded x"
            + (
                f", and -log(worst-case |y| / y_max) >= 0 for every input with |f_v| <= "
                f"{problem.f_bound:.6g} m/s^2 (the largest |f_v| of the runs)"
                if problem.f_bound is not None
                else ""
            ),
            "workspace_constraint": "worst-case" if problem.f_bound is not None else "runs",
            "f_bound": problem.f_bound,
            "sharpness_beta": problem.sharpness,
        },
        "command": command,
        "versions": {
            "mcabench": __version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "python": _platform.python_version(),
        },
    }


# -- the tune step (mcabench tune ID ...) ------------------------------------------------


DEFAULT_CONSTRAINT: dict[TunedOn, str] = {"test": "runs", "train": "worst-case"}
"""``--constraint`` by default: the paper's on its own run, the guarantee for a training set."""


def input_bound(runs: Sequence[Scenario]) -> float:
    """The largest |f_v| over ``runs``, m/s^2: the input bound of a worst-case constraint."""
    return float(max(np.max(np.abs(sc.f_v)) for sc in runs))


def _parser(alg_id: str, tuned_on: TunedOn) -> argparse.ArgumentParser:
    if tuned_on == "test":
        what = (
            "Tune the washout on each run given (the seed paper's setting: tuned on the run it "
            "is scored on), one file per run."
        )
    else:
        what = (
            "Tune one washout parameter set on a training set of runs (mean J over the runs, "
            f"constraint over all), one file. Default: {TRAIN_SCENARIO} seeds "
            f"{TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}."
        )
    p = argparse.ArgumentParser(prog=f"mcabench tune {alg_id}", description=what)
    src = p.add_mutually_exclusive_group(required=tuned_on == "test")
    src.add_argument("--scenario", metavar="ID", help="a registered scenario id")
    src.add_argument(
        "--scenario-file",
        action="append",
        metavar="F.csv",
        help="a CSV scenario (t,f_y,omega_x in SI units); repeatable",
    )
    p.add_argument(
        "--seed" if tuned_on == "test" else "--seeds",
        dest="seeds",
        type=parse_seed_list,
        default=None,
        help="seed(s) of a seeded scenario, e.g. 0,1,2 or 0-4 "
        + ("(default 0; one file each)" if tuned_on == "test" else "(default 100-104)"),
    )
    p.add_argument("--out", type=Path, default=TUNED_DIR, help="output folder (default: shipped)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT, help="step length, s")
    p.add_argument("--vestibular", choices=sorted(PRESETS), default=DEFAULT_PRESET)
    p.add_argument("--n", type=int, default=TuneSettings.n, help="Sobol points per iteration")
    p.add_argument("--iters", type=int, default=TuneSettings.iters, help="SHGO iterations")
    p.add_argument(
        "--constraint",
        choices=("runs", "worst-case"),
        default=DEFAULT_CONSTRAINT[tuned_on],
        help="where the sway limit must hold: on the runs (the seed paper's constraint), or "
        "also for every input no larger than the runs' largest |f_y| (a guarantee; default "
        + ("for training sets)" if tuned_on == "train" else "for training sets, not here)"),
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _load_runs(args: argparse.Namespace, tuned_on: TunedOn) -> list[tuple[list[Scenario], str]]:
    """The scenario groups to tune, one per output file, each with the command-line source
    that makes it again."""
    from mcabench.registry import RegistryError, scenario_generator
    from mcabench.scenario_file import load_scenario_file

    if args.scenario_file:
        loaded = [
            (load_scenario_file(f, dt=args.dt), f"--scenario-file {f}") for f in args.scenario_file
        ]
        if tuned_on == "test":
            return [([sc], src) for sc, src in loaded]
        return [([sc for sc, _ in loaded], " ".join(src for _, src in loaded))]
    scenario_id = args.scenario or TRAIN_SCENARIO
    try:
        gen = scenario_generator(scenario_id)
    except RegistryError as exc:
        raise _Usage(str(exc)) from None
    seeds = args.seeds or ([0] if tuned_on == "test" else list(TRAIN_SEEDS))
    if not gen.seeded:
        if args.seeds:
            print(f"{scenario_id} is deterministic: --seed(s) ignored", file=sys.stderr)
        seeds = [0]
    runs = []
    for seed in seeds:
        sc = gen.generate(seed=seed, dt=args.dt)
        if gen.seeded and sc.seed is None:
            sc = Scenario(sc.name, sc.dt, sc.f_v, sc.omega_v, seed, sc.provenance)
        runs.append(sc)
    src = f"--scenario {scenario_id}"
    if tuned_on == "test":
        return [([sc], src + (f" --seed {sc.seed}" if gen.seeded else "")) for sc in runs]
    return [(runs, src + (f" --seeds {','.join(map(str, seeds))}" if gen.seeded else ""))]


class _Usage(Exception):
    pass


class _Progress:
    """A tqdm counter of simulations with the best admissible J, or plain lines without it.

    A counter, not a bar with an end: SHGO cannot say in advance how many evaluations its
    local searches will take."""

    def __init__(self, label: str, enabled: bool) -> None:
        self._bar: Any = None
        self._label = label
        self._enabled = enabled
        self._last = 0
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:  # tqdm comes with the `rl` extra; lines do without it
                pass
            else:
                self._bar = tqdm(
                    desc=label, unit=" sim", file=sys.stderr, leave=True, mininterval=0.5
                )

    def __call__(self, n: int, best: float | None) -> None:
        if not self._enabled:
            return
        if self._bar is not None:
            self._bar.update(n - self._bar.n)
            if n - self._last >= 25:
                self._last = n
                text = f"best J {best:.5f}" if best is not None else ""
                self._bar.set_postfix_str(text, refresh=False)
        elif n - self._last >= 250:
            self._last = n
            j = f", best J {best:.5f}" if best is not None else ""
            print(f"{self._label}: {n} simulations{j}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def tune_runs(
    runs: list[Scenario],
    vestibular: str,
    dt: float,
    settings: TuneSettings,
    label: str = "tune",
    show_progress: bool = False,
    workspace: Workspace | None = None,
    f_bound: float | None = None,
) -> TuneResult:
    """:func:`tune` on ``runs`` with a fresh :class:`TuningProblem` (picklable arguments, so
    that :func:`single_threaded` can run it in another process)."""
    problem = TuningProblem(
        runs,
        vestibular=VestibularModel(vestibular, dt),
        workspace=workspace or Workspace(),
        f_bound=f_bound,
    )
    bar = _Progress(label, show_progress)
    try:
        return tune(problem, settings, progress=bar)
    finally:
        bar.close()


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded(func: Callable[..., TuneResult], *args: Any) -> TuneResult:
    """Run ``func(*args)`` in a fresh process whose BLAS uses one thread.

    Two reasons. Speed: each evaluation designs three tiny filters (``cont2discrete``, 3x3
    solves), and a multi-threaded OpenBLAS spends most of that time waking threads: on this
    project's shared 2-core machine an evaluation took 18 ms instead of 4 ms. Reproducibility:
    SLSQP's linear algebra rounds differently with more threads, and a search can then end in
    another local minimum (a short test search ended at k_hp 0.571 with two threads and 0.551
    with one), so one thread makes the result independent of the machine's core count. The
    thread count is fixed when BLAS loads, hence the new process.
    """
    if all(os.environ.get(v) == "1" for v in _THREAD_VARIABLES[:2]):
        return func(*args)
    saved = {v: os.environ.get(v) for v in _THREAD_VARIABLES}
    try:
        os.environ.update(dict.fromkeys(_THREAD_VARIABLES, "1"))
        with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
            return pool.submit(func, *args).result()
    finally:
        for v, value in saved.items():
            if value is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = value


def _summary(result: TuneResult, runs: list[Scenario], path: Path) -> str:
    ev = result.evaluation
    names = ", ".join(
        f"{sc.name}" + (f" seed {sc.seed}" if sc.seed is not None else "") for sc in runs
    )
    steps = sum(sc.n_steps for sc in runs)
    base = result.baseline_costs
    params = "  ".join(
        f"{p.name}={getattr(result.config, p.name):.4g}"
        + ("*" if p.name in result.at_bounds else "")
        for p in PARAMETERS
    )
    s = result.shgo
    lines = [
        f"{names}: {steps} steps",
        f"  {result.n_simulations} whole-run evaluations in {result.wall_s:.1f} s (shgo: "
        f"{s['nfev']} objective calls, {s['nlfev']} of them in SLSQP, {s['local_minima']} "
        f"local minima, {s['message'].rstrip('.')})",
        f"  J = {ev.cost:.5f}   (classical-washout defaults {base['classical-washout']:.5f}, "
        f"no motion {base['no-motion']:.5f})",
        f"  max |y| {ev.peak['y'] * Workspace().y_max:.3f} m ({100 * ev.peak['y']:.1f}% of the "
        f"limit), max tilt rate {math.degrees(result.max_tilt_rate):.3f} deg/s",
        *(
            [
                f"  worst case over every input within the runs' |f_y|: |y| <= "
                f"{ev.peak[WORST_CASE] * Workspace().y_max:.3f} m"
            ]
            if WORST_CASE in ev.peak
            else []
        ),
        f"  {params}" + ("   (* on a bound)" if result.at_bounds else ""),
        f"  wrote {path}",
    ]
    return "\n".join(lines)


def _file_command(alg_id: str, tuned_on: TunedOn, args: argparse.Namespace, source: str) -> str:
    """The command that makes one file again (recorded in it)."""
    extra = ""
    if abs(args.dt - DEFAULT_DT) > 1e-12:
        extra += f" --dt {args.dt:g}"
    if args.vestibular != DEFAULT_PRESET:
        extra += f" --vestibular {args.vestibular}"
    if args.n != TuneSettings.n:
        extra += f" --n {args.n}"
    if args.iters != TuneSettings.iters:
        extra += f" --iters {args.iters}"
    if args.constraint != DEFAULT_CONSTRAINT[tuned_on]:
        extra += f" --constraint {args.constraint}"
    if Path(args.out).resolve() != TUNED_DIR.resolve():
        extra += f" --out {args.out}"
    return f"mcabench tune {alg_id} {source}{extra}"


def tune_step(argv: Sequence[str], *, alg_id: str, tuned_on: TunedOn) -> int:
    """``mcabench tune optimised-washout[-train] ARGS``: tune and write the parameter file(s).

    Returns the exit status: 0 written, 1 no feasible parameters, 2 a usage error (one line
    on stderr).
    """
    from mcabench.scenario_file import ScenarioFileError

    parser = _parser(alg_id, tuned_on)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage line
        return int(exc.code or 0)
    try:
        if not (args.dt > 0 and math.isfinite(args.dt)):
            raise _Usage(f"--dt must be a positive number, got {args.dt}")
        try:
            settings = TuneSettings(n=args.n, iters=args.iters)
        except ValueError as exc:
            raise _Usage(str(exc)) from None
        try:
            groups = _load_runs(args, tuned_on)
        except ScenarioFileError as exc:
            raise _Usage(str(exc)) from None
    except _Usage as exc:
        print(f"mcabench tune {alg_id}: {exc}", file=sys.stderr)
        return 2
    for runs, source in groups:
        first = runs[0]
        name = tuned_file_name(
            first.name,
            seed=first.seed if tuned_on == "test" else None,
            tuned_on=tuned_on,
            vestibular=args.vestibular,
            dt=args.dt,
        )
        label = name.removesuffix(".json")
        f_bound = input_bound(runs) if args.constraint == "worst-case" else None
        try:
            result = single_threaded(
                tune_runs,
                runs,
                args.vestibular,
                args.dt,
                settings,
                label,
                not args.quiet,
                None,
                f_bound,
            )
        except TuningError as exc:
            print(f"mcabench tune {alg_id}: {label}: {exc}", file=sys.stderr)
            return 1
        problem = TuningProblem(
            runs,
            vestibular=VestibularModel(args.vestibular, args.dt),
            workspace=Workspace(),
            f_bound=f_bound,
        )
        command = _file_command(alg_id, tuned_on, args, source)
        doc = tuned_document(result, problem, tuned_on=tuned_on, algorithm=alg_id, command=command)
        path = args.out / name
        atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
        print(_summary(result, runs, path))
    return 0


__all__ = [
    "FIXED",
    "PARAMETERS",
    "SHARPNESS",
    "WORST_CASE",
    "Evaluation",
    "TuneResult",
    "TuneSettings",
    "TunedParameter",
    "TuningError",
    "TuningProblem",
    "input_bound",
    "search_vector",
    "single_threaded",
    "tilt_rate",
    "tune",
    "tune_runs",
    "tune_step",
    "tuned_document",
    "vectorised_trajectory",
    "washout_config",
    "worst_case_sway",
]
