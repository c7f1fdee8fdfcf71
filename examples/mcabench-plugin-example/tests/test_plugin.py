"""The plugin's own tests: it passes mcabench's conformance checks and behaves as documented."""

from __future__ import annotations

import numpy as np
from mcabench_example_plugin import SINE_SWEEP, BrakeTilt, SpringDamper

from mcabench import Scenario
from mcabench.checks import check_algorithm
from mcabench.runner import run


def test_passes_the_conformance_checks() -> None:
    results = check_algorithm(SpringDamper)
    assert all(r.passed for r in results), [r for r in results if not r.passed]


def test_constant_force_settles_where_the_spring_balances_it() -> None:
    f = np.full(5000, 1.0)
    row = run(SpringDamper(), Scenario("const", 0.012, f, np.zeros_like(f)))
    assert row.trajectory is not None
    # Steady state: scale * f = wn^2 y  ->  y = 0.5 / 2.25 m.
    assert abs(row.trajectory.platform.y[-1] - 0.5 / 2.25) < 1e-6


def test_sweep_is_seeded() -> None:
    a = SINE_SWEEP.generate(seed=1, dt=0.012)
    b = SINE_SWEEP.generate(seed=1, dt=0.012)
    c = SINE_SWEEP.generate(seed=2, dt=0.012)
    assert np.array_equal(a.f_v, b.f_v) and not np.array_equal(a.f_v, c.f_v)
    assert a.n_steps == 2500


def test_brake_tilt_pitches_nose_down_and_beats_no_motion_on_an_emergency_brake() -> None:
    from mcabench.algorithms.no_motion import NoMotion
    from mcabench.registry import scenario_generator

    brake = scenario_generator("emergency-brake").generate(seed=0, dt=0.012)
    row = run(BrakeTilt(), brake)
    assert row.status == "ok" and row.metrics is not None and row.trajectory is not None
    theta = row.trajectory.columns(iso_signs=True)["theta"]
    assert theta.max() > 0.05  # nose down while braking, ISO 8855 signs
    assert row.metrics["tuning_cost"] < run(NoMotion(), brake).metrics["tuning_cost"]
    # A lateral scenario is not its pair: listed as unsupported, not failed.
    f = np.full(100, 1.0)
    assert run(BrakeTilt(), Scenario("lat", 0.012, f, np.zeros_like(f))).status == "unsupported"
