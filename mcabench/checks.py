"""Conformance checks for any registered algorithm (``mcabench check ID``).

Like Gymnasium's env checker: small ``check_*`` functions, each returning a
:class:`CheckResult`, run together by :func:`check_algorithm`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mcabench.runner import RunConfig, StepError, make_setup, simulate
from mcabench.trajectory import Trajectory
from mcabench.types import CueingAlgorithm, PreviewMode, Scenario

ZERO_MOTION_TOL = 1e-12
"""Largest |motion| accepted as "no motion" for a zero input (m, rad, m/s^2, rad/s)."""


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check: its name, whether it passed and a line for a person."""

    name: str
    passed: bool
    message: str


def probe_scenario(dt: float, n_steps: int = 600) -> Scenario:
    """A fixed smooth excitation (a few sines in both channels) for the checks."""
    t = np.arange(n_steps) * dt
    f = 1.5 * np.sin(2 * np.pi * 0.3 * t) + 0.5 * np.sin(2 * np.pi * 1.1 * t + 0.4)
    w = 0.05 * np.sin(2 * np.pi * 0.5 * t + 1.0)
    return Scenario("probe", dt, f, w, provenance={"generator": "mcabench.checks.probe_scenario"})


def _simulate(
    algorithm: CueingAlgorithm, scenario: Scenario, config: RunConfig, seed: int
) -> Trajectory:
    mode: PreviewMode = "oracle" if algorithm.preview_steps > 0 else "none"
    setup = make_setup(algorithm, scenario, preview=mode, config=config, seed=seed)
    return simulate(algorithm, scenario, setup)


def instance_for_checks(cls: type[CueingAlgorithm]) -> CueingAlgorithm:
    """An instance to exercise on synthetic data.

    An algorithm whose artefacts exist only for particular runs (a washout tuned on its test
    drive) may define a class method ``for_checks()`` returning an instance that runs on any
    data; the checks and the latency benchmark use it, the board never does.
    """
    factory = getattr(cls, "for_checks", None)
    return factory() if callable(factory) else cls()


def _motion(tr: Trajectory) -> np.ndarray:
    p = tr.platform
    return np.vstack((p.y, p.v, p.a, p.phi, p.omega))


def check_interface(cls: type[CueingAlgorithm], config: RunConfig) -> CheckResult:
    """The class has a string id and version, and builds with no arguments."""
    if not isinstance(getattr(cls, "id", None), str) or not cls.id:
        return CheckResult("interface", False, "class attribute `id` must be a non-empty str")
    if not isinstance(getattr(cls, "version", None), str):
        return CheckResult("interface", False, "class attribute `version` must be a str")
    try:
        alg = cls()
    except Exception as exc:
        return CheckResult("interface", False, f"{cls.__name__}() raised {exc!r}")
    n = alg.preview_steps
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        return CheckResult("interface", False, f"preview_steps must be an int >= 0, got {n!r}")
    return CheckResult("interface", True, f"id {cls.id!r}, version {cls.version!r}, preview {n}")


def check_shapes(cls: type[CueingAlgorithm], config: RunConfig) -> CheckResult:
    """Every step of the probe returns a PlatformCommand of two finite floats."""
    scenario = probe_scenario(config.dt)
    try:
        _simulate(instance_for_checks(cls), scenario, config, seed=0)
    except StepError as exc:
        return CheckResult("shapes", False, str(exc))
    return CheckResult("shapes", True, f"{scenario.n_steps} finite commands")


def check_determinism(cls: type[CueingAlgorithm], config: RunConfig) -> CheckResult:
    """Two fresh instances with the same seed produce the same motion, bit for bit."""
    scenario = probe_scenario(config.dt)
    a = _motion(_simulate(instance_for_checks(cls), scenario, config, seed=7))
    b = _motion(_simulate(instance_for_checks(cls), scenario, config, seed=7))
    if not np.array_equal(a, b):
        diff = float(np.max(np.abs(a - b)))
        return CheckResult("determinism", False, f"same seed, motion differs by up to {diff:.3g}")
    return CheckResult("determinism", True, "same seed gives identical motion")


def check_zero_input(cls: type[CueingAlgorithm], config: RunConfig) -> CheckResult:
    """A zero reference leaves the platform at neutral."""
    zeros = np.zeros(400)
    scenario = Scenario("zero", config.dt, zeros, zeros)
    peak = float(
        np.max(np.abs(_motion(_simulate(instance_for_checks(cls), scenario, config, seed=0))))
    )
    if peak > ZERO_MOTION_TOL:
        return CheckResult("zero input", False, f"zero reference moved the platform by {peak:.3g}")
    return CheckResult("zero input", True, "zero reference gives zero motion")


def check_reset(cls: type[CueingAlgorithm], config: RunConfig) -> CheckResult:
    """``reset`` restores neutral: a second run on one instance repeats the first exactly."""
    scenario = probe_scenario(config.dt)
    alg = instance_for_checks(cls)
    first = _motion(_simulate(alg, scenario, config, seed=3))
    second = _motion(_simulate(alg, scenario, config, seed=3))
    if not np.array_equal(first, second):
        diff = float(np.max(np.abs(first - second)))
        return CheckResult("reset", False, f"run after reset differs by up to {diff:.3g}")
    return CheckResult("reset", True, "reset restores the initial state")


CHECKS: tuple[Callable[[type[CueingAlgorithm], RunConfig], CheckResult], ...] = (
    check_interface,
    check_shapes,
    check_determinism,
    check_zero_input,
    check_reset,
)


def check_algorithm(
    cls: type[CueingAlgorithm], config: RunConfig | None = None
) -> list[CheckResult]:
    """Run every check on ``cls``; a check that raises counts as failed, with the reason."""
    config = config or RunConfig()
    results = []
    for check in CHECKS:
        name = check.__name__.removeprefix("check_").replace("_", " ")
        try:
            results.append(check(cls, config))
        except Exception as exc:
            results.append(CheckResult(name, False, f"raised {type(exc).__name__}: {exc}"))
        if name == "interface" and not results[-1].passed:
            break  # nothing else can run without an instance
    return results
