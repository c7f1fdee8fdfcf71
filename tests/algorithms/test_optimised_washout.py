"""Optimised washout: the vectorised cost is the runner's, SHGO + SLSQP respects the workspace,
tuning is deterministic, and the tuned-on-test rows refuse runs they were not tuned for.

The search tests run over the wide space (``optimised-washout-wide``), whose optimum uses
most of the workspace on a short run; tests/algorithms/test_washout_fair_rows.py covers the
published ranges, the tilt-rate bound and tuning on demand."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mcabench import Scenario, Workspace
from mcabench.algorithms.washout import ClassicalWashout, WashoutConfig, commands
from mcabench.algorithms.washout.cli import tune_test_main, tune_wide_main
from mcabench.algorithms.washout.optimised import (
    TRAIN_SEEDS,
    TUNED_DIR,
    OptimisedWashout,
    OptimisedWashoutConfig,
    OptimisedWashoutTrain,
    OptimisedWashoutWide,
    TunedFileError,
    load_tuned,
)
from mcabench.algorithms.washout.problem import (
    WORST_CASE,
    TuningProblem,
    tilt_rate,
    vectorised_trajectory,
    worst_case_sway,
)
from mcabench.algorithms.washout.space import PARAMETERS, search_vector, washout_config
from mcabench.algorithms.washout.tuning import (
    SimulationCounter,
    TuneJob,
    TuneSettings,
    input_bound,
    tune_isolated,
)
from mcabench.checks import check_algorithm
from mcabench.constants import ROLL_RATE_THRESHOLD
from mcabench.registry import scenario_generator
from mcabench.runner import RunConfig, make_setup, run, simulate
from mcabench.vestibular import VestibularModel

DT = 0.012
BOARD_FILES = ["iso3888-1-dlc.json"] + [f"lane-change-random-seed{s}.json" for s in range(5)]
WIDE_DIR = TUNED_DIR / "wide"
REFUSE = OptimisedWashoutConfig(on_missing="refuse")


@pytest.fixture(autouse=True)
def _own_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """A fresh user cache: no test reads or writes the real one."""
    monkeypatch.setenv("MCABENCH_CACHE", str(tmp_path_factory.mktemp("cache")))


@pytest.fixture(scope="module")
def dlc() -> Scenario:
    return scenario_generator("iso3888-1-dlc").generate(seed=0, dt=DT)


@pytest.fixture(scope="module")
def short_run(dlc: Scenario) -> Scenario:
    """The DLC's first lane change (8.4 s): short enough to tune in a test."""
    n = 700
    return Scenario("dlc-first-change", DT, dlc.f_v[:n], dlc.omega_v[:n])


def _problem(scenario: Scenario, workspace: Workspace | None = None) -> TuningProblem:
    return TuningProblem(
        [scenario], vestibular=VestibularModel("telban2005", DT), workspace=workspace or Workspace()
    )


def _motion(traj: Any) -> np.ndarray:
    p = traj.platform if hasattr(traj, "platform") else traj
    return np.vstack((p.y, p.v, p.a, p.phi, p.omega))


# -- the vectorised evaluation ----------------------------------------------------------


def test_search_vector_maps_to_the_bounds_and_back() -> None:
    lo = washout_config(np.zeros(len(PARAMETERS)))
    hi = washout_config(np.ones(len(PARAMETERS)))
    for p in PARAMETERS:
        assert getattr(lo, p.name) == pytest.approx(p.lower, abs=1e-15)
        assert getattr(hi, p.name) == pytest.approx(p.upper, rel=1e-12)
    u = np.linspace(0.1, 0.9, len(PARAMETERS))
    np.testing.assert_allclose(search_vector(washout_config(u)), u, atol=1e-12)
    assert lo.tilt_rate_max == ROLL_RATE_THRESHOLD  # fixed, never tuned


