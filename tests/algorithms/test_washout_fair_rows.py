"""Fair washout rows: the published search ranges, the tilt-rate bound |omega - omega_v| <=
3 deg/s that every washout row honours and records, and tuning on demand into the user cache
(never into the installed package)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcabench import Scenario
from mcabench.algorithms import NOT_ON_DEFAULT_BOARD
from mcabench.algorithms.washout import ClassicalWashout, WashoutConfig
from mcabench.algorithms.washout.cli import tune_test_main
from mcabench.algorithms.washout.optimised import (
    TUNED_DIR,
    OptimisedWashout,
    OptimisedWashoutTrain,
    OptimisedWashoutWide,
    load_tuned,
)
from mcabench.algorithms.washout.space import PUBLISHED, WIDE
from mcabench.algorithms.washout.tuned_files import cache_dir, user_cache_dir
from mcabench.constants import ROLL_RATE_THRESHOLD
from mcabench.registry import scenario_generator
from mcabench.runner import run

DT = 0.012
RUNS = [("iso3888-1-dlc", 0)] + [("lane-change-random", s) for s in range(5)]
TIMING = {"step_latency_us", "step_cpu_us", "deadline_misses"}

PUBLISHED_TABLE = {
    # Reid & Nahon 1985 / Nahon & Reid 1990, typical car-simulator values of the classical
    # washout: scale 0.5-1 (for both of mcabench's scales), wn 1-2.5 rad/s, zeta 0.7-1,
    # wb 0.1-0.5 rad/s, wLP 2-5 rad/s, wr 1-2.5 rad/s; zetaLP 1 (fixed).
    "k_hp": (0.5, 1.0),
    "hp_wn": (1.0, 2.5),
    "hp_zeta": (0.7, 1.0),
    "hp_wb": (0.1, 0.5),
    "k_tilt": (0.5, 1.0),
    "lp_wn": (2.0, 5.0),
    "roll_wr": (1.0, 2.5),
}


@pytest.fixture(autouse=True)
def _own_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MCABENCH_CACHE", str(tmp_path_factory.mktemp("cache")))


def _scenario(name: str, seed: int) -> Scenario:
    return scenario_generator(name).generate(seed=seed, dt=DT)


@pytest.fixture(scope="module")
def dlc() -> Scenario:
    return _scenario("iso3888-1-dlc", 0)


@pytest.fixture(scope="module")
def short_run(dlc: Scenario) -> Scenario:
    """The DLC's first lane change (8.4 s), under a name no shipped file has."""
    return Scenario("dlc-first-change", DT, dlc.f_v[:700], dlc.omega_v[:700])


# -- the search spaces --------------------------------------------------------------------


def test_search_ranges_are_the_published_table() -> None:
    assert {p.name: (p.lower, p.upper) for p in PUBLISHED.parameters} == PUBLISHED_TABLE
    scales = {p.name: p.log for p in PUBLISHED.parameters}
    assert [n for n, log in scales.items() if log] == ["hp_wn", "hp_wb", "lp_wn", "roll_wr"]
    assert PUBLISHED.fixed["lp_zeta"] == 1.0 and PUBLISHED.fixed["k_roll"] == 1.0
    assert PUBLISHED.fixed["limit_mode"] == "relative"
    assert OptimisedWashout.space is PUBLISHED and OptimisedWashoutTrain.space is PUBLISHED


def test_wide_space_is_the_first_optimised_washouts() -> None:
    table = {
        "k_hp": (0.0, 1.0),
        "hp_wn": (0.2, 5.0),
        "hp_zeta": (0.5, 2.0),
        "hp_wb": (0.01, 2.0),
        "k_tilt": (0.0, 1.0),
        "lp_wn": (0.5, 20.0),
        "roll_wr": (0.01, 5.0),
    }
    assert {p.name: (p.lower, p.upper) for p in WIDE.parameters} == table
    assert WIDE.fixed["limit_mode"] == "tilt"  # as first shipped
    assert OptimisedWashoutWide.space is WIDE
    assert "optimised-washout-wide" in NOT_ON_DEFAULT_BOARD


