"""The docs a newcomer reads agree with the code: sample output, plugin guide, links."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [*sorted((ROOT / "docs").rglob("*.md")), ROOT / "README.md"]


def test_the_quickstart_sample_table_has_todays_columns_and_rows() -> None:
    from mcabench.leaderboard import TABLE_COLUMNS
    from mcabench.registry import default_ids

    text = (ROOT / "docs" / "quickstart.md").read_text(encoding="utf-8")
    header = next(line for line in text.splitlines() if line.strip().startswith("scenario "))
    columns = re.split(r"\s{2,}", header.strip())
    # The sample has longitudinal rows: the position column then names both axes.
    assert columns == [
        "scenario", "algorithm", "preview", "seeds", "status",
        *(h.replace("|y|", "|x|, |y|") for _, h, _ in TABLE_COLUMNS), "p99 us",
    ]  # fmt: skip
    rows = [line.split()[:2] for line in text.splitlines() if line.startswith("    iso3888-1-dlc")]
    assert {alg for _, alg in rows} == set(default_ids("algorithm"))


def test_the_plugin_guide_says_what_a_plugin_author_needs() -> None:
    from mcabench.checks import CheckResult
    from mcabench.types import PlatformState

    text = " ".join((ROOT / "docs" / "plugins.md").read_text(encoding="utf-8").split())
    assert "first line of the class docstring" in text  # the `mcabench list` description
    assert "install the package again" in text  # changed entry points
    assert "offline_commands" in text
    for field in dataclasses.fields(PlatformState):
        assert f"`{field.name}`" in text, field.name
    for unit in ("in m,", "m/s", "rad/s"):
        assert unit in text, unit
    for field in dataclasses.fields(CheckResult):
        assert f"`{field.name}`" in text, field.name


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_name_no_file_outside_the_repository_and_link_to_files_that_exist(doc: Path) -> None:
    text = doc.read_text(encoding="utf-8")
    assert "REFERENCE.md" not in text and "DESIGN.md" not in text
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        assert (doc.parent / target).exists(), f"{doc.name} links to missing {target}"


def test_list_descriptions_point_to_no_file_outside_the_repository(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from mcabench.cli import main

    assert main(["list"]) == 0
    assert "REFERENCE.md" not in capsys.readouterr().out
