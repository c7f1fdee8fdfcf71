"""report.html in a real browser: headless Chromium, driven by Playwright.

Opens the report of a small board from its file:// URL and checks what a person sees: one
table row per board row, the filter and the sort, a legend click that hides a row in every
panel and shows it again, no console error, and a screenshot that is not blank.

Needs Chromium (Debian: ``apt-get install chromium``) and Playwright (the ``test`` extra);
without them the test is skipped, except under CI (``CI`` set), where it fails: .ci/run
installs both.
"""

from __future__ import annotations

import io
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pytest

from mcabench import run_board
from mcabench.html_report import PALETTE, write_report
from mcabench.results import read_results

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
INSTALL = (
    "needs headless Chromium and Playwright: `apt-get install chromium` (Debian, as root) and "
    '`pip install -c constraints.txt -e ".[test]"`'
)
ALGORITHMS = ["no-motion", "classical-washout"]
SCENARIO = "iso3888-1-dlc"


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _unavailable(reason: str) -> NoReturn:
    if os.environ.get("CI"):
        pytest.fail(f"browser test cannot run in CI: {reason}; {INSTALL}")
    pytest.skip(f"{reason}; {INSTALL}")


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("no playwright package")
    executable = _chromium()
    if executable is None:
        _unavailable("no chromium on PATH")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two algorithms, one scenario: a report that opens in a second or two."""
    out = tmp_path_factory.mktemp("board")
    run_board(
        ALGORITHMS, [SCENARIO], seeds=1, out=out, executor="serial", plots=False, report=False,
        handle_signals=False,
    )  # fmt: skip
    return write_report(out)


def _visibility(page: Any, group: str) -> list[Any]:
    return list(
        page.evaluate(
            """([id, group]) => document.getElementById(id).data
                 .filter(t => t.legendgroup === group).map(t => t.visible ?? true)""",
            [f"plot-{SCENARIO}", group],
        )
    )


def test_report_in_chromium(browser: Any, report: Path, tmp_path: Path) -> None:
    from PIL import Image

    problems: list[str] = []
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(str(e)))
    page.goto(report.as_uri())
    page.wait_for_selector("body[data-plots-ready=true]", timeout=60_000)

    # one table row per board row (one seed: a group is a row)
    doc = read_results(report.parent)
    rows = page.locator("#board tbody tr")
    assert rows.count() == len(doc["runs"]) == len(ALGORITHMS)
    algorithms = rows.evaluate_all("trs => trs.map(tr => tr.dataset.algorithm)")
    j = {r["algorithm"]: r["metrics"]["tuning_cost"] for r in doc["runs"]}
    assert algorithms == sorted(j, key=j.__getitem__)  # ranked by J
    # filter by algorithm, then back to all
    page.select_option("#filter-algorithm", "no-motion")
    assert page.locator("#board tbody tr:visible").count() == 1
    assert page.text_content("#row-count") == "1 rows"
    page.select_option("#filter-algorithm", "")
    assert page.locator("#board tbody tr:visible").count() == len(ALGORITHMS)
    # sort by J, descending on the second click
    header = page.locator("#board thead th", has_text="J").first
    header.click()
    header.click()
    assert rows.evaluate_all("trs => trs.map(tr => tr.dataset.algorithm)") == algorithms[::-1]

    # a legend click hides the row in all nine panels; a second click shows it again
    assert _visibility(page, "classical-washout") == [True] * 9
    entry = page.locator(f"#plot-{SCENARIO} .legend .traces", has_text="classical-washout")
    entry.locator(".legendtoggle").click()
    page.wait_for_function(
        """id => document.getElementById(id).data
             .filter(t => t.legendgroup === 'classical-washout')
             .every(t => t.visible === 'legendonly')""",
        arg=f"plot-{SCENARIO}",
    )
    assert _visibility(page, "classical-washout") == ["legendonly"] * 9
    assert _visibility(page, "no-motion") == [True] * 9  # the other row untouched
    entry.locator(".legendtoggle").click()
    page.wait_for_function(
        """id => document.getElementById(id).data
             .filter(t => t.legendgroup === 'classical-washout').every(t => t.visible === true)""",
        arg=f"plot-{SCENARIO}",
    )

    shot = tmp_path / "report.png"
    page.screenshot(path=str(shot), full_page=True)
    page.close()
    assert problems == []

    pixels = np.asarray(Image.open(io.BytesIO(shot.read_bytes())).convert("RGB"), dtype=float)
    assert pixels.shape[0] > 2000  # the table, the comparison and the nine panels
    assert pixels.std() > 20.0  # not blank
    # the rows' own colours were drawn: thousands of pixels of each of the first two
    for colour in PALETTE[: len(ALGORITHMS)]:
        rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)], dtype=float)
        close = np.all(np.abs(pixels - rgb) < 40, axis=-1).sum()
        assert close > 2000, colour
