"""The `mcabench` command end to end, including the foundation's acceptance board."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mcabench.cli import main
from mcabench.metrics import TIMING_METRICS

ACCEPTANCE = ["classical-washout", "no-motion"]
SCENARIOS = ["iso3888-1-dlc", "lane-change-random"]


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("board")
    status = main(
        ["run", "--algorithms", ",".join(ACCEPTANCE), "--scenarios", ",".join(SCENARIOS),
         "--out", str(out)]
    )  # fmt: skip
    assert status == 0
    return out, json.loads((out / "results.json").read_text())


def test_acceptance_board_rows(board: tuple[Path, dict[str, Any]]) -> None:
    _, doc = board
    assert doc["schema"] == 2 and doc["complete"] is True
    assert {"mcabench_version", "git_sha", "machine", "runs", "summary"} <= set(doc)
    rows = {(r["algorithm"], r["scenario"], r["seed"]): r for r in doc["runs"]}
    # The DLC is deterministic (one seed); lane changes run the default 5 seeds.
    expected = {(a, "iso3888-1-dlc", 0) for a in ACCEPTANCE}
    expected |= {(a, "lane-change-random", s) for a in ACCEPTANCE for s in range(5)}
    assert set(rows) == expected
    for key, r in rows.items():
        assert r["status"] == "ok", (key, r["error"])
        assert r["preview"] == "none"
        assert len(r["scenario_hash"]) == 64
    for _, sc, seed in expected:
        washout = rows["classical-washout", sc, seed]["metrics"]
        still = rows["no-motion", sc, seed]["metrics"]
        assert washout["workspace_violations"] == 0
        assert washout["tuning_cost"] < still["tuning_cost"], (sc, seed)
        assert washout["sensed_f_y_rmse"] < still["sensed_f_y_rmse"], (sc, seed)
        assert still["sensed_f_y_pearson"] is None  # constant zero: undefined, not NaN
        assert washout["step_latency_us"]["p99"] is not None
    lane = next(
        g for g in doc["summary"]
        if (g["algorithm"], g["scenario"]) == ("classical-washout", "lane-change-random")
    )  # fmt: skip
    j = lane["metrics"]["tuning_cost"]
    assert j["n"] == 5 and j["ci95"][0] <= j["mean"] <= j["ci95"][1]


def test_board_files_are_written(board: tuple[Path, dict[str, Any]]) -> None:
    out, _ = board
    md = (out / "leaderboard.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| scenario "))
    assert header.split("|")[2].strip() == "algorithm" and "classical-washout" in md
    for sc in SCENARIOS:
        for kind in ("sensed", "errors", "motion"):
            png = out / "plots" / f"{sc}-{kind}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((out / "trajectories").glob("*.npz"))) == 12
    assert not list(out.rglob("*.tmp"))  # atomic writes leave no temporaries


def test_plot_redraws_a_board(board: tuple[Path, dict[str, Any]], capsys: Any) -> None:
    out, _ = board
    png = out / "plots" / "iso3888-1-dlc-sensed.png"
    png.unlink()
    assert main(["plot", str(out)]) == 0
    assert png.exists()
    assert str(png) in capsys.readouterr().out


def test_same_command_twice_gives_the_same_metrics(tmp_path: Path) -> None:
    docs = []
    for name in ("a", "b"):
        assert main(["run", "--algorithms", "classical-washout", "--scenarios",
                     "lane-change-random", "--seeds", "2", "--out", str(tmp_path / name),
                     "--no-plots"]) == 0  # fmt: skip
        docs.append(json.loads((tmp_path / name / "results.json").read_text()))
    for doc in docs:
        doc.pop("machine")  # the only other field allowed to differ
        for r in doc["runs"]:
            r.pop("trajectory_sha256")  # the trajectory file holds the step times too
            for name in TIMING_METRICS:
                r["metrics"].pop(name)
        for g in doc["summary"]:
            for name in list(g["metrics"]):
                if name.startswith(TIMING_METRICS):
                    g["metrics"].pop(name)
    assert docs[0] == docs[1]
    assert [r["seed"] for r in docs[0]["runs"]] == [0, 1]
    assert docs[0]["runs"][0]["scenario_hash"] != docs[0]["runs"][1]["scenario_hash"]


def test_scenario_file_runs_and_resampling_is_announced(tmp_path: Path, capsys: Any) -> None:
    t = np.arange(0, 10, 0.01)
    f = 1.5 * np.sin(2 * np.pi * 0.3 * t)
    path = tmp_path / "drive.csv"
    rows = "\n".join(f"{a:.6f},{b:.6f},0" for a, b in zip(t, f, strict=True))
    path.write_text("t,f_y,omega_x\n" + rows + "\n")
    status = main(["run", "--algorithms", "classical-washout", "--scenario-file", str(path),
                   "--out", str(tmp_path / "out"), "--no-plots"])  # fmt: skip
    assert status == 0
    err = capsys.readouterr().err
    assert "drive.csv" in err and "resampled" in err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert doc["runs"][0]["scenario"] == "drive" and doc["runs"][0]["status"] == "ok"


def test_scenario_files_of_each_shape_run_and_a_lateral_plugin_is_unsupported(
    tmp_path: Path,
) -> None:
    t = np.arange(0, 8, 0.012)
    f = -2.0 * np.sin(np.pi * t / 8) ** 2  # a braking
    w = 0.02 * np.sin(2 * np.pi * 0.4 * t)
    shapes = {
        "lateral": ("t,f_y,omega_x", (t, f, w)),
        "longitudinal": ("t,f_x,omega_y", (t, f, w)),
        "combined": ("t,f_x,f_y,omega_x,omega_y", (t, f, 0.5 * f, w, w)),
    }
    args = ["run", "--algorithms", "classical-washout,ppo-paper", "--no-plots", "--no-report",
            "--out", str(tmp_path / "out")]  # fmt: skip
    for name, (header, cols) in shapes.items():
        rows = "\n".join(",".join(f"{v:.6f}" for v in row) for row in zip(*cols, strict=True))
        (tmp_path / f"{name}.csv").write_text(f"{header}\n{rows}\n")
        args += ["--scenario-file", str(tmp_path / f"{name}.csv")]
    assert main(args) == 0
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    status = {(r["algorithm"], r["scenario"]): r["status"] for r in doc["runs"]}
    # ppo-paper cues the lateral pair only; on this long braking profile it runs (ok or
    # violated: it was trained on lane changes), elsewhere it is listed as unsupported.
    assert status.pop(("ppo-paper", "lateral")) in ("ok", "violated")
    assert status == {
        ("classical-washout", "lateral"): "ok", ("classical-washout", "longitudinal"): "ok",
        ("classical-washout", "combined"): "ok",
        ("ppo-paper", "longitudinal"): "unsupported", ("ppo-paper", "combined"): "unsupported",
    }  # fmt: skip
    metrics = {
        r["scenario"]: r["metrics"] for r in doc["runs"] if r["algorithm"] == "classical-washout"
    }
    assert "sensed_f_x_rmse" in metrics["combined"] and "sensed_f_y_rmse" in metrics["combined"]
    assert "sensed_f_y_rmse" not in metrics["longitudinal"]


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("t,f_y,omega_x\n0,1,0\n0.012,nan,0\n", "line 3"),
        ("t,f_x,omega_y\n0,1,0\n0.012,1,10\n", "deg/s"),
        ("t,f_y\n0,1\n0.012,1\n", "omega_x"),
        ("t,f_y,omega_x\n0,1,10\n0.012,1,0\n", "deg/s"),
    ],
)
def test_bad_scenario_file_exits_2_with_one_line(
    tmp_path: Path, capsys: Any, content: str, words: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["run", "--scenario-file", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "bad.csv" in err and words in err
    assert not (tmp_path / "o").exists()


def test_bad_file_from_the_shell_has_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\x00\x01\x02garbage\xff")
    out = subprocess.run(
        [sys.executable, "-m", "mcabench", "run", "--scenario-file", str(path)],
        capture_output=True, text=True, cwd=tmp_path, check=False, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "binary.csv" in out.stderr


def test_unknown_ids_are_usage_errors(capsys: Any) -> None:
    assert main(["run", "--algorithms", "nope"]) == 2
    assert "unknown algorithm 'nope'" in capsys.readouterr().err
    assert main(["run", "--scenarios", "nowhere"]) == 2
    assert "unknown scenario 'nowhere'" in capsys.readouterr().err


def test_list_shows_builtins(capsys: Any) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in (*ACCEPTANCE, *SCENARIOS):
        assert name in out
    assert "BROKEN" not in out


def test_offline_steps_are_refused_for_algorithms_without_them(capsys: Any) -> None:
    assert main(["tune", "classical-washout"]) == 2
    assert "has no tune step" in capsys.readouterr().err
    assert main(["train", "no-motion", "--timesteps", "10"]) == 2
    assert "has no train step" in capsys.readouterr().err


def test_offline_steps_come_from_the_declared_commands(capsys: Any) -> None:
    from mcabench.offline import OfflineCommand, find_command
    from mcabench.registry import algorithm_class

    declared = {
        alg: {c.step: c for c in algorithm_class(alg).offline_commands}
        for alg in ("optimised-washout", "optimised-washout-train", "ppo", "classical-washout")
    }
    assert set(declared["optimised-washout"]) == {"tune"} and set(declared["ppo"]) == {"train"}
    assert declared["classical-washout"] == {}
    for commands in declared.values():
        for command in commands.values():
            assert callable(command.load())  # every declared target imports
    assert find_command(algorithm_class("ppo").offline_commands, "tune") is None
    with pytest.raises(ValueError, match="module:function"):
        OfflineCommand("tune", "no_colon")
    capsys.readouterr()
    assert main(["tune", "optimised-washout", "--help"]) == 0  # the step's own parser answers
    assert "usage:" in capsys.readouterr().out
