"""The timing gate fails on an injected slowdown and passes on an unchanged tree."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mcabench.gate import (
    Runs,
    _judge,
    compare,
    export_revision,
    fast_median,
    paired_change,
    repo_root,
)

ROOT = repo_root()
SLOW_STEP = '''
    def step(self, inp: CueingInput) -> PlatformCommand:
        """Always the zero command (after a deliberate few microseconds of waste)."""
        for _ in range(400):
            pass
        return _STILL
'''


def _copy_tree(dest: Path) -> Path:
    for sub in ("mcabench", "algorithms", "scenarios", "tests/benchmarks"):
        shutil.copytree(ROOT / sub, dest / sub, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = _copy_tree(tmp_path_factory.mktemp("base"))
    slow = _copy_tree(tmp_path_factory.mktemp("slow"))
    no_motion = slow / "algorithms" / "no_motion" / "__init__.py"
    text = no_motion.read_text()
    start = text.index("    def step(")
    no_motion.write_text(text[:start] + SLOW_STEP.lstrip("\n"))
    return base, slow


def test_gate_fails_on_an_injected_slowdown(trees: tuple[Path, Path], tmp_path: Path) -> None:
    base, slow = trees
    algs = ["no-motion", "classical-washout"]
    found = compare(base, slow, pairs=2, confirmations=1, algorithms=algs, out=tmp_path)
    verdicts = {v.algorithm: v for v in found}
    assert set(verdicts) == {"no-motion", "classical-washout"}
    slowed = verdicts["no-motion"]
    assert not slowed.passed and "median" in slowed.reason
    assert slowed.change is not None and slowed.change > 1.0  # several times slower
    # The untouched algorithm is measured too (whether it passes is the next test's subject).
    assert verdicts["classical-washout"].base_median_us is not None
    assert (tmp_path / "gate.json").exists()
    # Both trees ran in one process, in alternating pairs.
    doc = json.loads((tmp_path / "pairs.json").read_text())
    order = [(b["extra_info"]["pair"], b["extra_info"]["tree"]) for b in doc["benchmarks"]
             if b["extra_info"]["alg_id"] == "no-motion"]  # fmt: skip
    assert order == [(0, "base"), (0, "head"), (1, "head"), (1, "base")]


def test_gate_passes_on_an_unchanged_tree(trees: tuple[Path, Path], tmp_path: Path) -> None:
    base, _ = trees
    verdicts = compare(base, base, pairs=2, algorithms=["no-motion", "classical-washout"],
                       out=tmp_path)  # fmt: skip
    assert [v.algorithm for v in verdicts] == ["classical-washout", "no-motion"]
    assert all(v.passed for v in verdicts), verdicts
    assert all(v.head_p99_us < 12_000 for v in verdicts)


def test_gate_holds_new_algorithms_to_the_cycle_only(tmp_path: Path) -> None:
    verdicts = compare(None, ROOT, pairs=1, algorithms=["no-motion"], out=tmp_path)
    assert len(verdicts) == 1 and verdicts[0].passed and verdicts[0].change is None


def test_export_of_a_missing_revision_is_refused(tmp_path: Path) -> None:
    assert not export_revision(ROOT, "no-such-revision-anywhere", tmp_path / "x")


def test_fast_median_ignores_a_slow_episode() -> None:
    rng = np.random.default_rng(0)
    fast = rng.normal(10e-6, 0.3e-6, 2000)
    episode = fast.copy()
    episode[300:1500] *= 2.0  # a load episode doubles most of the run
    assert fast_median([episode]) == pytest.approx(10e-6, rel=0.03)
    assert float(np.median(episode)) > 15e-6  # the plain median would call it a regression
    # A slowdown of every call shows in full.
    assert fast_median([fast * 1.3]) / fast_median([fast]) == pytest.approx(1.3, rel=0.03)


def test_fast_median_of_short_runs_and_none() -> None:
    assert fast_median([[3.0, 1.0, 2.0], [5.0]]) == 2.0  # each short run is one stretch
    with pytest.raises(ValueError):
        fast_median([[]])


def test_judge_ignores_sub_microsecond_changes_and_catches_larger_ones() -> None:
    def runs(base_s: float, head_s: float) -> Runs:
        return {"base": {"a": {0: [base_s] * 50}}, "head": {"a": {0: [head_s] * 50}}}

    judge = {"threshold": 0.25, "min_delta_us": 0.5, "cycle_s": 0.012}
    # +78% of a 0.43 us call: a fresh interpreter's state, not a regression.
    (tiny,) = _judge(runs(0.43e-6, 0.77e-6), **judge)
    assert tiny.passed and tiny.change == pytest.approx(0.77 / 0.43 - 1)
    # +30% of a 10 us step is 3 us: fails on the median.
    (real,) = _judge(runs(10e-6, 13e-6), **judge)
    assert not real.passed and real.reason == "median +30% (limit +25%)"
    # +20% of 10 us is within the threshold.
    (small,) = _judge(runs(10e-6, 12e-6), **judge)
    assert small.passed


def test_paired_change_drops_the_pairs_a_load_episode_split() -> None:
    fast, slow = [10e-6] * 50, [17e-6] * 50
    # Pairs 0-3 saw the same state in both trees; an episode slowed only the head in pair 4
    # and only the base in pair 5. The fastest runs would compare 10 us with 10 us too, but
    # with the base lucky once on a slow day they read +70%.
    base = {0: fast, 1: slow, 2: slow, 3: fast, 4: fast, 5: slow}
    head = {0: fast, 1: slow, 2: slow, 3: fast, 4: slow, 5: fast}
    assert paired_change(base, head) == pytest.approx(0.0)
    lucky_base = {k: slow for k in range(6)} | {5: fast}
    all_slow = {k: slow for k in range(6)}
    assert paired_change(lucky_base, all_slow) == pytest.approx(0.0)
    assert fast_median(list(all_slow.values())) / fast_median(list(lucky_base.values())) > 1.6
    # A real slowdown shows in every pair.
    assert paired_change(base, {k: [t * 1.3 for t in v] for k, v in base.items()}) == (
        pytest.approx(0.3)
    )
    with pytest.raises(ValueError):
        paired_change({0: fast}, {1: fast})
