"""The board folder as an attack surface: forged trajectories and scores, tampered or corrupt
results.json, file names that climb out of the folder (docs/security.md, Signed results).

One honest board (``classical-washout`` and ``no-motion`` on the DLC) is built once; each
test works on a copy of it, forges what an attacker with write access to the folder (or,
for the physics check, with the user's signing key too) would, and runs the next board, a
``verify`` or a ``plot`` into it.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mcabench
from mcabench.board import BoardError
from mcabench.cli import main
from mcabench.metrics import TIMING_METRICS, compute_metrics
from mcabench.platform import PlatformTrajectory
from mcabench.plotting import plot_board
from mcabench.registry import make_algorithm, scenario_generator
from mcabench.results import (
    file_sha256,
    physics_defect,
    read_results,
    run_name,
    safe_name,
    trajectory_path,
)
from mcabench.runner import RunConfig, RunResult, run
from mcabench.signing import (
    KEY_NAME,
    SIGNATURES_NAME,
    SigningError,
    sign_files,
    signing_key,
    verify_folder,
)
from mcabench.trajectory import Track, Trajectory
from mcabench.vestibular import VestibularModel

ALGORITHMS = ["classical-washout", "no-motion"]
SCENARIO = "iso3888-1-dlc"
CONFIG = RunConfig()
RUN_ARGS = [
    "--algorithms", ",".join(ALGORITHMS), "--scenarios", SCENARIO, "--no-plots", "--no-report",
    "--jobs", "1",
]  # fmt: skip


@pytest.fixture(scope="module")
def honest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The honest board's folder (copy it before changing anything)."""
    out = tmp_path_factory.mktemp("integrity") / "board"
    board = mcabench.run_board(
        ALGORITHMS, [SCENARIO], out=out, executor="serial", plots=False, report=False
    )
    assert board.ran == 2 and not board.failed
    return out