@pytest.mark.parametrize("params", ["mid-range", "shipped"])
def test_vectorised_trajectory_equals_step_by_step_replay(dlc: Scenario, params: str) -> None:
    if params == "mid-range":
        config = washout_config(np.full(len(PARAMETERS), 0.5))
        alg: ClassicalWashout | OptimisedWashout = ClassicalWashout(config)
    else:  # what the algorithm picks in reset() from the shipped file
        config = load_tuned(WIDE_DIR / "iso3888-1-dlc.json").config
        alg = OptimisedWashoutWide()
    stepped = _motion(simulate(alg, dlc, make_setup(alg, dlc, preview="none")))
    fast = _motion(vectorised_trajectory(config, dlc.f_v, dlc.omega_v, DT))
    # The step's filter adds in lfilter's order, so the whole trajectory agrees to 1e-9.
    np.testing.assert_allclose(fast, stepped, rtol=0, atol=1e-9)
    assert np.max(np.abs(fast[0])) > 0.2  # a real motion was compared
    tilt = tilt_rate(config, dlc.f_v, dlc.omega_v, DT)
    # The tilt runs into its limit: the rate limiter is part of the comparison.
    assert np.max(np.abs(tilt)) == pytest.approx(ROLL_RATE_THRESHOLD, rel=1e-9)


def test_vectorised_cost_is_the_board_score(dlc: Scenario) -> None:
    config = load_tuned(WIDE_DIR / "iso3888-1-dlc.json").config
    row = run(ClassicalWashout(config), dlc, preview="none", config=RunConfig())
    assert row.metrics is not None
    ev = _problem(dlc).evaluate_config(config)
    assert ev.cost == pytest.approx(row.metrics["tuning_cost"], rel=1e-9)
    assert ev.peak["y"] * 1.2 == pytest.approx(row.metrics["max_abs_y"], rel=1e-9)
    assert ev.smooth_peak["y"] >= ev.peak["y"]  # the smooth form is conservative


# -- the search ---------------------------------------------------------------------------


def _csv(path: Path, scenario: Scenario) -> Path:
    rows = "\n".join(
        f"{k * DT!r},{f!r},{w!r}"
        for k, (f, w) in enumerate(
            zip(scenario.f_v.tolist(), scenario.omega_v.tolist(), strict=True)
        )
    )
    path.write_text("t,f_y,omega_x\n" + rows + "\n")
    return path


