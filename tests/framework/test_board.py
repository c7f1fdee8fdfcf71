"""mcabench.run_board, the library entry point for a whole board: files, resume, merge."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from markdown_it import MarkdownIt

import mcabench
from mcabench.board import BoardError, run_board
from mcabench.executors import SerialExecutor
from mcabench.leaderboard import TABLE_COLUMNS
from mcabench.metrics import TIMING_METRICS
from mcabench.runner import RunConfig
from mcabench.scenario_file import load_scenario_files
from mcabench.types import Scenario

ALGORITHMS = ["classical-washout", "no-motion"]


def _non_timing(metrics: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in metrics.items() if k not in TIMING_METRICS}


def _metrics(out: Path) -> dict[tuple[str, str, int, str], dict[str, object]]:
    doc = json.loads((out / "results.json").read_text())
    return {
        (r["algorithm"], r["scenario"], r["seed"], r["preview"]): _non_timing(r["metrics"])
        for r in doc["runs"]
    }


@pytest.fixture(scope="module")
def board_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("board")
    board = mcabench.run_board(
        ALGORITHMS, ["iso3888-1-dlc"], out=out, executor="serial", plots=False, report=False
    )
    assert board.ran == 2 and board.reused == 0 and board.kept == 0 and not board.failed
    return out


def test_board_writes_results_and_trajectories(board_dir: Path) -> None:
    doc = json.loads((board_dir / "results.json").read_text())
    assert doc["complete"] is True and len(doc["runs"]) == 2
    assert len(list((board_dir / "trajectories").glob("*.npz"))) == 2
    assert (board_dir / "leaderboard.md").is_file()


def test_process_and_serial_executors_give_identical_metrics(
    board_dir: Path, tmp_path: Path
) -> None:
    board = run_board(
        ALGORITHMS, ["iso3888-1-dlc"], out=tmp_path, executor="process", jobs=2, plots=False,
        report=False,
    )  # fmt: skip
    assert board.ran == 2
    assert _metrics(tmp_path) == _metrics(board_dir)


def test_resume_reuses_finished_rows(board_dir: Path) -> None:
    before = _metrics(board_dir)
    board = run_board(ALGORITHMS, ["iso3888-1-dlc"], out=board_dir, plots=False, report=False)
    assert (board.ran, board.reused) == (0, 2)
    assert _metrics(board_dir) == before


def test_a_second_board_into_the_folder_merges(tmp_path: Path) -> None:
    run_board(["no-motion"], ["iso3888-1-dlc"], out=tmp_path, executor="serial", plots=False,
              report=False)  # fmt: skip
    board = run_board(["classical-washout"], ["iso3888-1-dlc"], out=tmp_path,
                      executor="serial", plots=False, report=False)  # fmt: skip
    assert board.kept == 1 and board.ran == 1
    assert {a for a, *_ in _metrics(tmp_path)} == {"no-motion", "classical-washout"}
    assert "no-motion" in (tmp_path / "leaderboard.md").read_text()
    replaced = run_board(["classical-washout"], ["iso3888-1-dlc"], out=tmp_path, merge=False,
                         executor="serial", plots=False, report=False)  # fmt: skip
    assert replaced.kept == 0 and replaced.reused == 1
    assert {a for a, *_ in _metrics(tmp_path)} == {"classical-washout"}


def test_a_board_of_other_settings_is_not_merged(board_dir: Path) -> None:
    with pytest.raises(BoardError, match=r"other settings.*dt"):
        run_board(ALGORITHMS, ["iso3888-1-dlc"], out=board_dir, config=RunConfig(dt=0.024),
                  plots=False, report=False)  # fmt: skip


def _csv(path: Path, amplitude: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    t = np.arange(500) * 0.012
    rows = "\n".join(f"{ti:.3f},{amplitude * np.sin(ti):.6f},0.0" for ti in t)
    path.write_text("t,f_y,omega_x\n" + rows + "\n")
    return path


def test_files_with_one_name_get_distinct_scenario_names(tmp_path: Path) -> None:
    a = _csv(tmp_path / "a" / "drive.csv", 1.0)
    b = _csv(tmp_path / "b" / "drive.csv", 2.0)
    c = _csv(tmp_path / "c" / "other.csv", 2.0)
    names = [sc.name for sc in load_scenario_files([a, b, c])]
    assert names == ["a-drive", "b-drive", "other"]
    board = run_board(["no-motion"], load_scenario_files([a, b]), out=tmp_path / "board",
                      executor=SerialExecutor(), plots=False, report=False)  # fmt: skip
    assert sorted(r.scenario for r in board.rows) == ["a-drive", "b-drive"]
    assert all(r.seed == 0 for r in board.rows)  # two scenarios, not two seeds of one


def test_scenarios_of_one_name_are_refused(tmp_path: Path, dlc: Scenario) -> None:
    with pytest.raises(BoardError, match="two scenarios are named 'iso3888-1-dlc'"):
        run_board(["no-motion"], ["iso3888-1-dlc", dlc], out=tmp_path, plots=False, report=False)


def _cells(md: str) -> list[list[int]]:
    """Cells per row of every table in ``md``, parsed as GitHub-flavoured Markdown."""
    tokens = MarkdownIt("commonmark").enable("table").parse(md)
    tables: list[list[int]] = []
    for tok in tokens:
        if tok.type == "table_open":
            tables.append([])
        elif tok.type == "tr_open":
            tables[-1].append(0)
        elif tok.type in ("th_open", "td_open"):
            tables[-1][-1] += 1
    return tables


def test_leaderboard_md_tables_parse_with_every_cell(board_dir: Path) -> None:
    md = (board_dir / "leaderboard.md").read_text()
    # header + 2 rows, each with every column: 5 of identity, the metrics, p99
    assert _cells(md) == [[5 + len(TABLE_COLUMNS) + 1] * 3]
    assert "max \\|y\\| m" in md  # the pipe of the header is escaped, not a column break
    assert "[all-metrics.md](all-metrics.md)" in md
    tables = _cells((board_dir / "all-metrics.md").read_text())
    assert len(tables) == 2  # one metrics table per group
    for table in tables:
        assert set(table) == {4}


def test_board_files_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        run_board(["no-motion"], ["iso3888-1-dlc"], out=tmp_path, executor="serial",
                  plots=False, report=False)  # fmt: skip
    finally:
        os.umask(old)
    for path in [tmp_path / "results.json", tmp_path / "leaderboard.md",
                 *tmp_path.glob("trajectories/*.npz")]:  # fmt: skip
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path


def test_a_folder_in_use_by_another_board_is_refused(tmp_path: Path) -> None:
    from mcabench.board import board_lock

    in_use = r"in use by another mcabench run \(pid "
    with board_lock(tmp_path), pytest.raises(BoardError, match=in_use):
        run_board(["no-motion"], ["iso3888-1-dlc"], out=tmp_path, plots=False, report=False)
    assert not (tmp_path / "results.json").exists()  # the refused board wrote nothing
    board = run_board(["no-motion"], ["iso3888-1-dlc"], out=tmp_path, executor="serial",
                      plots=False, report=False)  # fmt: skip
    assert board.ran == 1  # free again once the holder is done
