"""docs/python-api.md's first example, run as a user would: saved as a script, no guard."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path


def first_python_block(page: Path) -> str:
    """The first fenced ``python`` block of a Markdown page, verbatim."""
    found = re.search(r"```python\n(.*?)```", page.read_text(), re.S)
    assert found is not None, f"{page} has no python block"
    return found.group(1)


def test_the_first_python_api_example_runs_as_a_plain_script(
    repo_root: Path, tmp_path: Path
) -> None:
    block = first_python_block(repo_root / "docs" / "python-api.md")
    assert "__main__" not in block  # the point: a script without a guard
    script = tmp_path / "script.py"
    script.write_text(block)
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    # the block prints "<ran> rows ran, <reused> reused, <failed> failed in <s> s"
    summary = re.search(r"(\d+) rows ran, (\d+) reused, (\d+) failed", done.stdout)
    assert summary is not None, done.stdout[-2000:]
    ran, reused, failed = (int(n) for n in summary.groups())
    assert ran > 0 and reused == 0 and failed == 0
    board = tmp_path / "board"
    doc = json.loads((board / "results.json").read_text())
    assert len(doc["runs"]) == ran
    assert all(run["status"] == "ok" for run in doc["runs"]), {r["status"] for r in doc["runs"]}
    assert (board / "leaderboard.md").stat().st_size > 0
    assert (board / "report.html").stat().st_size > 0
    assert (board / "plots" / "comparison.png").exists()
