"""The tuning driver of the optimised washout: SHGO + SLSQP, one run or several side by side.

:func:`tune` minimises the seed paper's J over a :class:`~.space.SearchSpace` subject to the
workspace (:class:`~.problem.TuningProblem`) with ``scipy.optimize.shgo`` (Sobol sampling)
and SLSQP local refinement. :class:`TuneJob` is one tuning as a picklable job;
:func:`run_tunings` runs several through :mod:`mcabench.executors` (each with one BLAS
thread: see :func:`run_tunings`), and :func:`tune_isolated` one.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import NDArray
from tqdm import tqdm

from mcabench.algorithms.washout.classical import LONGITUDINAL_WASHOUT, WashoutConfig
from mcabench.algorithms.washout.problem import Evaluation, TuningProblem, pair_view, tilt_rate
from mcabench.algorithms.washout.space import WIDE, SearchSpace
from mcabench.constants import GRAVITY
from mcabench.executors import Job, JobFailed, Limits, Progress, make_executor
from mcabench.types import Scenario, Workspace
from mcabench.vestibular import VestibularModel

FloatArray = NDArray[np.float64]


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
        J of the classical washout's default parameters (those of the pair tuned) and of no
        motion on the same runs.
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


DEFAULT_SETTINGS: dict[str, TuneSettings] = {
    "wide": TuneSettings(n=64, iters=3),
    # One iteration: over these narrower ranges the second iteration's Delaunay
    # triangulation fails in qhull (a topology error, QH6271, on the DLC), and one
    # iteration of 64 points and of 128 ends at the same optimum there (J to 1e-6).
    "published": TuneSettings(n=64, iters=1),
}
"""The search settings of ``mcabench tune`` and of tuning on demand, per search space."""


def default_settings(space: SearchSpace) -> TuneSettings:
    """The default :class:`TuneSettings` for ``space``."""
    return DEFAULT_SETTINGS.get(space.name, TuneSettings())


class TuningError(RuntimeError):
    """The search found no parameter set that keeps the platform inside its workspace."""


def tune(
    problem: TuningProblem,
    settings: TuneSettings | None = None,
    *,
    progress: Callable[[int, float | None], None] | None = None,
) -> TuneResult:
    """Minimise J over the problem's search space with SHGO (Sobol) and SLSQP refinement.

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
    space = problem.space
    no_motion = problem.evaluate_config(WashoutConfig(k_hp=0.0, k_tilt=0.0, k_roll=0.0)).cost
    defaults = LONGITUDINAL_WASHOUT if problem.axis_pair == "longitudinal" else WashoutConfig()
    default = problem.evaluate_config(defaults).cost
    scale = no_motion if no_motion > 0 else 1.0  # an all-zero run: J is 0 everywhere

    def objective(u: FloatArray) -> float:
        return problem.cost(u) / scale

    problem.on_evaluation = progress
    start = time.perf_counter()
    try:
        res = scipy.optimize.shgo(
            objective,
            [(0.0, 1.0)] * space.dim,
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
    config = space.config(chosen)
    evaluation = problem.evaluate(chosen)
    rates = [
        float(np.max(np.abs(tilt_rate(config, sc.f_v, sc.omega_v, problem.dt, problem.g))))
        for sc in problem.scenarios
    ]
    at_bounds = tuple(
        p.name for p, x in zip(space.parameters, chosen, strict=True) if x <= 1e-6 or x >= 1 - 1e-6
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


def input_bound(runs: Sequence[Scenario], pair: str = "lateral") -> float:
    """The largest |force| of axis pair ``pair`` over ``runs`` (|f_y|, or |f_x| on the
    longitudinal pair), m/s^2: the input bound of a worst-case constraint."""
    return float(max(np.max(np.abs(sc.reference(pair)[0])) for sc in runs))


class SimulationCounter:
    """A tqdm counter of whole-run simulations with the lowest admissible J so far.

    A counter, not a bar with an end: SHGO cannot say in advance how many evaluations its
    local searches will take. Written to stderr, so that a command's summary on stdout stays
    clean.
    """

    def __init__(self, label: str) -> None:
        self._bar = tqdm(desc=label, unit=" sim", file=sys.stderr, leave=True, mininterval=0.5)
        self._last = 0

    def __call__(self, n: int, best: float | None) -> None:
        self._bar.update(n - self._bar.n)
        if n - self._last >= 25:
            self._last = n
            text = f"best J {best:.5f}" if best is not None else ""
            self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self._bar.close()


@dataclass(frozen=True)
class TuneJob:
    """One tuning, as a picklable job for :mod:`mcabench.executors`.

    Attributes
    ----------
    runs : tuple of Scenario
        The runs to tune on (one for a tuned-on-test file, a training set otherwise); the
        problem tunes their pair ``axis_pair`` (:func:`~.problem.pair_view`).
    vestibular : str
        Vestibular preset.
    dt : float
        Step length, s.
    settings : TuneSettings
        Search settings.
    workspace : Workspace
        Platform limits.
    f_bound : float or None
        Input bound of the worst-case sway constraint (m/s^2); ``None``: the runs only.
    space : SearchSpace
        The tuned parameters and their ranges, as defined for the lateral pair; the problem
        searches ``space.for_pair(axis_pair)`` (the pair's tilt-rate limit).
    label : str
        Name shown by the progress counter.
    show_progress : bool
        Whether to show the counter (on stderr).
    g : float
        Gravity, m/s^2.
    axis_pair : str
        The axis pair tuned: ``"lateral"`` (default) or ``"longitudinal"``.
    """

    runs: tuple[Scenario, ...]
    vestibular: str
    dt: float
    settings: TuneSettings = field(default_factory=TuneSettings)
    workspace: Workspace = field(default_factory=Workspace)
    f_bound: float | None = None
    space: SearchSpace = WIDE
    label: str = "tune"
    show_progress: bool = False
    g: float = GRAVITY
    axis_pair: str = "lateral"

    def problem(self) -> TuningProblem:
        """A fresh :class:`TuningProblem` for this job: the runs' pair views, that pair's
        vestibular model and tilt-rate limit."""
        return TuningProblem(
            [pair_view(sc, self.axis_pair) for sc in self.runs],
            vestibular=VestibularModel(self.vestibular, self.dt, self.axis_pair),
            workspace=self.workspace,
            g=self.g,
            f_bound=self.f_bound,
            space=self.space.for_pair(self.axis_pair),
        )


def tune_job(job: TuneJob, progress: Progress) -> TuneResult:
    """The job function of :func:`run_tunings`: :func:`tune` on ``job``'s problem; the job's
    ``progress`` counts simulations."""
    counter = SimulationCounter(job.label) if job.show_progress else None

    def on_evaluation(n: int, best: float | None) -> None:
        progress.value = n
        if counter is not None:
            counter(n, best)

    try:
        return tune(job.problem(), job.settings, progress=on_evaluation)
    finally:
        if counter is not None:
            counter.close()


TUNE_LIMITS = Limits(timeout_s=3600.0, memory_mb=4096.0)
"""Per-tuning limits in worker processes: a training set of five 100 s runs takes minutes."""


def run_tunings(
    jobs: Sequence[TuneJob],
    *,
    workers: int = 1,
    on_result: Callable[[int, TuneResult | JobFailed], None] | None = None,
) -> list[TuneResult | JobFailed]:
    """Run ``jobs``, ``workers`` side by side, each with one BLAS thread.

    One thread for two reasons. Speed: each evaluation designs three tiny filters
    (``cont2discrete``, 3x3 solves), and a multi-threaded OpenBLAS spends most of that time
    waking threads: on a shared 2-core machine an evaluation took 18 ms instead of 4 ms.
    Reproducibility: SLSQP's linear algebra rounds differently with more threads, and a
    search can then end in another local minimum (a short test search ended at k_hp 0.571
    with two threads and 0.551 with one), so one thread makes the result independent of the
    core count. The thread count is fixed when BLAS loads, so the jobs run in the process
    executor's workers, which load it with one thread (``OPENBLAS_NUM_THREADS=1`` unless the
    environment sets another count), even a single job. Only in a daemonic worker process
    (a board row), which may not start processes of its own, do they run in this process:
    the board's workers have one BLAS thread too.

    Returns
    -------
    list
        One :class:`TuneResult` per job, in order, or :class:`JobFailed` (a
        :class:`TuningError` reads ``raised TuningError: ...``).
    """
    serial = multiprocessing.current_process().daemon
    executor = make_executor("serial" if serial else "process", jobs=workers, limits=TUNE_LIMITS)
    return executor.map(tune_job, [Job(job) for job in jobs], on_result=on_result)


def tune_isolated(job: TuneJob) -> TuneResult:
    """One tuning as :func:`run_tunings` runs it.

    Raises
    ------
    TuningError
        If the search found no admissible parameters, or the job failed otherwise (the
        message says how).
    """
    got = run_tunings([job])[0]
    if isinstance(got, JobFailed):
        prefix = f"raised {TuningError.__name__}: "
        if got.reason.startswith(prefix):
            raise TuningError(got.reason.removeprefix(prefix))
        raise TuningError(f"the tuning failed: {got.reason}\n{got.traceback or ''}".rstrip())
    return got


__all__ = [
    "DEFAULT_SETTINGS",
    "TUNE_LIMITS",
    "SimulationCounter",
    "TuneJob",
    "TuneResult",
    "TuneSettings",
    "TuningError",
    "default_settings",
    "input_bound",
    "run_tunings",
    "tune",
    "tune_isolated",
    "tune_job",
]