@pytest.fixture(scope="module")
def cli_tuned(short_run: Scenario, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """``mcabench tune`` run twice on the same CSV (few SHGO points: a test-sized search);
    the first run's summary is saved beside its file."""
    base = tmp_path_factory.mktemp("tune")
    csv = _csv(base / "first-change.csv", short_run)
    out = []
    for i in range(2):
        folder = base / f"out{i}"
        argv = ["--scenario-file", str(csv), "--out", str(folder)]
        summary = io.StringIO()
        with contextlib.redirect_stdout(summary):
            assert tune_wide_main([*argv, "--n", "16", "--iters", "1", "--quiet"]) == 0
        (base / f"summary{i}.txt").write_text(summary.getvalue())
        out.append(folder / "first-change.json")
    return out


@pytest.mark.slow
def test_a_rerun_gives_the_same_parameters(cli_tuned: list[Path]) -> None:
    first, second = (json.loads(p.read_text()) for p in cli_tuned)
    assert first["parameters"] == second["parameters"]  # bit for bit (JSON keeps every digit)
    assert first["result"] == second["result"]
    # The file holds no time or host, so the whole file is reproducible too.
    assert cli_tuned[0].read_bytes().replace(b"out0", b"out1") == cli_tuned[1].read_bytes()


@pytest.mark.slow
def test_optimum_is_inside_the_workspace_and_not_trivial(
    short_run: Scenario, cli_tuned: list[Path]
) -> None:
    doc = json.loads(cli_tuned[0].read_text())
    res = doc["result"]
    base = res["baseline_costs"]
    assert res["peak_share_of_limit"]["y"] < 1.0
    # Not the platform that does not sway: it uses most of the workspace and beats both
    # baselines by a wide margin.
    assert doc["parameters"]["k_hp"] > 0.2 and res["peak_share_of_limit"]["y"] > 0.5
    assert res["cost"] < 0.5 * base["classical-washout"] < 0.5 * base["no-motion"]
    assert res["max_tilt_rate"] <= ROLL_RATE_THRESHOLD + 1e-12
    # The step-by-step replay agrees: no violation, the same J.
    config = WashoutConfig.from_dict(doc["parameters"])
    row = run(ClassicalWashout(config), short_run, preview="none")
    assert row.status == "ok" and row.metrics is not None
    assert row.metrics["workspace_violations"] == 0
    assert row.metrics["tuning_cost"] == pytest.approx(res["cost"], rel=1e-9)


@pytest.mark.slow
def test_binding_constraint_holds_at_the_optimum(short_run: Scenario) -> None:
    tight = Workspace(y_max=0.25)
    settings = TuneSettings(n=16, iters=1)
    result = tune_isolated(TuneJob((short_run,), "telban2005", DT, settings, workspace=tight))
    peak_y = result.evaluation.peak["y"]
    assert 0.9 < peak_y < 1.0  # the limit binds, and holds
    assert result.evaluation.smooth_peak["y"] <= 1.0 + 1e-6
    row = run(
        ClassicalWashout(result.config),
        short_run,
        preview="none",
        config=RunConfig(workspace=tight),
    )
    assert row.metrics is not None and row.metrics["workspace_violations"] == 0
    assert row.metrics["max_abs_y"] < 0.25


@pytest.mark.slow
def test_the_api_gives_the_cli_parameters(short_run: Scenario, cli_tuned: list[Path]) -> None:
    # Both run the search with one BLAS thread (SLSQP's linear algebra rounds differently
    # with more, which can end the search elsewhere: see run_tunings).
    settings = TuneSettings(n=16, iters=1)
    result = tune_isolated(TuneJob((short_run,), "telban2005", DT, settings))
    assert asdict(result.config) == json.loads(cli_tuned[0].read_text())["parameters"]


# -- the shipped files and the two rows ---------------------------------------------------


@pytest.mark.parametrize("folder", [TUNED_DIR, WIDE_DIR], ids=["published", "wide"])
@pytest.mark.parametrize("name", BOARD_FILES)
def test_shipped_tuned_on_test_files_are_current(name: str, folder: Path) -> None:
    rec = load_tuned(folder / name)
    run_ = rec.runs[0]
    sc = scenario_generator(run_.scenario).generate(seed=run_.seed or 0, dt=rec.dt)
    assert rec.tuned_on == "test" and rec.vestibular == "telban2005" and rec.dt == DT
    assert sc.content_hash() == run_.hash, f"{name} is stale: re-tune ({rec.path})"
    ev = _problem(sc).evaluate_config(rec.config)
    # 1e-9 on the machine that tuned it; up to 1e-9 more on another CPU, whose last bits
    # of the scenario differ (Scenario.content_hash) and pass through the tilt-rate limiter
    assert ev.cost == pytest.approx(rec.cost, rel=1e-8)
    assert ev.feasible


def test_shipped_train_file_is_tuned_on_unscored_seeds() -> None:
    rec = OptimisedWashoutTrain()._record
    assert rec.tuned_on == "train"
    assert tuple(r.seed for r in rec.runs) == TRAIN_SEEDS
    assert min(TRAIN_SEEDS) >= 5  # the default board scores seeds 0..4
    runs = [scenario_generator("lane-change-random").generate(seed=s, dt=DT) for s in TRAIN_SEEDS]
    assert [sc.content_hash() for sc in runs] == [r.hash for r in rec.runs]
    doc = json.loads(rec.path.read_text())
    assert doc["search"]["workspace_constraint"] == "worst-case"
    assert doc["search"]["f_bound"] == input_bound(runs)  # taken from the training runs only
    problem = TuningProblem(
        runs,
        vestibular=VestibularModel("telban2005", DT),
        workspace=Workspace(),
        f_bound=input_bound(runs),
    )
    ev = problem.evaluate_config(rec.config)
    assert ev.cost == pytest.approx(rec.cost, rel=1e-9)
    # The guarantee holds at the optimum (SLSQP's tolerance) and binds: it, not the runs,
    # limits the sway.
    assert 0.99 < ev.peak[WORST_CASE] <= 1.0 + 1e-6
    assert ev.peak["y"] < 0.5


def test_worst_case_sway_is_reached_by_the_bang_bang_input() -> None:
    """F * k_hp * sum|h| is attained by F * sign(h) reversed, and no other bounded input
    of the same length exceeds it (random ones stay well below)."""
    import scipy.signal

    from mcabench.algorithms.washout.classical import design_filters
    from mcabench.platform import integrate

    f_bound = 1.8
    for config in (WashoutConfig(), WashoutConfig(k_hp=0.5, hp_wn=0.5, hp_zeta=0.6, hp_wb=0.05)):
        bound = worst_case_sway(config, DT, f_bound)
        b, a = design_filters(config, DT).hp
        n = math.ceil(math.log(1e-15) / math.log(np.max(np.abs(np.roots(a))))) + 10
        impulse = np.zeros(n)
        impulse[0] = 1.0
        h = integrate(scipy.signal.lfilter(b, a, impulse), np.zeros(n), DT).y
        y = vectorised_trajectory(config, f_bound * np.sign(h[::-1]), np.zeros(n), DT).y
        # The worst input holds +-F for minutes: the filters' float DC leak (~1e-10 per
        # unit impulse) adds about 1e-4 relative over that time.
        assert y[-1] == pytest.approx(bound, rel=1e-3)
        rng = np.random.default_rng(0)
        for _ in range(3):
            f = rng.uniform(-f_bound, f_bound, n)
            assert np.max(np.abs(vectorised_trajectory(config, f, np.zeros(n), DT).y)) < bound
    assert worst_case_sway(WashoutConfig(k_hp=0.0), DT, f_bound) == 0.0
    capped = WashoutConfig(f_limit=0.2)
    assert worst_case_sway(capped, DT, 10.0) == pytest.approx(
        worst_case_sway(WashoutConfig(), DT, 0.2 / WashoutConfig().k_hp), rel=1e-12
    )


@pytest.mark.slow
def test_worst_case_constraint_holds_at_the_optimum(short_run: Scenario) -> None:
    settings = TuneSettings(n=16, iters=1)
    f_bound = input_bound([short_run])
    guaranteed = tune_isolated(TuneJob((short_run,), "telban2005", DT, settings, f_bound=f_bound))
    sampled = tune_isolated(TuneJob((short_run,), "telban2005", DT, settings))
    assert guaranteed.evaluation.peak[WORST_CASE] <= 1.0 + 1e-6
    assert worst_case_sway(guaranteed.config, DT, f_bound) <= Workspace().y_max * (1 + 1e-6)
    assert WORST_CASE not in sampled.evaluation.peak
    # The guarantee costs fidelity: the sampled constraint allows more sway and a lower J.
    assert guaranteed.evaluation.cost > sampled.evaluation.cost
    assert guaranteed.evaluation.peak["y"] < sampled.evaluation.peak["y"]


def test_dlc_rows(dlc: Scenario) -> None:
    rows = {
        alg.id: run(alg, dlc, preview="none")
        for alg in (OptimisedWashoutWide(), OptimisedWashoutTrain(), ClassicalWashout())
    }
    test = rows["optimised-washout-wide"]
    assert test.status == "ok" and test.metrics is not None, test.error
    assert test.metrics["workspace_violations"] == 0
    assert test.metrics["max_tilt_rate_deg_s"] <= 3.0 + 1e-9
    default = rows["classical-washout"].metrics
    assert default is not None and test.metrics["tuning_cost"] < 0.5 * default["tuning_cost"]
    assert test.config["tuned_on"] == "test" and test.config["label"] == "tuned on test"
    # Tuned on the milder lane changes with the worst-case guarantee, the other row stays
    # inside on the DLC too (sampled constraint only, it left the workspace: docs) and still
    # beats the default washout.
    train = rows["optimised-washout-train"]
    assert train.status == "ok" and train.metrics is not None, train.error
    assert train.metrics["workspace_violations"] == 0
    assert train.config["tuned_on"] == "train" and train.config["label"] == "tuned on train"


def test_oracle_tuning_beats_train_tuning_on_a_lane_change() -> None:
    sc = scenario_generator("lane-change-random").generate(seed=0, dt=DT)
    algorithms = (OptimisedWashout(), OptimisedWashoutTrain())
    rows = [run(alg, sc, preview="none", seed=0) for alg in algorithms]
    assert [r.status for r in rows] == ["ok", "ok"]
    j_test, j_train = (r.metrics["tuning_cost"] for r in rows if r.metrics is not None)
    # The same search over the same ranges, tuned on this very run: 12% lower J (the
    # published ranges bind, so the oracle tuning has little left to exploit; docs).
    assert j_test < j_train
    assert j_test / j_train == pytest.approx(0.8752, abs=1e-3)


def test_describe_after_reset_names_the_file_and_its_parameters(dlc: Scenario) -> None:
    alg = OptimisedWashout()
    before = alg.describe()
    assert before["label"] == "tuned on test" and "parameters" not in before
    alg.reset(setup=make_setup(alg, dlc, preview="none"))
    after = alg.describe()
    assert after["parameter_file"] == "iso3888-1-dlc.json"
    assert (
        after["parameters"]
        == json.loads((TUNED_DIR / "iso3888-1-dlc.json").read_text())["parameters"]
    )
    assert "tuned_in_row" not in after  # the shipped file served


# -- refusals ---------------------------------------------------------------------------


def _reset_error(alg: OptimisedWashout, scenario: Scenario, **config: Any) -> str:
    seed = scenario.seed or 0  # the board runs a seeded scenario with its seed
    setup = make_setup(alg, scenario, preview="none", config=RunConfig(**config), seed=seed)
    with pytest.raises(ValueError) as info:
        alg.reset(setup=setup)
    return str(info.value)


def test_refuses_a_run_it_was_not_tuned_on(short_run: Scenario) -> None:
    msg = _reset_error(OptimisedWashout(REFUSE), short_run)
    assert "no tuned parameters for scenario 'dlc-first-change'" in msg
    assert "`mcabench tune optimised-washout --scenario-file dlc-first-change.csv`" in msg


def test_refuses_an_unseen_seed_and_names_the_command() -> None:
    sc = scenario_generator("lane-change-random").generate(seed=7, dt=DT)
    msg = _reset_error(OptimisedWashout(REFUSE), sc)
    assert "exist for seeds 0, 1, 2, 3, 4" in msg
    assert "`mcabench tune optimised-washout --scenario lane-change-random --seed 7`" in msg


def test_refuses_other_settings(dlc: Scenario) -> None:
    msg = _reset_error(OptimisedWashout(REFUSE), dlc, vestibular="reid-nahon")
    assert "vestibular preset reid-nahon (tuned with telban2005)" in msg
    assert "--scenario iso3888-1-dlc --vestibular reid-nahon`" in msg
    msg = _reset_error(OptimisedWashout(REFUSE), dlc, workspace=Workspace(y_max=1.0))
    assert "workspace" in msg
    train = OptimisedWashoutTrain()
    setup = make_setup(train, dlc, preview="none", config=RunConfig(vestibular="reid-nahon"))
    with pytest.raises(ValueError, match="mcabench tune optimised-washout-train"):
        train.reset(setup=setup)


def test_refuses_a_stale_file(dlc: Scenario, tmp_path: Path) -> None:
    doc = json.loads((TUNED_DIR / "iso3888-1-dlc.json").read_text())
    doc["runs"][0]["hash"] = "0" * 64  # as if the scenario had changed since tuning
    (tmp_path / "iso3888-1-dlc.json").write_text(json.dumps(doc))
    alg = OptimisedWashout(OptimisedWashoutConfig(tuned_dir=str(tmp_path), on_missing="refuse"))
    msg = _reset_error(alg, dlc)
    assert "iso3888-1-dlc.json is stale" in msg
    assert "re-tune: `mcabench tune optimised-washout --scenario iso3888-1-dlc`" in msg


def test_without_the_runs_data_it_refuses_and_names_the_command(short_run: Scenario) -> None:
    # A setup that carries no data of the run (a caller other than the runner) cannot be
    # tuned on demand: reset says what to run.
    alg = OptimisedWashout()
    setup = replace(make_setup(alg, short_run, preview="none"), run=None)
    with pytest.raises(ValueError, match="mcabench tune optimised-washout --scenario-file"):
        alg.reset(setup=setup)


def test_unreadable_file_is_refused_by_name(tmp_path: Path) -> None:
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(TunedFileError, match=r"broken\.json"):
        load_tuned(tmp_path / "broken.json")


# -- conformance -------------------------------------------------------------------------


def test_conformance_runs_the_for_checks_instance() -> None:
    # The checks build OptimisedWashout.for_checks(): synthetic data has no tuned file.
    results = check_algorithm(OptimisedWashout)
    assert all(r.passed for r in results), [r for r in results if not r.passed]
    assert isinstance(OptimisedWashout.for_checks(), OptimisedWashout)
    assert OptimisedWashout.for_checks().config.on_missing == "train"


def test_train_passes_conformance() -> None:
    results = check_algorithm(OptimisedWashoutTrain)
    assert all(r.passed for r in results), [r for r in results if not r.passed]


def test_zero_input_gives_zero_motion_for_any_parameters() -> None:
    zeros = np.zeros(300)
    for u in (np.zeros(len(PARAMETERS)), np.ones(len(PARAMETERS))):
        a, w = commands(washout_config(u), zeros, zeros, DT)
        assert not np.any(a) and not np.any(w)


# -- the tune step --------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_tuned_file_is_used_by_the_algorithm(
    short_run: Scenario, cli_tuned: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    doc = json.loads(cli_tuned[0].read_text())
    assert doc["tuned_on"] == "test" and doc["search"]["iters"] == 1
    assert doc["runs"][0]["hash"] == short_run.content_hash()
    # The algorithm finds the file by the data's hash, whatever the run is called.
    renamed = Scenario("renamed", DT, short_run.f_v, short_run.omega_v)
    alg = OptimisedWashoutWide(OptimisedWashoutConfig(tuned_dir=str(cli_tuned[0].parent)))
    row = run(alg, renamed, preview="none")
    assert row.status == "ok" and row.metrics is not None
    assert row.metrics["tuning_cost"] == pytest.approx(doc["result"]["cost"], rel=1e-9)
    assert alg.describe()["parameter_file"] == "first-change.json"


@pytest.mark.slow
def test_cli_tune_prints_a_summary(cli_tuned: list[Path]) -> None:
    text = (cli_tuned[0].parent.parent / "summary0.txt").read_text()
    for part in ("whole-run evaluations", "J = ", "classical-washout defaults", "max tilt rate"):
        assert part in text
    assert str(cli_tuned[0]) in text  # says where it wrote


def test_progress_counter(capsys: pytest.CaptureFixture[str]) -> None:
    bar = SimulationCounter("dlc")
    for n in range(1, 60):
        bar(n, 0.5 if n > 30 else None)
    bar.close()
    err = capsys.readouterr().err
    assert "dlc" in err and "59" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
        (["--scenario-file", "/nonexistent/x.csv"], "x.csv"),
        (["--scenario", "iso3888-1-dlc", "--iters", "0"], "iters >= 1"),
        ([], "one of the arguments --scenario --scenario-file is required"),
        (["--scenario", "iso3888-1-dlc", "--seed", "a"], "expected seeds like"),
    ],
)
def test_cli_tune_usage_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert tune_test_main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_copied_file_set_is_found_in_another_folder(dlc: Scenario, tmp_path: Path) -> None:
    shutil.copy(TUNED_DIR / "iso3888-1-dlc.json", tmp_path)
    alg = OptimisedWashout(OptimisedWashoutConfig(tuned_dir=str(tmp_path)))
    alg.reset(setup=make_setup(alg, dlc, preview="none"))
    assert alg.describe()["tuned_dir"] == str(tmp_path)
    assert math.isfinite(alg.describe()["tuned_cost"])


def test_cost_evaluation_timing(benchmark: Any, dlc: Scenario) -> None:
    # `pytest tests/test_optimised_washout.py -k timing --benchmark-enable` times one
    # whole-run evaluation of the DLC (17.5 s); in the normal run it runs once and checks J.
    rec = load_tuned(WIDE_DIR / "iso3888-1-dlc.json")
    problem = _problem(dlc)
    ev = benchmark(problem.evaluate_config, rec.config)
    # bit for bit but for the CPU's last bits of the scenario (Scenario.content_hash)
    assert ev.cost == pytest.approx(rec.cost, rel=1e-8)
