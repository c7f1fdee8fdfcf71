"""The timing-regression gate: ``step()`` times of this tree against a base revision.

Both trees run the same pytest-benchmark suite (this tree's tests/benchmarks) on the same
machine in the same call, interleaved round by round (base first in even rounds, head first
in odd ones) so that drift and background load hit both alike. Per algorithm the gate takes
each tree's *fast median*: pytest-benchmark's rounds are kept in time order, cut into
stretches of consecutive rounds (``WINDOWS`` per benchmark run, at least ``MIN_WINDOW``
rounds each), and the smallest stretch median over all runs counts. Load only ever adds time,
and on a shared virtual machine it comes in episodes of a few seconds that can double a step
for identical code, so the fastest stretch is the tree's own speed; a real slowdown slows
every stretch. The gate fails when

- the head's median exceeds the base's by more than ``threshold`` (default 25%) and by more
  than ``min_delta_us`` (default 0.5 us: below that a difference is the state of a fresh
  interpreter, not the code; ``no-motion``'s 0.4 us call read 0.43 and 0.77 us in two
  trees with the same source), or
- the head's p99 over all its rounds exceeds the platform cycle (12 ms).

An algorithm whose median fails is measured for as many rounds again before the verdict
stands (a fresh interpreter on a virtual machine is at times slow for identical code).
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
STEP_TEST = "test_step"
"""The benchmark of one ``step()`` call per algorithm, the figure the gate judges."""
WINDOWS = 20
"""Stretches per benchmark run (0.5 s of rounds: about 25 ms each)."""
MIN_WINDOW = 25
"""Fewest rounds in one stretch, so that its median is not one lucky call."""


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


def _bench_once(
    shim: Path, bench_file: Path, json_out: Path, algorithms: list[str] | None, work: Path
) -> None:
    cmd = [
        sys.executable, "-m", "pytest", str(bench_file), "-q", "-p", "no:cacheprovider",
        "-o", "addopts=", "--rootdir", str(work), "--benchmark-enable",
        "--benchmark-max-time=0.5", "--benchmark-warmup=on", "--benchmark-save-data",
        f"--benchmark-json={json_out}",
    ]  # fmt: skip
    # Only the per-call suite: the closed-loop cases time whole runs (their own figures).
    select = f"{STEP_TEST}["
    if algorithms:
        select += " and (" + " or ".join(f"[{a}]" for a in algorithms) + ")"
    cmd += ["-k", select]
    env = dict(os.environ, PYTHONPATH=str(shim), PYTHONDONTWRITEBYTECODE="1")
    subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, check=False)


def _read(json_path: Path) -> dict[str, list[float]]:
    """Per-round times (s) of each algorithm in one benchmark JSON (empty if none)."""
    try:
        doc = json.loads(json_path.read_text())
    except (OSError, ValueError):
        return {}
    return {
        b["params"]["alg_id"]: b["stats"]["data"]
        for b in doc.get("benchmarks", [])
        if b.get("name", "").startswith(f"{STEP_TEST}[")
    }


def _judge(
    runs: dict[str, dict[str, list[list[float]]]],
    *,
    threshold: float,
    min_delta_us: float,
    cycle_s: float,
) -> list[Verdict]:
    verdicts = []
    for alg, head_rounds in sorted(runs["head"].items()):
        head_med = fast_median(head_rounds) * 1e6
        head_p99 = float(np.percentile(np.concatenate(head_rounds), 99)) * 1e6
        base_rounds = runs["base"].get(alg)
        base_med = fast_median(base_rounds) * 1e6 if base_rounds else None
        change = None if base_med is None else head_med / base_med - 1.0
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
    rounds: int = 2,
    threshold: float = 0.25,
    min_delta_us: float = 0.5,
    cycle_s: float = 0.012,
    algorithms: list[str] | None = None,
    out: Path | None = None,
) -> list[Verdict]:
    """Benchmark both trees, interleaved, and judge every algorithm the head has.

    An algorithm whose median fails is measured again for ``rounds`` more rounds before
    the verdict stands: on a virtual machine a fresh interpreter lands now and then in a
    slow state for identical code (+60% seen), and the fast median over all rounds is what
    the gate compares. A real slowdown fails the confirmation too.
    """
    out = out or head_tree / ".benchmarks" / "gate"
    out.mkdir(parents=True, exist_ok=True)
    bench_file = head_tree / BENCH_FILE
    runs: dict[str, dict[str, list[list[float]]]] = {"base": {}, "head": {}}
    judge = {"threshold": threshold, "min_delta_us": min_delta_us, "cycle_s": cycle_s}
    with tempfile.TemporaryDirectory(prefix="mcabench-gate-") as tmp:
        work = Path(tmp)
        trees = {"head": _shim(head_tree, work / "shim-head")}
        if base_tree is not None:
            trees["base"] = _shim(base_tree, work / "shim-base")

        def measure(first: int, selected: list[str] | None) -> None:
            for r in range(first, first + rounds):
                order = ["base", "head"] if r % 2 == 0 else ["head", "base"]
                for name in order:
                    if name not in trees:
                        continue
                    path = out / f"{name}-round{r}.json"
                    path.unlink(missing_ok=True)
                    _bench_once(trees[name], bench_file, path, selected, work)
                    for alg, data in _read(path).items():
                        runs[name].setdefault(alg, []).append(data)

        measure(0, algorithms)
        slower = [
            v.algorithm for v in _judge(runs, **judge) if not v.passed and "median" in v.reason
        ]
        if slower:
            measure(rounds, slower)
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