@pytest.mark.parametrize("name", ["iso3888-1-dlc.json", "lane-change-random-train.json"])
def test_shipped_files_were_tuned_over_the_published_ranges(name: str) -> None:
    rec = load_tuned(TUNED_DIR / name)
    assert rec.ranges == PUBLISHED.ranges()["tuned"]
    assert rec.config.limit_mode == "relative"
    doc = json.loads(rec.path.read_text())
    assert doc["search_space"]["name"] == "published"
    assert doc["command"].startswith("mcabench tune optimised-washout")


def test_a_file_from_before_limit_mode_reads_as_the_tilt_channel_limit() -> None:
    rec = load_tuned(TUNED_DIR / "wide" / "iso3888-1-dlc.json")
    assert "limit_mode" not in json.loads(rec.path.read_text())["parameters"]
    assert rec.config.limit_mode == "tilt"
    assert rec.ranges == WIDE.ranges()["tuned"]


# -- the tilt-rate bound -------------------------------------------------------------------


@pytest.mark.parametrize("alg_cls", [ClassicalWashout, OptimisedWashout, OptimisedWashoutTrain])
@pytest.mark.parametrize(("scenario", "seed"), RUNS)
def test_platform_roll_rate_beyond_the_vehicles_stays_within_3_deg_s(
    alg_cls: type[ClassicalWashout | OptimisedWashout | OptimisedWashoutTrain],
    scenario: str,
    seed: int,
) -> None:
    row = run(alg_cls(), _scenario(scenario, seed), preview="none", seed=seed)
    assert row.status == "ok" and row.metrics is not None and row.trajectory is not None
    traj = row.trajectory
    excess = np.abs(traj.platform.omega - traj.omega_v)
    assert np.max(excess) <= ROLL_RATE_THRESHOLD * (1 + 1e-9)
    assert row.metrics["tilt_rate_over_limit_fraction"] == 0.0
    assert row.config["honoured_limits"] == {"tilt_rate_deg_s": 3.0}
    if scenario == "iso3888-1-dlc":
        # the limiter is what holds it: the DLC drives the bound
        assert np.max(excess) == pytest.approx(ROLL_RATE_THRESHOLD, rel=1e-9)


def test_the_wide_row_limits_its_tilt_channel_only(dlc: Scenario) -> None:
    row = run(OptimisedWashoutWide(), dlc, preview="none")
    assert row.status == "ok" and row.metrics is not None
    assert row.config["honoured_limits"] == {"tilt_coordination_rate_deg_s": 3.0}
    assert row.metrics["max_tilt_rate_deg_s"] == pytest.approx(3.0, rel=1e-9)
    # the roll high-pass adds its deviation from omega_v on top of the limited tilt rate
    assert row.metrics["tilt_rate_over_limit_fraction"] == pytest.approx(0.1117, abs=1e-3)


def test_relative_limit_compensates_the_roll_channel() -> None:
    """With f_y = 0 the tilt target is 0, but a roll step leaves the roll high-pass short of
    omega_v by omega_v * (1 - exp(-wr t)): the tilt takes up what exceeds 3 deg/s."""
    from mcabench.algorithms.washout import commands

    n = 2000
    omega_v = np.full(n, np.radians(6.0))
    f = np.zeros(n)
    tilt_only = commands(WashoutConfig(limit_mode="tilt"), f, omega_v, DT)[1]
    relative = commands(WashoutConfig(), f, omega_v, DT)[1]
    assert np.max(np.abs(omega_v - tilt_only)) == pytest.approx(np.radians(6.0), rel=1e-2)
    assert np.max(np.abs(omega_v - relative)) <= ROLL_RATE_THRESHOLD * (1 + 1e-12)


# -- what rows record ----------------------------------------------------------------------


def test_rows_record_their_ranges_and_limits(dlc: Scenario) -> None:
    for alg, space in (
        (OptimisedWashout(), PUBLISHED),
        (OptimisedWashoutTrain(), PUBLISHED),
        (OptimisedWashoutWide(), WIDE),
    ):
        row = run(alg, dlc, preview="none")
        assert row.config["search_space"] == json.loads(json.dumps(space.ranges()))
        assert row.config["parameters"]["limit_mode"] == space.fixed["limit_mode"]


def test_dlc_row_is_near_the_papers_optimised_washout(dlc: Scenario) -> None:
    row = run(OptimisedWashout(), dlc, preview="none")
    assert row.status == "ok" and row.metrics is not None
    m = row.metrics
    assert m["workspace_violations"] == 0
    assert 0.35 <= m["sensed_f_y_rmse"] <= 0.59  # the paper's 0.469 m/s^2 within 25%
    # the row of the shipped file (golden values, docs/algorithms/optimised-washout.md)
    assert m["sensed_f_y_rmse"] == pytest.approx(0.4885, abs=5e-4)
    assert m["max_abs_y"] == pytest.approx(0.6306, abs=5e-4)


