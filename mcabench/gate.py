"""The timing-regression gate: ``step()`` times of this tree against a base revision.

Both trees are timed by pytest-benchmark in one process (:mod:`mcabench._gate_suite`, which
imports each tree's mcabench on its own), on this tree's ``step_case`` of
tests/benchmarks/test_step_latency.py. Per algorithm the two trees alternate in *pairs* of
short runs (base first in even pairs, head first in odd ones), each run on a fresh instance
at fresh heap addresses. On a shared virtual machine identical code reads up to 1.7x apart
from three causes, each handled here: load episodes of seconds (the two trees' runs of one
algorithm lie within a second of each other), the addresses a step's data lands on (a fresh
instance per run, after random allocations), and an interpreter's own layout (a failing
algorithm is measured again in fresh processes).

Each run is read as its *fast median*: its rounds, in time order, are cut into stretches of
consecutive rounds (``WINDOWS`` per run, at least ``MIN_WINDOW`` rounds each) and the
smallest stretch median counts, since load only ever adds time. The change of an algorithm
is the median over its pairs of head / base (:func:`paired_change`). The gate fails when

- that change exceeds ``threshold`` (default 25%) and the head's fastest run is slower
  than the base's by more than ``min_delta_us`` (default 0.5 us: below that a difference
  is the state of an interpreter, not the code; ``no-motion``'s 0.4 us call read 0.43 and
  0.77 us in two trees with the same source), or
- the head's p99 over all its rounds exceeds the platform cycle (12 ms).

An algorithm the base does not have is only held to the cycle. The benchmark JSON files and
a ``gate.json`` summary go to ``.benchmarks/gate/`` (not committed).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

BENCH_FILE = Path("tests") / "benchmarks" / "test_step_latency.py"
WINDOWS = 20
"""Stretches per benchmark run (``RUN_TIME_S`` of rounds: about 5 ms each)."""
MIN_WINDOW = 25
"""Fewest rounds in one stretch, so that its median is not one lucky call."""
RUN_TIME_S = 0.1
"""Timing of one algorithm in one tree, per pair (pytest-benchmark's ``max_time``)."""
CONFIRMATIONS = 3
"""Fresh processes that measure a failing algorithm again: a safeguard against an
interpreter's own layout (where its modules' code and constants lie), which lasts for the
whole process, so a verdict stands only when it holds over fresh ones too."""
WARMUP_CALLS = 500
"""Untimed calls of a fresh instance before its run (its first calls fill caches)."""


def fast_median(runs: list[list[float]]) -> float:
    """The smallest median of a stretch of consecutive rounds, over all runs (s).

    ``runs`` holds each benchmark run's per-round times in the order they were taken. A run
    shorter than ``MIN_WINDOW`` rounds counts as one stretch.
    """
    best = np.inf
    for data in runs:
        d = np.asarray(data, dtype=float)
        if d.size == 0:
            continue
        width = max(MIN_WINDOW, d.size // WINDOWS)
        starts = range(0, max(d.size - width, 0) + 1, width)
        best = min(best, min(float(np.median(d[i : i + width])) for i in starts))
    if not np.isfinite(best):
        raise ValueError("no rounds to judge")
    return best


@dataclass(frozen=True)
class Verdict:
    """The gate's finding for one algorithm (times in us; base None when it is new)."""

    algorithm: str
    base_median_us: float | None
    head_median_us: float
    head_p99_us: float
    change: float | None
    passed: bool
    reason: str


def repo_root() -> Path:
    """The source tree this mcabench runs from."""
    return Path(__file__).resolve().parent.parent


def export_revision(repo: Path, rev: str, dest: Path) -> bool:
    """Write the files of ``rev`` into ``dest``; False when ``rev`` does not exist."""
    ok = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        capture_output=True, check=False,
    ).returncode == 0  # fmt: skip
    if not ok:
        return False
    archive = dest.parent / f"{dest.name}.tar"
    with open(archive, "wb") as fh:
        subprocess.run(["git", "-C", str(repo), "archive", rev], stdout=fh, check=True)
    dest.mkdir(parents=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")
    archive.unlink()
    return True


def _shim(tree: Path, dest: Path) -> Path:
    """An importable layout of ``tree``: mcabench/ with algorithms/ and scenarios/ inside,
    as an installed wheel has it, so that PYTHONPATH=dest imports this tree's code only."""
    pkg = dest / "mcabench"
    shutil.copytree(tree / "mcabench", pkg)
    for sub in ("algorithms", "scenarios"):
        target = pkg / sub
        if target.exists():
            shutil.rmtree(target)
        target.symlink_to((tree / sub).resolve(), target_is_directory=True)
    return dest


SUITE = Path(__file__).with_name("_gate_suite.py")
"""The paired benchmark both trees run in (copied into the work folder, run by pytest)."""


def _bench_pairs(
    trees: dict[str, Path],
    bench_file: Path,
    json_out: Path,
    *,
    algorithms: list[str] | None,
    pairs: int,
    first_pair: int,
    work: Path,
) -> None:
    suite = work / "test_gate_pairs.py"
    shutil.copyfile(SUITE, suite)
    job = {
        "trees": {name: str(shim) for name, shim in trees.items()},
        "bench_file": str(bench_file),
        "algorithms": algorithms,
        "pairs": pairs,
        "first_pair": first_pair,
    }
    cmd = [
        sys.executable, "-m", "pytest", str(suite), "-q", "-p", "no:cacheprovider",
        "-p", "no:xdist", "-o", "addopts=", "--rootdir", str(work), "--benchmark-enable",
        f"--benchmark-max-time={RUN_TIME_S}", "--benchmark-warmup=on",
        f"--benchmark-warmup-iterations={WARMUP_CALLS}",
        "--benchmark-save-data", f"--benchmark-json={json_out}",
    ]  # fmt: skip
    # Neither tree on the path: the suite imports each one itself. Nor the variables of a
    # pytest that runs the gate (a worker's would make pytest-benchmark switch itself off).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH" and not k.startswith("PYTEST_")}
    env.update(MCABENCH_GATE=json.dumps(job), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0 and not json_out.exists():
        tail = (proc.stdout + proc.stderr)[-2000:]
        raise RuntimeError(f"the gate's benchmark did not run (exit {proc.returncode}):\n{tail}")


Runs = dict[str, dict[str, dict[int, list[float]]]]
"""tree -> algorithm -> pair index -> per-round times (s)."""


def _read(json_path: Path, runs: Runs) -> None:
    """Add the per-round times of one benchmark JSON to ``runs``."""
    try:
        doc = json.loads(json_path.read_text())
    except (OSError, ValueError):
        return
    for b in doc.get("benchmarks", []):
        info = b.get("extra_info", {})
        if {"alg_id", "pair", "tree"} <= info.keys():
            by_pair = runs.setdefault(info["tree"], {}).setdefault(info["alg_id"], {})
            by_pair[info["pair"]] = b["stats"]["data"]


def paired_change(base: dict[int, list[float]], head: dict[int, list[float]]) -> float:
    """Median over the pairs of head / base fast median, minus one.

    The two runs of a pair lie within a second of each other, so a load episode that slows
    one slows the other as well, and the median drops the pairs an episode split. (The
    fastest run of each tree is no guide on a busy day: one lucky run of a tree counts as
    its speed while the other tree had none.)"""
    shared = sorted(base.keys() & head.keys())
    if not shared:
        raise ValueError("no pair has both trees")
    return float(np.median([fast_median([head[k]]) / fast_median([base[k]]) for k in shared])) - 1


def _judge(
    runs: Runs,
    *,
    threshold: float,
    min_delta_us: float,
    cycle_s: float,
) -> list[Verdict]:
    verdicts = []
    for alg, head_pairs in sorted(runs.get("head", {}).items()):
        head_rounds = list(head_pairs.values())
        head_med = fast_median(head_rounds) * 1e6
        head_p99 = float(np.percentile(np.concatenate(head_rounds), 99)) * 1e6
        base_pairs = runs.get("base", {}).get(alg)
        base_med = fast_median(list(base_pairs.values())) * 1e6 if base_pairs else None
        change = paired_change(base_pairs, head_pairs) if base_pairs else None
        reasons = []
        if head_p99 > cycle_s * 1e6:
            reasons.append(f"p99 {head_p99:.1f} us exceeds the {cycle_s * 1e3:g} ms cycle")
        if (
            change is not None
            and base_med is not None
            and change > threshold
            and head_med - base_med > min_delta_us
        ):
            reasons.append(f"median {change:+.0%} (limit +{threshold:.0%})")
        verdicts.append(
            Verdict(
                algorithm=alg,
                base_median_us=base_med,
                head_median_us=head_med,
                head_p99_us=head_p99,
                change=change,
                passed=not reasons,
                reason="; ".join(reasons)
                or ("new: no base to compare" if base_med is None else "ok"),
            )
        )
    return verdicts


def compare(
    base_tree: Path | None,
    head_tree: Path,
    *,
    pairs: int = 6,
    confirmations: int = CONFIRMATIONS,
    threshold: float = 0.25,
    min_delta_us: float = 0.5,
    cycle_s: float = 0.012,
    algorithms: list[str] | None = None,
    out: Path | None = None,
) -> list[Verdict]:
    """Benchmark both trees in pairs and judge every algorithm the head has.

    An algorithm whose change fails is measured again in ``confirmations`` fresh processes
    of ``pairs`` pairs each, and the median over all its pairs counts: a real slowdown
    fails them too.
    """
    out = out or head_tree / ".benchmarks" / "gate"
    out.mkdir(parents=True, exist_ok=True)
    for old in [*out.glob("pairs.json"), *out.glob("confirmation*.json")]:
        old.unlink()  # a previous gate's files would read as this one's
    bench_file = head_tree / BENCH_FILE
    runs: Runs = {}
    judge = {"threshold": threshold, "min_delta_us": min_delta_us, "cycle_s": cycle_s}
    with tempfile.TemporaryDirectory(prefix="mcabench-gate-") as tmp:
        work = Path(tmp)
        trees = {"head": _shim(head_tree, work / "shim-head")}
        if base_tree is not None:
            trees["base"] = _shim(base_tree, work / "shim-base")

        def measure(name: str, first: int, selected: list[str] | None) -> None:
            path = out / f"{name}.json"
            _bench_pairs(
                trees, bench_file, path, algorithms=selected, pairs=pairs,
                first_pair=first, work=work,
            )  # fmt: skip
            _read(path, runs)

        measure("pairs", 0, algorithms)
        slower = [
            v.algorithm for v in _judge(runs, **judge) if not v.passed and "median" in v.reason
        ]
        for i in range(confirmations if slower else 0):
            measure(f"confirmation{i + 1}", (i + 1) * pairs, slower)
    verdicts = _judge(runs, **judge)
    (out / "gate.json").write_text(json.dumps([asdict(v) for v in verdicts], indent=2) + "\n")
    return verdicts


def format_verdicts(verdicts: list[Verdict]) -> str:
    """The gate's table."""
    head = f"{'algorithm':<28}{'base p50 us':>12}{'head p50 us':>12}{'change':>9}{'p99 us':>10}"
    lines = [head + "  verdict"]
    for v in verdicts:
        base = "-" if v.base_median_us is None else f"{v.base_median_us:.3f}"
        change = "-" if v.change is None else f"{v.change:+.1%}"
        mark = "PASS" if v.passed else "FAIL"
        lines.append(
            f"{v.algorithm:<28}{base:>12}{v.head_median_us:>12.3f}{change:>9}"
            f"{v.head_p99_us:>10.1f}  {mark} {v.reason}"
        )
    return "\n".join(lines)
