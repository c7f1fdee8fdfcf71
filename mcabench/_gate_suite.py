"""The timing gate's benchmark: both trees' ``step()`` in one pytest process, in pairs.

:mod:`mcabench.gate` copies this file into its work folder and runs it with pytest-benchmark
in a fresh interpreter; it is not a test of this tree and is never imported by mcabench. The
job comes in the ``MCABENCH_GATE`` environment variable (JSON): the importable layout of
each tree (``trees``), the benchmark file that defines ``step_case(alg_id)`` and ``IDS``
(``bench_file``), the algorithms, the number of pairs and the index of the first pair.

Each tree's mcabench is imported on its own (its modules are swapped in and out of
``sys.modules``), so that the two trees' calls of one algorithm can alternate within a second
of each other: load on the shared virtual machine comes in episodes of seconds that slow
identical code by up to 2x, and calls timed side by side see the same episode.
"""

from __future__ import annotations

import importlib.util
import json
import os
import random
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import pytest

JOB = json.loads(os.environ.get("MCABENCH_GATE", "{}"))


def _is_mcabench(name: str) -> bool:
    return name == "mcabench" or name.startswith("mcabench.")


@dataclass
class Tree:
    """One source tree's imported mcabench, kept out of ``sys.modules`` until activated."""

    shim: str
    modules: dict[str, ModuleType] = field(default_factory=dict)

    @contextmanager
    def active(self) -> Iterator[None]:
        """This tree's mcabench as *the* mcabench: for imports that run inside ``step``."""
        others = {k: sys.modules.pop(k) for k in list(sys.modules) if _is_mcabench(k)}
        sys.modules.update(self.modules)
        sys.path.insert(0, self.shim)
        try:
            yield
        finally:
            sys.path.remove(self.shim)
            self.modules = {k: sys.modules.pop(k) for k in list(sys.modules) if _is_mcabench(k)}
            sys.modules.update(others)


def _load_bench(name: str, tree: Tree) -> ModuleType:
    with tree.active():
        spec = importlib.util.spec_from_file_location(f"gate_bench_{name}", JOB["bench_file"])
        assert spec is not None and spec.loader is not None
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
        return bench


def _shuffled_heap(seed: str) -> list[bytearray]:
    """Live allocations of random number and size (small ones from Python's allocator,
    larger ones from malloc), so that the objects made next land at other addresses."""
    rng = random.Random(seed)
    return [bytearray(rng.choice((rng.randint(8, 512), rng.randint(513, 65536))))
            for _ in range(rng.randint(1, 200))]  # fmt: skip


TREES = {name: Tree(shim) for name, shim in JOB.get("trees", {}).items()}
BENCH = {name: _load_bench(name, tree) for name, tree in TREES.items()}
WANTED = JOB.get("algorithms")
CASES = {name: [a for a in (WANTED or b.IDS) if a in b.IDS] for name, b in BENCH.items()}
ALGORITHMS = sorted({alg for algs in CASES.values() for alg in algs})
FIRST = int(JOB.get("first_pair", 0))
PAIRS = [
    (alg, k, name)
    for alg in ALGORITHMS
    for k in range(FIRST, FIRST + int(JOB.get("pairs", 1)))
    # base first in even pairs, head first in odd ones: drift within a pair cancels
    for name in (("base", "head") if k % 2 == 0 else ("head", "base"))
    if alg in CASES.get(name, {})
]
IDS = [f"{alg}-{k}-{tree}" for alg, k, tree in PAIRS]


@pytest.mark.parametrize(("alg_id", "pair", "tree"), PAIRS, ids=IDS)
def test_pair(benchmark: Any, alg_id: str, pair: int, tree: str) -> None:
    benchmark.extra_info.update(alg_id=alg_id, pair=pair, tree=tree)
    with TREES[tree].active():
        # A fresh instance at fresh addresses in every run: how a step's data falls on
        # cache lines and pages changes its time (by up to 1.7x for identical code on the
        # reference VM), and stays for the life of the objects, so each run draws anew.
        heap = _shuffled_heap(f"{alg_id}-{pair}-{tree}")
        step, inp = BENCH[tree].step_case(alg_id)
        benchmark(step, inp)
        del heap
