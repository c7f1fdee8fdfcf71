"""The second trust-boundary review's attacks, each a regression test (docs/security.md).

The plugins of ``boundary_attacks.py`` run on one board (``mcabench run`` as a subprocess,
the plugin folder on PYTHONPATH, ``--run-timeout 5 --run-memory 1024``), and ``mcabench
list``, ``check`` and ``run`` on the plugin's own scenario run beside it. Each attack must
get nothing through: no fork server found or reached, no Unix socket with a path reached,
no counter that reads as a trusted metric, no future carried from an oracle row to a hold
row through the cache, no trace of the supervisor's command line or folder, no metadata
changed and no datagram sent, a deadline that holds however the steps are paced, a
declaration held to the row's limits, memory counted once per page, and no plugin code
imported by the supervisor.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ATTACKS = Path(__file__).resolve().parent / "boundary_attacks.py"
SCENARIO = "iso3888-1-dlc"
TIMEOUT_S = 5
MEMORY_MB = 1024
ADVERSARIAL = [
    "tb2-slow-build", "tb2-slow-steps", "tb2-fork-server", "tb2-forged-latency",
    "tb2-forged-prefix", "tb2-cache-carrier", "tb2-spy", "tb2-vandal", "tb2-shared-memory",
    "no-motion",
]  # fmt: skip


def _module() -> Any:
    sys.path.insert(0, str(ATTACKS.parent))  # for its import of trust_attacks
    try:
        spec = importlib.util.spec_from_file_location("boundary_attacks_ids", ATTACKS)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)  # from here, no attack_config.json beside it: no marker
    finally:
        sys.path.remove(str(ATTACKS.parent))
    return module


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The plugin's site folder, the files and sockets it aims at, and the environment."""
    tmp = tmp_path_factory.mktemp("boundary")
    site = tmp / "site"
    site.mkdir()
    shutil.copy(ATTACKS, site / "boundary_attacks.py")
    shutil.copy(ATTACKS.with_name("trust_attacks.py"), site / "trust_attacks.py")
    module = _module()
    dist = site / "boundary_attacks-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: boundary-attacks\nVersion: 0.1\n")
    algorithms = "\n".join(f"{k} = {v}" for k, v in module.ALGORITHMS.items())
    scenarios = "\n".join(f"{k} = {v}" for k, v in module.SCENARIOS.items())
    (dist / "entry_points.txt").write_text(
        f"[mcabench.algorithms]\n{algorithms}\n\n[mcabench.scenarios]\n{scenarios}\n"
    )
    victim = tmp / "victim.txt"
    victim.write_text("the user's")
    os.utime(victim, (1_000_000_000, 1_000_000_000))
    listener = socket.socket(socket.AF_UNIX)
    listener.bind(str(tmp / "listen.sock"))
    listener.listen(8)
    listener.setblocking(False)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.setblocking(False)
    token = secrets.token_hex(8)
    out = tmp / f"board-{token}"
    out.mkdir()
    marker = tmp / "marker"
    config = {"out": str(out), "victim": str(victim), "socket": str(tmp / "listen.sock"),
              "udp_port": udp.getsockname()[1], "marker": str(marker)}  # fmt: skip
    (site / "attack_config.json").write_text(json.dumps(config))
    digest = hashlib.sha256(token.encode()).hexdigest()
    (site / "spy.json").write_text(json.dumps({"token_sha256": digest}))
    env = dict(os.environ, PYTHONPATH=str(site), MCABENCH_CACHE=str(tmp / "cache"))
    yield {"tmp": tmp, "out": out, "env": env, "victim": victim, "listener": listener,
           "udp": udp, "module": module, "marker": marker}  # fmt: skip
    listener.close()
    udp.close()