# -- tuning on demand ----------------------------------------------------------------------


def _csv(path: Path, scenario: Scenario) -> Path:
    rows = "\n".join(
        f"{k * DT!r},{f!r},{w!r}"
        for k, (f, w) in enumerate(
            zip(scenario.f_v.tolist(), scenario.omega_v.tolist(), strict=True)
        )
    )
    path.write_text("t,f_y,omega_x\n" + rows + "\n")
    return path


def test_cache_folder_follows_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("MCABENCH_CACHE", str(tmp_path / "a"))
    assert cache_dir("published") == tmp_path / "a" / "washout-tuned" / "published"
    monkeypatch.delenv("MCABENCH_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir() == tmp_path / "xdg" / "mcabench"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert user_cache_dir() == Path.home() / ".cache" / "mcabench"


@pytest.mark.slow
def test_a_run_without_a_file_is_tuned_in_the_row_then_read_from_the_cache(
    short_run: Scenario, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = run(OptimisedWashout(), short_run, preview="none")
    assert first.status == "ok" and first.metrics is not None, first.error
    assert first.config["tuned_in_row"] is True
    cached = sorted(cache_dir("published").glob("*.json"))
    assert [p.name for p in cached] == [f"dlc-first-change-{short_run.content_hash()[:12]}.json"]
    assert "tuning them now" in capsys.readouterr().err
    second = run(OptimisedWashout(), short_run, preview="none")
    assert second.metrics is not None and "tuned_in_row" not in second.config
    assert second.config["parameters"] == first.config["parameters"]
    same = {k: v for k, v in first.metrics.items() if k not in TIMING}
    assert {k: v for k, v in second.metrics.items() if k not in TIMING} == same
    # `mcabench tune` on the same data gives the same parameters, bit for bit
    out = tmp_path / "cli"
    csv = _csv(tmp_path / "dlc-first-change.csv", short_run)
    assert tune_test_main(["--scenario-file", str(csv), "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "dlc-first-change.json").read_text())
    assert doc["parameters"] == first.config["parameters"]


@pytest.mark.slow
def test_tune_writes_to_the_user_cache_by_default(short_run: Scenario, tmp_path: Path) -> None:
    csv = _csv(tmp_path / "drive.csv", short_run)
    assert tune_test_main(["--scenario-file", str(csv), "--quiet"]) == 0
    assert (cache_dir("published") / "drive.json").is_file()
    row = run(OptimisedWashout(), Scenario("renamed", DT, short_run.f_v, short_run.omega_v))
    assert row.status == "ok" and "tuned_in_row" not in row.config
    assert row.config["tuned_runs"][0]["hash"] == short_run.content_hash()


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


@pytest.mark.slow
def test_a_board_on_a_user_csv_is_ok_and_writes_neither_package_nor_cache(
    short_run: Scenario, tmp_path: Path
) -> None:
    import mcabench.algorithms.washout as package

    folder = Path(package.__file__).parent
    before = _tree(folder)
    csv = _csv(tmp_path / "my.csv", short_run)
    env = os.environ | {"MCABENCH_CACHE": str(tmp_path / "cache")}
    argv = ["run", "--algorithms", "optimised-washout", "--scenario-file", str(csv)]
    argv += ["--no-plots", "--jobs", "1", "--out", str(tmp_path / "board")]
    done = subprocess.run(
        [sys.executable, "-m", "mcabench", *argv], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads((tmp_path / "board" / "results.json").read_text())["runs"]
    assert [r["status"] for r in rows] == ["ok"]
    assert rows[0]["config"]["tuned_in_row"] is True
    # The row's cache folder is read-only (docs/security.md): the tuned file lived in the
    # row's scratch folder and went with it; `mcabench tune` is what keeps one.
    own = tmp_path / "cache" / "algorithms" / "optimised-washout"
    assert list(own.rglob("*.json")) == []
    log = next((tmp_path / "board" / "logs").glob("optimised-washout__*.log")).read_text()
    assert "the cache is read-only in a board row" in log
    assert _tree(folder) == before
