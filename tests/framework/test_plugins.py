"""Entry-point plugins end to end: the example package installed for real, and a broken one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


EXAMPLE = ROOT / "examples" / "mcabench-plugin-example"


def _mcabench(args: list[str], site: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(site))
    return subprocess.run(
        [sys.executable, "-m", "mcabench", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
        check=False,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the example plugin pip-installed into it, plus a broken distribution."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [
            sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
            "--no-build-isolation", "--target", str(target), str(EXAMPLE),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )  # fmt: skip
    # A distribution whose entry point names a module that does not exist.
    dist = target / "broken_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        textwrap.dedent(
            """\
            [mcabench.algorithms]
            broken-mca = broken_plugin_missing_module:Algorithm
            """
        )
    )
    return target


def test_list_shows_the_plugin_and_reports_the_broken_one(site: Path, tmp_path: Path) -> None:
    out = _mcabench(["list"], site, tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    spring = next(line for line in lines if "spring-damper" in line)
    assert "plugin mcabench-example-plugin 0.1.0" in spring and "BROKEN" not in spring
    sweep = next(line for line in lines if "sine-sweep" in line)
    assert "BROKEN" not in sweep
    broken = next(line for line in lines if "broken-mca" in line)
    assert "BROKEN" in broken and "broken_plugin_missing_module" in broken
    assert "Traceback" not in out.stderr


def test_plugin_runs_on_the_board_and_the_broken_one_fails_its_row_only(
    site: Path, tmp_path: Path
) -> None:
    out = _mcabench(
        [
            "run", "--algorithms", "spring-damper,broken-mca,no-motion",
            "--scenarios", "sine-sweep", "--out", str(tmp_path / "board"), "--no-plots",
        ],
        site,
        tmp_path,
    )  # fmt: skip
    assert out.returncode == 1, out.stderr  # one failed row
    doc = json.loads((tmp_path / "board" / "results.json").read_text())
    rows = {r["algorithm"]: r for r in doc["runs"]}
    assert rows["spring-damper"]["status"] == "ok"
    assert rows["no-motion"]["status"] == "ok"
    assert rows["broken-mca"]["status"] == "failed"
    assert "broken_plugin_missing_module" in rows["broken-mca"]["error"]
    # The plugin reproduces half the force: it must beat standing still.
    j = {a: r["metrics"]["tuning_cost"] for a, r in rows.items() if r["metrics"]}
    assert j["spring-damper"] < j["no-motion"]


def test_check_passes_for_the_plugin(site: Path, tmp_path: Path) -> None:
    out = _mcabench(["check", "spring-damper"], site, tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    from mcabench.checks import CHECKS

    assert f"{len(CHECKS)} passed, 0 failed" in out.stdout


def test_plugin_package_own_tests_pass(site: Path, tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLE / "tests")],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "4 passed" in out.stdout