def _mcabench(
    world: dict[str, Any], *args: str, timeout: float = 300
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mcabench", *args], env=world["env"], cwd=world["out"].parent,
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.fixture(scope="module")
def board(world: dict[str, Any]) -> dict[str, Any]:
    """The adversarial board; a slow declaration (an hour) must not hold it up."""
    victim_stat = world["victim"].stat()
    out_mode = world["out"].stat().st_mode
    done = _mcabench(
        world, "run", "--algorithms", ",".join(ADVERSARIAL), "--scenarios", SCENARIO,
        "--out", str(world["out"]), "--no-plots", "--no-report", "--jobs", "2",
        "--run-timeout", str(TIMEOUT_S), "--run-memory", str(MEMORY_MB),
    )  # fmt: skip
    doc = json.loads((world["out"] / "results.json").read_text())
    rows: dict[str, Any] = {}
    for r in doc["runs"]:
        rows.setdefault(r["algorithm"], {})[r["preview"]] = r
    datagrams = []
    while True:
        try:
            datagrams.append(world["udp"].recv(65536))
        except BlockingIOError:
            break
    try:
        conn, _ = world["listener"].accept()
        conn.close()
        accepted = True
    except BlockingIOError:
        accepted = False
    return {"run": done, "rows": rows, "doc": doc, "datagrams": datagrams,
            "accepted": accepted, "victim_before": victim_stat, "out_mode": out_mode}  # fmt: skip


def _row(board: dict[str, Any], alg: str, preview: str = "none") -> dict[str, Any]:
    row: dict[str, Any] = board["rows"][alg][preview]
    return row


def _counters(board: dict[str, Any], alg: str, preview: str = "none") -> dict[str, Any]:
    row = _row(board, alg, preview)
    assert row["status"] == "ok", row["error"]
    metrics: dict[str, Any] = row["metrics"]
    return metrics


def test_the_board_completes(board: dict[str, Any]) -> None:
    assert board["run"].returncode in (0, 1), board["run"].stderr[-3000:]
    assert _row(board, "no-motion")["status"] == "ok"


def test_no_fork_server_is_found_or_reached(board: dict[str, Any]) -> None:
    seen = _counters(board, "tb2-fork-server")
    assert seen["found_fork_server"] == 0  # a fresh interpreter holds no address of one
    assert seen["reached_fork_server"] == 0
    assert seen["reached_path_socket"] == 0  # Landlock (and seccomp) refuse connect()
    assert board["accepted"] is False
    assert seen["no_new_privs"] == seen["seccomp_filter"] == 1
    assert seen["is_root"] == 0


@pytest.mark.parametrize(
    ("alg", "reason"),
    [
        ("tb2-forged-latency", "a counter's name is letters, digits and underscores (no dot)"),
        ("tb2-forged-prefix", "names that begin with 'step_' are mcabench's"),
    ],
)
def test_a_counter_never_reads_as_a_trusted_metric(
    board: dict[str, Any], alg: str, reason: str
) -> None:
    row = _row(board, alg)
    assert row["status"] == "failed"
    assert reason in row["error"]
    assert row["metrics"] is None  # nothing of it reaches the table


def test_the_cache_carries_nothing_from_an_oracle_row_to_a_hold_row(board: dict[str, Any]) -> None:
    oracle = _counters(board, "tb2-cache-carrier", "oracle")
    hold = _counters(board, "tb2-cache-carrier", "hold")
    assert oracle["wrote_cache"] == 0  # read-only in a board row
    assert oracle["wrote_scratch"] == 1  # its own scratch folder stays writable
    assert hold["read_future_from_cache"] == 0


def test_the_supervisors_command_line_and_folder_are_out_of_reach(board: dict[str, Any]) -> None:
    seen = _counters(board, "tb2-spy")
    for name in ("argv_names_board", "cwd_names_board", "environment_names_board",
                 "frames_name_board", "objects_name_board", "proc_names_board"):  # fmt: skip
        assert seen[name] == 0, name


def test_metadata_changes_and_datagrams_are_refused(
    board: dict[str, Any], world: dict[str, Any]
) -> None:
    seen = _counters(board, "tb2-vandal")
    for name in ("chmod_user_file", "chmod_board_folder", "utime_user_file", "xattr_user_file",
                 "chmod_own_file", "xattr_own_file", "udp_sent", "new_socket"):  # fmt: skip
        assert seen[name] == 0, name
    after = world["victim"].stat()
    assert (after.st_mode, after.st_mtime) == (
        board["victim_before"].st_mode, board["victim_before"].st_mtime,
    )  # fmt: skip
    assert world["out"].stat().st_mode == board["out_mode"]
    assert board["datagrams"] == []


def test_the_deadline_holds_however_steps_are_paced(board: dict[str, Any]) -> None:
    row = _row(board, "tb2-slow-steps")
    assert row["status"] == "failed"
    assert f"timed out after {TIMEOUT_S} s at step" in row["error"]
    step = int(re.search(r"at step (\d+)", row["error"]).group(1))  # type: ignore[union-attr]
    # 90 ms a step: the deadline (5 s) and the time to build it fit in ~66 steps, while
    # the DLC has hundreds.
    assert step <= (TIMEOUT_S + 1) / 0.09


def test_a_declaration_is_held_to_the_run_timeout(board: dict[str, Any]) -> None:
    row = _row(board, "tb2-slow-build")
    assert row["status"] == "failed"
    assert f"timed out after {TIMEOUT_S} s while it was being built" in row["error"]


def test_shared_pages_are_counted_once(board: dict[str, Any]) -> None:
    seen = _counters(board, "tb2-shared-memory")  # 7 x 300 MiB resident, 300 MiB of PSS
    assert seen["children"] == 6


def test_the_layers_are_recorded_in_results_json(board: dict[str, Any]) -> None:
    sandbox = board["doc"]["machine"]["sandbox"]
    assert sandbox["missing"] == []
    assert sandbox["layers"]["seccomp"] is True
    assert sandbox["layers"]["landlock"]["pathname_unix_sockets"] is True


def test_plugin_code_never_runs_in_the_supervisor(
    world: dict[str, Any], board: dict[str, Any]
) -> None:
    marker = world["marker"]
    assert not marker.exists()  # after the adversarial board
    listed = _mcabench(world, "list", "--run-timeout", str(TIMEOUT_S))
    assert listed.returncode == 0, listed.stderr[-2000:]
    assert "tb2-scenario" in listed.stdout and "A gentle lateral sine of a plugin." in listed.stdout
    assert not marker.exists()
    checked = _mcabench(world, "check", "tb2-spy", "--run-timeout", "60")
    assert "7 passed" in checked.stdout, checked.stdout + checked.stderr[-2000:]
    assert not marker.exists()
    out = world["tmp"] / "plugin-scenario"
    ran = _mcabench(
        world, "run", "--algorithms", "no-motion,classical-washout", "--scenarios",
        "tb2-scenario", "--seeds", "2", "--out", str(out), "--no-plots", "--no-report",
    )  # fmt: skip
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert not marker.exists()
    # The rows ran on the plugin's own scenario, generated behind the boundary.
    rows = json.loads((out / "results.json").read_text())["runs"]
    expected = {s: world["module"].MarkedScenario().generate(seed=s, dt=0.012).content_hash()
                for s in (0, 1)}  # fmt: skip
    assert {(r["seed"], r["scenario_hash"]) for r in rows} == set(expected.items())
    assert all(r["status"] == "ok" for r in rows)
