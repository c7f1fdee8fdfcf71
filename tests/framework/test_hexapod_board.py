"""A board on the hexapod (``mcabench run --platform hexapod``): the legs as the workspace,
heave and yaw registered from data, the results, resume and the usage errors.

The board runs as a user runs it, in a process of its own; its rows are checked for what
the legs do to them (a breach names a leg), its metrics for the legs' fractions, its
results.json for the hexapod's record, and a second run for the reuse of every row.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mcabench import channels
from mcabench.cli import main
from mcabench.figure_runs import workspace_of
from mcabench.hexapod import default_geometry
from mcabench.hexapod_workspace import (
    HexapodWorkspace,
    register_six_dof_groups,
    six_dof_groups_document,
)
from mcabench.html_report import workspace_phrase
from mcabench.leaderboard import workspace_text
from mcabench.metrics import RUN_METRIC_NAMES, compute_metrics
from mcabench.records import RunConfig
from mcabench.results import run_config_json
from mcabench.runner import run
from mcabench.vestibular import VestibularModel

BOARD = ["--platform", "hexapod", "--algorithms", "no-motion,classical-washout,mpc",
         "--scenarios", "iso3888-1-dlc,emergency-brake", "--jobs", "1"]  # fmt: skip


def _mcabench(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MCABENCH_CACHE=str(tmp_path / "cache"))
    env.pop(channels.REGISTRY_ENV, None)  # the hexapod registers its groups itself
    return subprocess.run(
        [sys.executable, "-m", "mcabench", "run", *args], env=env, capture_output=True,
        text=True, timeout=600, check=False,
    )  # fmt: skip


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    tmp = tmp_path_factory.mktemp("hexapod")
    out = tmp / "board"
    done = _mcabench([*BOARD, "--out", str(out)], tmp)
    assert done.returncode == 0, done.stdout + done.stderr
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    return out, doc, done.stderr


def test_the_rows_end_ok_or_on_a_leg(board: tuple[Path, dict[str, Any], str]) -> None:
    _, doc, _ = board
    rows = doc["runs"]
    assert {r["algorithm"] for r in rows} == {"no-motion", "classical-washout", "mpc"}
    for r in rows:
        assert r["status"] in ("ok", "violated"), (r["algorithm"], r["scenario"], r["error"])
        m = r["metrics"]
        assert m["leg_stroke_max_fraction"] is not None and m["leg_speed_max_fraction"] >= 0
        if r["status"] == "violated":
            assert "|leg_" in r["error"], r["error"]  # the breach names a leg
            assert m["workspace_violations"] > 0
            assert m["leg_stroke_max_fraction"] > 1 or m["leg_speed_max_fraction"] > 1
        else:
            assert m["leg_stroke_max_fraction"] <= 1 and m["leg_speed_max_fraction"] <= 1
    still = [r["metrics"] for r in rows if r["algorithm"] == "no-motion"]
    moved = [r["metrics"] for r in rows if r["algorithm"] == "classical-washout"]
    for m in still:
        # 0 but for the geometry file's 0.1 mm rounding of the stroke's middle
        assert 0.0 <= m["leg_stroke_max_fraction"] < 1e-4 and m["leg_speed_max_fraction"] == 0.0
    for m in moved:
        assert m["leg_stroke_max_fraction"] > 0.1 and m["leg_speed_max_fraction"] > 0.1


def test_results_record_the_hexapod(board: tuple[Path, dict[str, Any], str]) -> None:
    out, doc, _ = board
    space = doc["settings"]["workspace"]
    assert space == HexapodWorkspace(default_geometry()).to_json()
    assert space["kind"] == "hexapod" and space["geometry"]["name"] == "driving-hexapod"
    phrase = "hexapod driving-hexapod: 6 legs, stroke 0.9648 to 1.5648 m"
    assert phrase in (out / "leaderboard.md").read_text(encoding="utf-8")
    assert phrase in (out / "report.html").read_text(encoding="utf-8")
    assert phrase in workspace_phrase(space)
    limits = workspace_of(doc)  # no per-axis lines on a hexapod's figures
    assert (limits.position_max, limits.tilt_max, limits.velocity_max) == (None, None, None)
    assert list((out / "plots").glob("*-motion.png"))


def test_plot_and_report_draw_a_hexapod_board_folder_again(
    board: tuple[Path, dict[str, Any], str], tmp_path: Path
) -> None:
    """`mcabench plot` and `report` in a fresh process, whose registry has no heave or
    yaw, draw the same figures and report as the board did (they register the groups
    from the board's results.json)."""
    import shutil

    out, _, _ = board
    again = tmp_path / "again"
    shutil.copytree(out, again)
    shutil.rmtree(again / "plots")
    (again / "report.html").unlink()
    env = dict(os.environ, MCABENCH_CACHE=str(tmp_path / "cache"))
    env.pop(channels.REGISTRY_ENV, None)
    for command in ("plot", "report"):
        done = subprocess.run(
            [sys.executable, "-m", "mcabench", command, str(again)], env=env,
            capture_output=True, text=True, timeout=600, check=False,
        )  # fmt: skip
        assert done.returncode == 0, done.stdout + done.stderr
    drawn = sorted(p.name for p in (again / "plots").glob("*.png"))
    assert drawn == sorted(p.name for p in (out / "plots").glob("*.png"))
    assert "iso3888-1-dlc-legs.png" in drawn and "iso3888-1-dlc-heave-motion.png" in drawn
    assert (again / "report.html").stat().st_size > 0


def test_the_same_board_again_reuses_its_rows(
    board: tuple[Path, dict[str, Any], str], tmp_path: Path
) -> None:
    out, doc, _ = board
    again = _mcabench([*BOARD, "--out", str(out)], tmp_path)
    assert again.returncode == 0, again.stderr
    assert f"{len(doc['runs'])} finished rows reused" in again.stdout, again.stdout
    assert "(reused)" in again.stderr
    # ... and the per-axis board is another board: it is not merged into this one
    axes = _mcabench(["--algorithms", "no-motion", "--scenarios", "iso3888-1-dlc",
                      "--out", str(out), "--jobs", "1"], tmp_path)  # fmt: skip
    assert axes.returncode == 2 and "other settings (workspace)" in axes.stderr


def test_a_malformed_geometry_file_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("name = 'rig'\nneutral_height = -1.0\n[layout]\nbase_radius = 1.0\n")
    assert main(["run", "--platform", str(rig), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"{rig}: " in err and "leg_length_min is missing" in err and "; " in err
    rig.write_text("name = [")
    assert main(["run", "--platform", str(rig), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "is not valid TOML" in err, err
    assert main(["run", "--platform", "hexapd", "--out", str(tmp_path / "o")]) == 2
    assert "unknown platform 'hexapd'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_workspace_with_a_hexapod_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    groups = set(channels.GROUPS)
    code = main(["run", "--workspace", "disc", "--platform", "hexapod", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--workspace disc applies to --platform axes only" in err
    assert set(channels.GROUPS) == groups  # refused before anything was registered


@pytest.fixture
def six_dof() -> Iterator[None]:
    register_six_dof_groups()
    try:
        yield
    finally:
        for name in ("heave", "yaw"):
            channels.unregister_group(name)


def test_heave_and_yaw_come_from_the_data_file(six_dof: None) -> None:
    heave, yaw = channels.GROUPS["heave"], channels.GROUPS["yaw"]
    assert (heave.translation, heave.tilt, heave.force, heave.rate) == ("z", None, "f_z", None)
    assert (yaw.translation, yaw.tilt, yaw.force, yaw.rate) == (None, "psi", None, "omega_z")
    assert yaw.tilt_sign == 1.0 and not yaw.gravity_tilt and not heave.gravity_tilt
    f_z, omega_z = channels.CHANNELS["f_z"], channels.CHANNELS["omega_z"]
    assert (f_z.organ, f_z.threshold, f_z.gravity_at_rest) == ("otolith", 0.28, True)
    assert omega_z.organ == "canal" and omega_z.threshold == pytest.approx(np.radians(2.6))
    assert channels.BUILTIN_GROUPS == ("longitudinal", "lateral")
    # the data file is registry_document()'s format: registered, it reads back as itself
    assert json.loads(json.dumps(channels.registry_document())) == six_dof_groups_document()
    register_six_dof_groups()  # again: the same definitions change nothing
    assert json.loads(os.environ[channels.REGISTRY_ENV]) == six_dof_groups_document()


def test_a_heave_of_another_definition_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = channels.Channel("f_z", "otolith", 0.17, "vertical specific force", True)
    channels.register_group(channels.CueingGroup("heave", "z", None, "f_z", None),
                            channels=[other])  # fmt: skip
    try:
        assert main(["run", "--platform", "hexapod", "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert "heave and yaw groups" in err and "another definition" in err
    finally:
        channels.unregister_group("heave")
    assert "yaw" not in channels.GROUPS  # the document stopped at its first defect


def test_leg_metrics_are_null_off_a_hexapod(dlc: Any) -> None:
    assert RUN_METRIC_NAMES[-2:] == ("leg_stroke_max_fraction", "leg_speed_max_fraction")
    row = run(_registry_algorithm("no-motion"), dlc, preview="none")
    assert row.metrics is not None
    assert row.metrics["leg_stroke_max_fraction"] is None
    assert row.metrics["leg_speed_max_fraction"] is None
    assert row.trajectory is not None
    on_legs = compute_metrics(row.trajectory, VestibularModel("telban2005", dlc.dt),
                              HexapodWorkspace())  # fmt: skip
    assert 0.0 <= on_legs["leg_stroke_max_fraction"] < 1e-4


def _registry_algorithm(name: str) -> Any:
    from mcabench import registry

    return registry.algorithm_class(name)()


def test_mpc_cues_a_combined_run_on_a_hexapod_one_controller_per_group() -> None:
    from mcabench.registry import scenario_generator

    pytest.importorskip("osqp")
    scenario = scenario_generator("lane-change-braking").generate(seed=0, dt=0.012)
    space = HexapodWorkspace()
    config = RunConfig(workspace=space)
    mpc = _registry_algorithm("mpc")
    row = run(mpc, scenario, preview="oracle", config=config)
    assert row.status in ("ok", "violated"), row.error
    assert mpc._joint is None and set(mpc._pair_controllers) == set(scenario.groups)
    for pair, controller in mpc._pair_controllers.items():
        told = space.for_pair(pair, moving=scenario.groups)
        assert controller._limits.y_max == told.position_max  # the box the groups share
    m = row.metrics
    assert m is not None and m["leg_stroke_max_fraction"] > 0.0
    if row.status == "violated":
        assert "|leg_" in (row.error or "") or "|v_leg_" in (row.error or "")
    assert run_config_json(config)["workspace"]["kind"] == "hexapod"
    assert workspace_text(space).startswith("hexapod driving-hexapod: 6 legs")


def test_the_default_hexapod_board_adds_country_road_and_leaves_out_the_seed_reproductions() -> (
    None
):
    from mcabench.registry import default_ids

    axes, hexapod = default_ids("scenario"), default_ids("scenario", "hexapod")
    assert "country-road" in hexapod and "country-road" not in axes
    assert set(axes) < set(hexapod)
    algorithms = set(default_ids("algorithm")) - set(default_ids("algorithm", "hexapod"))
    assert algorithms == {"ppo-paper", "ppo-preview", "ppo-sensed", "ppo-driver"}