def _copy(honest: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "board"
    shutil.copytree(honest, folder)
    return folder


def _doc(folder: Path) -> dict[str, Any]:
    return dict(json.loads((folder / "results.json").read_text()))


def _row(doc: dict[str, Any], algorithm: str) -> dict[str, Any]:
    return next(r for r in doc["runs"] if r["algorithm"] == algorithm)


def _scores(folder: Path) -> dict[str, dict[str, Any]]:
    """Every row's metrics without the timing, by algorithm."""
    return {
        r["algorithm"]: {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS}
        for r in _doc(folder)["runs"]
    }


def _files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (the board's lock file aside)."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".mcabench.lock"
    }


def _resume(folder: Path) -> mcabench.Board:
    return mcabench.run_board(
        ALGORITHMS, [SCENARIO], out=folder, executor="serial", plots=False, report=False
    )


# -- resume checked against the physics ------------------------------------------------------


def _impossible(traj: Trajectory) -> Trajectory:
    """The attack of the escaped plugin: the platform's acceleration equal to the reference
    and its sway and tilt always 0 (no integrator gives that)."""
    t = traj.track("lateral")
    zero = np.zeros_like(t.f_v)
    platform = PlatformTrajectory(y=zero, v=zero, a=t.f_v.copy(), phi=zero, omega=zero)
    track = Track(t.f_v, t.omega_v, platform)
    return _with_track(traj, track)


def _other_reference(traj: Trajectory) -> Trajectory:
    """The platform's motion as it was, the reference replaced by the simulator's own cues:
    every error is 0."""
    t = traj.track("lateral")
    f_m, omega_m = traj.head("lateral")
    return _with_track(traj, Track(f_m.copy(), omega_m.copy(), t.platform))


def _with_track(traj: Trajectory, track: Track) -> Trajectory:
    return Trajectory(
        dt=traj.dt, tracks={"lateral": track}, latency_ns=traj.latency_ns,
        warmup_steps=traj.warmup_steps, g=traj.g, cpu_ns=traj.cpu_ns, self_ns=traj.self_ns,
    )  # fmt: skip


def _forge_with_the_key(folder: Path, algorithm: str, forge: Any) -> float:
    """Rewrite ``algorithm``'s trajectory with ``forge``, its scores as the forged file
    scores, its SHA-256, and sign both files again (a forger who read the user's key).
    Returns the forged J."""
    doc = _doc(folder)
    row = _row(doc, algorithm)
    path = trajectory_path(folder, RunResult.from_json(row))
    forged = forge(Trajectory.load(path))
    forged.save(path)
    metrics = compute_metrics(
        forged, VestibularModel(CONFIG.vestibular, CONFIG.dt), CONFIG.workspace
    )
    for name, value in metrics.items():
        if name not in TIMING_METRICS:
            row["metrics"][name] = value if value is None or np.isfinite(value) else None
    row["trajectory_sha256"] = file_sha256(path)
    (folder / "results.json").write_text(json.dumps(doc, indent=2))
    sign_files(folder, [folder / "results.json", path])
    assert verify_folder(folder).ok  # the signatures hold: only the physics can tell
    return float(row["metrics"]["tuning_cost"])


@pytest.mark.parametrize(
    ("forge", "reason"),
    [
        (
            _impossible,
            "its lateral platform y is not what its commands give (from step {first} on)",
        ),
        (_other_reference, "its lateral reference is not the scenario's"),
    ],
)
def test_a_forged_trajectory_that_the_platform_cannot_produce_is_not_reused(
    honest: Path, tmp_path: Path, forge: Any, reason: str
) -> None:
    folder = _copy(honest, tmp_path)
    before = _scores(honest)
    forged_j = _forge_with_the_key(folder, "classical-washout", forge)
    assert forged_j < 0.5 * before["classical-washout"]["tuning_cost"]  # what it would gain
    board = _resume(folder)
    assert (board.ran, board.reused) == (1, 1)  # no-motion reused, the forged row run again
    assert len(board.notes) == 1, board.notes
    assert board.notes[0].startswith(f"classical-washout on {SCENARIO} seed 0 preview none: ")
    first = int(np.flatnonzero(scenario_generator(SCENARIO).generate(seed=0, dt=CONFIG.dt).f_v)[0])
    assert reason.format(first=first) in board.notes[0], board.notes[0]  # where y leaves 0
    assert _scores(folder) == before
    assert verify_folder(folder).ok


def test_honest_rows_follow_from_their_commands_bit_for_bit(honest: Path) -> None:
    """The board's rows (commands from the algorithm's process) and the in-process runner's
    on a combined scenario (two pairs, one platform each) replay to the last bit."""
    dlc = scenario_generator(SCENARIO).generate(seed=0, dt=CONFIG.dt)
    for run_doc in _doc(honest)["runs"]:
        traj = Trajectory.load(trajectory_path(honest, RunResult.from_json(run_doc)))
        assert physics_defect(traj, dlc, CONFIG) is None
    combined = scenario_generator("lane-change-braking").generate(seed=1, dt=CONFIG.dt)
    row = run(make_algorithm("classical-washout"), combined, config=CONFIG)
    assert row.trajectory is not None and row.trajectory.axis_pairs == combined.axis_pairs
    assert physics_defect(row.trajectory, combined, CONFIG) is None
    # one command changed by one part in 1e12 is one changed trajectory
    row.trajectory.track("longitudinal").platform.a[300] *= 1 + 1e-12
    why = physics_defect(row.trajectory, combined, CONFIG)
    assert why == "its longitudinal platform v is not what its commands give (from step 300 on)"


def test_an_untouched_board_is_reused_whole(honest: Path, tmp_path: Path) -> None:
    folder = _copy(honest, tmp_path)
    board = _resume(folder)
    assert (board.ran, board.reused, board.notes) == (0, 2, [])
    assert _scores(folder) == _scores(honest)


# -- signed results ----------------------------------------------------------------------------


def test_verify_counts_the_signed_files(honest: Path, capsys: Any) -> None:
    assert main(["verify", str(honest)]) == 0
    assert capsys.readouterr().out.strip() == "3 files verified"  # results.json, 2 trajectories


def test_a_tampered_trajectory_fails_verify_and_is_not_reused(
    honest: Path, tmp_path: Path, capsys: Any
) -> None:
    folder = _copy(honest, tmp_path)
    npz = folder / "trajectories" / f"no-motion__{SCENARIO}__seed0__none.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0x01
    npz.write_bytes(bytes(data))
    assert main(["verify", str(folder)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert (
        err[0]
        == f"{npz}: its signature does not match its bytes (changed after the board wrote it)"
    )
    assert err[1] == "1 of 3 files failed; 2 verified"
    assert main(["run", *RUN_ARGS, "--out", str(folder)]) == 0
    err = capsys.readouterr().err
    assert (
        f"mcabench: no-motion on {SCENARIO} seed 0 preview none: not reused, its trajectory "
        "file: its signature does not match its bytes" in err
    ), err
    assert f"no-motion on {SCENARIO} seed 0 preview none: ok, J 0.5447\n" in err  # run again
    assert "classical-washout on iso3888-1-dlc seed 0 preview none: ok, J 0.2878 (reused)" in err
    assert _scores(folder) == _scores(honest)
    assert main(["verify", str(folder)]) == 0


def test_a_tampered_results_json_fails_verify_and_is_refused(
    honest: Path, tmp_path: Path, capsys: Any
) -> None:
    folder = _copy(honest, tmp_path)
    doc = _doc(folder)
    _row(doc, "classical-washout")["metrics"]["tuning_cost"] = 1e-4
    (folder / "results.json").write_text(json.dumps(doc, indent=2))
    assert main(["verify", str(folder)]) == 1
    err = capsys.readouterr().err
    assert f"{folder / 'results.json'}: its signature does not match its bytes" in err
    files = _files(folder)
    assert main(["run", *RUN_ARGS, "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"mcabench: {folder / 'results.json'}: its signature does not match its bytes (changed "
        "after the board wrote it); nothing was written (--replace starts afresh)"
    )
    assert _files(folder) == files


def test_an_unsigned_board_is_refused(honest: Path, tmp_path: Path, capsys: Any) -> None:
    """Removing signatures.json does not make a forged results.json acceptable."""
    folder = _copy(honest, tmp_path)
    (folder / SIGNATURES_NAME).unlink()
    files = _files(folder)
    assert main(["verify", str(folder)]) == 1
    assert "results.json: not signed (the folder has no signatures.json)" in capsys.readouterr().err
    assert main(["run", *RUN_ARGS, "--out", str(folder)]) == 2
    assert "not signed" in capsys.readouterr().err
    assert _files(folder) == files


def test_the_key_is_private_and_outside_what_algorithms_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = tmp_path / "config"
    monkeypatch.setenv("MCABENCH_CONFIG", str(config))
    key = signing_key()
    assert len(key) == 32 and signing_key() == key  # made once, then read
    assert stat.S_IMODE((config / KEY_NAME).stat().st_mode) == 0o600
    assert stat.S_IMODE(config.stat().st_mode) == 0o700
    os.chmod(config / KEY_NAME, 0o644)
    with pytest.raises(SigningError, match="others may read the signing key"):
        signing_key()
    monkeypatch.setenv("MCABENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("MCABENCH_CONFIG", str(tmp_path / "cache" / "config"))
    with pytest.raises(SigningError, match="which algorithms may read"):
        signing_key()


def test_a_board_signed_with_another_key_is_refused(
    honest: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _copy(honest, tmp_path)
    monkeypatch.setenv("MCABENCH_CONFIG", str(tmp_path / "someone-else"))
    found = verify_folder(folder)
    assert found.verified == [] and len(found.bad) == 3
    assert set(found.bad.values()) == {
        "signed with another key (another user's or machine's), not this user's"
    }
    with pytest.raises(BoardError, match="signed with another key"):
        _resume(folder)


# -- bad board folders -------------------------------------------------------------------------


def _missing_key(text: str) -> str:
    doc = json.loads(text)
    del doc["runs"][1]["status"]
    return json.dumps(doc, indent=2)


def _stray_row(text: str) -> str:
    doc = json.loads(text)
    doc["runs"].insert(1, 42)
    return json.dumps(doc, indent=2)


@pytest.mark.parametrize(
    ("corrupt", "defect"),
    [
        (_missing_key, "runs[1] has no 'status'"),
        (_stray_row, "runs[1] is 42, not an object"),
        (lambda text: text + "42\n", "does not parse (Extra data at line"),
        (lambda text: text[: len(text) // 2], "ends early ("),
    ],
    ids=["row-missing-a-key", "stray-42-row", "stray-42-after", "truncated"],
)
def test_a_corrupt_results_json_is_refused_and_kept(
    honest: Path, tmp_path: Path, capsys: Any, corrupt: Any, defect: str
) -> None:
    folder = _copy(honest, tmp_path)
    path = folder / "results.json"
    path.write_text(corrupt(path.read_text()))
    sign_files(folder, [path])  # even signed: what does not hold the schema is not read
    files = _files(folder)
    assert main(["run", *RUN_ARGS, "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"mcabench: {path}: {defect}"), err
    assert err.endswith("nothing was written (--replace starts afresh)"), err
    assert _files(folder) == files  # byte-equal, nothing else written either


def test_replace_starts_afresh_over_a_corrupt_board(
    honest: Path, tmp_path: Path, capsys: Any
) -> None:
    folder = _copy(honest, tmp_path)
    path = folder / "results.json"
    path.write_text(path.read_text()[:100])
    stale = folder / "trajectories" / f"gone__{SCENARIO}__seed0__none.npz"
    stale.write_bytes(b"a row of the board replaced")  # unsigned, named by no row
    assert main(["run", *RUN_ARGS, "--out", str(folder), "--replace"]) == 0
    assert "(reused)" not in capsys.readouterr().err  # both rows ran again
    assert _scores(folder) == _scores(honest)
    assert main(["verify", str(folder)]) == 0
    assert capsys.readouterr().out.strip() == "3 files verified"


# -- file names from results.json -------------------------------------------------------------


def test_names_from_a_board_become_safe_file_names() -> None:
    for name in ("classical-washout", SCENARIO, "classical-washout+mpc", "seed3", "whole-run",
                 "a-drive", "lane-change-random", "classical-washout[hp_wn=0.8,k_hp=-0.5]",
                 "no-motion@held-out"):  # fmt: skip
        assert safe_name(name) == name  # every id and file stem keeps its file name
    unsafe = ["../../../x", "a/b", "..", ".", "a\0b", "a\nb", "x" * 300, ".hidden", "", "a\\b"]
    made = [safe_name(n) for n in unsafe]
    assert len(set(made)) == len(unsafe)
    for m in made:
        assert m and not m.startswith(".") and len(m) <= 100
        assert all(c.isalnum() or c in "._+=@,[]-" for c in m), m
    assert "/" not in run_name("../a", "../../../x", 0, "none")


def test_plot_writes_only_inside_the_board_folder(honest: Path, tmp_path: Path) -> None:
    """A row whose scenario is ``../../../x``, its trajectory where the old naming would
    look for it (it climbs out of trajectories/) and where the safe naming does."""
    root = tmp_path / "a" / "b" / "c"
    folder = root / "board"
    shutil.copytree(honest, folder)
    doc = _doc(folder)
    row = _row(doc, "classical-washout")
    npz = trajectory_path(folder, RunResult.from_json(row)).read_bytes()
    row["scenario"] = "../../../x"
    (folder / "results.json").write_text(json.dumps(doc, indent=2))
    (folder / "trajectories" / "classical-washout__..").mkdir()
    (folder / "x__seed0__none.npz").write_bytes(npz)  # where the raw name leads
    trajectory_path(folder, RunResult.from_json(row)).write_bytes(npz)
    outside = {p for p in tmp_path.rglob("*") if folder not in (p, *p.parents)}
    written = plot_board(folder, jobs=1)
    assert {p for p in tmp_path.rglob("*") if folder not in (p, *p.parents)} == outside
    assert written and all(folder.resolve() in p.resolve().parents for p in written)
    crafted = f"{safe_name('../../../x')}-sensed.png"
    assert (folder / "plots" / crafted).is_file()
    assert read_results(folder)["runs"]  # the crafted file holds the schema: it was drawn


def test_a_link_planted_in_the_board_folder_carries_no_write_out(
    honest: Path, tmp_path: Path
) -> None:
    folder = _copy(honest, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (folder / "plots").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(PermissionError, match="lies outside the board folder"):
        plot_board(folder, jobs=1)
    assert list(elsewhere.iterdir()) == []
