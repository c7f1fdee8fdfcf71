"""The vestibular models against scipy/python-control oracles and published magnitudes
(Telban & Cardullo 2005)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal

from mcabench.vestibular import PRESETS, VestibularModel

DT = 0.012


def _lsim(tf: control.TransferFunction, u: np.ndarray, dt: float) -> np.ndarray:
    """Continuous response by scipy.signal.lsim (linear interpolation between samples)."""
    num = np.asarray(tf.num[0][0], dtype=float)
    den = np.asarray(tf.den[0][0], dtype=float)
    t = np.arange(len(u)) * dt
    _, y, _ = scipy.signal.lsim((num, den), u, t)
    return np.asarray(y)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def _inputs() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(12)
    n = 5000
    t = np.arange(n) * DT
    # Band-limited random signals (white noise through a 2 Hz low-pass): the driving band.
    b, a = scipy.signal.butter(2, 2.0, fs=1 / DT)
    f_rand = scipy.signal.lfilter(b, a, rng.normal(0, 2.0, n))
    w_rand = scipy.signal.lfilter(b, a, rng.normal(0, 0.1, n))
    # A lane change: one period of a sine in lateral acceleration, roll rate its derivative.
    lc = np.where((t > 5) & (t < 8), np.sin(2 * np.pi * (t - 5) / 3), 0.0)
    return {"random": (f_rand, w_rand), "lane-change": (1.8 * lc, 0.03 * np.gradient(lc, DT))}


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("signal", ["random", "lane-change"])
def test_sensed_rms_matches_lsim_of_continuous_model(preset: str, signal: str) -> None:
    model = VestibularModel(preset, DT)
    f, w = _inputs()[signal]
    f_s, w_s = model.sense(f, w)
    f_ref = _lsim(model.preset.otolith, f, DT)
    w_ref = _lsim(model.preset.canal, w, DT)
    assert _rms(f_s) == pytest.approx(_rms(f_ref), rel=0.01)
    assert _rms(w_s) == pytest.approx(_rms(w_ref), rel=0.01)
    # Not just the RMS: the waveforms agree sample by sample to a small fraction of their size.
    assert _rms(f_s - f_ref) < 0.01 * _rms(f_ref)
    assert _rms(w_s - w_ref) < 0.01 * _rms(w_ref)


def test_telban_otolith_and_canal_magnitudes_and_dc_gains() -> None:
    model = VestibularModel("telban2005", DT)
    s = 2j * np.pi * np.array([0.05, 0.2, 1.0])
    oto = np.abs(model.preset.otolith(s))
    scc = np.abs(model.preset.canal(s))
    np.testing.assert_allclose(oto, [0.708, 0.792, 0.796], atol=1e-3)
    np.testing.assert_allclose(scc, [0.874, 0.990, 1.000], atol=1e-3)
    assert control.dcgain(model.preset.otolith) == pytest.approx(0.4)
    assert control.dcgain(model.preset.canal) == pytest.approx(0.0, abs=1e-12)


def test_discrete_model_keeps_the_dc_gains() -> None:
    model = VestibularModel("telban2005", DT)
    ss = model.state_space()
    # DC gain of a discrete system: C (I - A)^-1 B + D.
    dc = ss.C @ np.linalg.solve(np.eye(ss.A.shape[0]) - ss.A, ss.B) + ss.D
    np.testing.assert_allclose(dc, [[0.4, 0.0], [0.0, 0.0]], atol=1e-9)
    # A long constant input settles at those gains.
    f_s, w_s = model.sense(np.ones(20000), np.ones(20000))
    assert f_s[-1] == pytest.approx(0.4, abs=1e-4)
    assert abs(w_s[-1]) < 0.01


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_batch_stepper_and_state_space_are_one_model(preset: str) -> None:
    model = VestibularModel(preset, DT)
    f, w = _inputs()["random"]
    f_s, w_s = model.sense(f, w)
    stepper = model.stepper()
    stepped = np.array([stepper.step(a, b) for a, b in zip(f, w, strict=True)])
    np.testing.assert_allclose(stepped[:, 0], f_s, atol=1e-9)
    np.testing.assert_allclose(stepped[:, 1], w_s, atol=1e-9)
    ss = model.state_space()
    _, y, _ = scipy.signal.dlsim((ss.A, ss.B, ss.C, ss.D, ss.dt), np.column_stack((f, w)))
    np.testing.assert_allclose(y[:, 0], f_s, atol=1e-9)
    np.testing.assert_allclose(y[:, 1], w_s, atol=1e-9)


def test_state_space_export_at_another_dt_matches_control_sampling() -> None:
    model = VestibularModel("telban2005", DT)
    ss = model.state_space(0.048)
    assert ss.dt == 0.048
    assert model.state_space(0.048) is ss  # discretised once per dt
    ref = control.sample_system(model.preset.otolith, 0.048, method="foh")
    z = np.exp(1j * 2 * np.pi * 0.5 * 0.048)
    n = ss.n_otolith
    h = ss.C[0, :n] @ np.linalg.solve(z * np.eye(n) - ss.A[:n, :n], ss.B[:n, 0]) + ss.D[0, 0]
    assert h == pytest.approx(complex(ref(z)), rel=1e-9)


def test_printed_preset_differs_where_the_reference_says() -> None:
    """The printed otolith is a lag: ~1/4 of the Telban gain at driving frequencies."""
    s = 2j * np.pi * 1.0
    telban = abs(VestibularModel("telban2005").preset.otolith(s))
    printed = abs(VestibularModel("scheidel2024-printed").preset.otolith(s))
    assert printed / telban == pytest.approx(0.25, rel=0.05)


def test_reid_nahon_canal_has_three_poles_and_s2_numerator() -> None:
    canal = VestibularModel("reid-nahon").preset.canal
    assert len(canal.poles()) == 3
    np.testing.assert_allclose(sorted(-canal.poles().real), sorted([1 / 30, 1 / 6.1, 1 / 0.1]))
    num = np.asarray(canal.num[0][0], dtype=float)
    np.testing.assert_allclose(num / num[0], [1.0, 0.0, 0.0], atol=1e-12)
    assert num[0] / np.asarray(canal.den[0][0])[0] == pytest.approx(30 * 6.1 / (30 * 6.1 * 0.1))


def test_unknown_preset_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match="telban2005"):
        VestibularModel("nope")


def test_the_option_parser_offers_exactly_the_presets() -> None:
    from mcabench.constants import DEFAULT_VESTIBULAR, VESTIBULAR_PRESETS
    from mcabench.vestibular import DEFAULT_PRESET, PRESETS

    assert tuple(PRESETS) == VESTIBULAR_PRESETS
    assert DEFAULT_PRESET == DEFAULT_VESTIBULAR in VESTIBULAR_PRESETS
