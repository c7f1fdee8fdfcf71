"""Metrics on hand-made runs with known answers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mcabench import Scenario, Workspace
from mcabench.algorithms.no_motion import NoMotion
from mcabench.metrics import METRIC_NAMES, false_cue_mask, pearson, sense
from mcabench.platform import integrate
from mcabench.runner import run
from mcabench.trajectory import Trajectory
from mcabench.vestibular import VestibularModel

DT = 0.012


def _scenario(n: int = 3000) -> Scenario:
    t = np.arange(n) * DT
    f = 1.5 * np.sin(2 * np.pi * 0.25 * t)
    w = 0.04 * np.sin(2 * np.pi * 0.4 * t)
    return Scenario("sines", DT, f, w)


def test_no_motion_errors_are_the_sensed_reference() -> None:
    sc = _scenario()
    row = run(NoMotion(), sc)
    assert row.status == "ok" and row.metrics is not None
    model = VestibularModel("telban2005", DT)
    f_s, w_s = model.sense(sc.f_v, sc.omega_v)
    m = row.metrics
    assert m["sensed_f_rmse"] == pytest.approx(np.sqrt(np.mean(f_s**2)), rel=1e-12)
    assert m["sensed_omega_rmse_deg_s"] == pytest.approx(
        np.rad2deg(np.sqrt(np.mean(w_s**2))), rel=1e-12
    )
    assert m["tuning_cost"] == pytest.approx(np.mean(f_s**2) + 20 * np.mean(w_s**2), rel=1e-12)
    assert m["raw_f_rmse"] == pytest.approx(1.5 / np.sqrt(2), rel=1e-3)
    assert m["false_cue_fraction"] == 0.0
    assert m["max_abs_y"] == m["max_abs_phi_deg"] == 0.0
    assert m["workspace_violations"] == 0
    assert tuple(m) == METRIC_NAMES
    assert row.trajectory is not None
    s = sense(row.trajectory, model)
    np.testing.assert_array_equal(s.f_error, -s.f_v)
    np.testing.assert_array_equal(s.omega_error, -s.omega_v)


def test_pearson_of_a_constant_is_none_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert pearson(np.zeros(100), np.arange(100.0)) is None
        assert pearson(np.full(100, 0.3), np.arange(100.0)) is None
        assert pearson(np.arange(100.0), 2 * np.arange(100.0) + 1) == pytest.approx(1.0)
        assert pearson(np.arange(100.0), -np.arange(100.0)) == pytest.approx(-1.0)
        row = run(NoMotion(), _scenario())
    assert row.metrics is not None
    assert row.metrics["sensed_f_pearson"] is None
    assert row.metrics["raw_omega_pearson"] is None


def test_false_cues_need_a_perceptible_wrong_direction() -> None:
    f_v = np.array([1.0, 1.0, 0.0, -1.0, 0.1, 0.5])
    f_m = np.array([0.5, -0.5, 0.5, -0.2, -0.1, 0.16])
    # step 1: opposite; step 2: vehicle imperceptible, simulator perceptible; step 4: both tiny.
    np.testing.assert_array_equal(
        false_cue_mask(f_m, f_v), [False, True, True, False, False, False]
    )


def test_perfect_motion_scores_zero_error_and_unit_correlation() -> None:
    """A platform whose f_m and roll rate equal the vehicle's has zero errors and r = 1."""
    sc = _scenario(500)
    phi = DT * np.cumsum(sc.omega_v)  # the roll angle the platform will reach
    p = integrate(sc.f_v - 9.81 * np.sin(phi), sc.omega_v, DT)
    tr = Trajectory(DT, np.array(sc.f_v), np.array(sc.omega_v), p, np.zeros(500, np.int64))
    from mcabench.metrics import compute_metrics

    m = compute_metrics(tr, VestibularModel("telban2005", DT), Workspace(y_max=1e9))
    assert m["sensed_f_rmse"] == pytest.approx(0.0, abs=1e-12)
    assert m["sensed_omega_rmse_deg_s"] == pytest.approx(0.0, abs=1e-12)
    assert m["sensed_f_pearson"] == pytest.approx(1.0)
    assert m["over_threshold_fraction"] == 0.0
    assert m["step_latency_us"] == {"p50": 0.0, "p99": 0.0, "max": 0.0}


def test_latency_statistics_skip_warmup_and_count_deadline_misses() -> None:
    sc = _scenario(200)
    p = integrate(np.zeros(200), np.zeros(200), DT)
    lat = np.full(200, 5_000, dtype=np.int64)
    lat[:10] = 50_000_000  # warm-up: ignored
    lat[100] = 13_000_000  # one step over the 12 ms cycle
    tr = Trajectory(DT, np.array(sc.f_v), np.array(sc.omega_v), p, lat, warmup_steps=10)
    from mcabench.metrics import compute_metrics

    m = compute_metrics(tr, VestibularModel("telban2005", DT), Workspace())
    assert m["deadline_misses"] == 1
    assert m["step_latency_us"]["p50"] == 5.0
    assert m["step_latency_us"]["max"] == 13000.0
