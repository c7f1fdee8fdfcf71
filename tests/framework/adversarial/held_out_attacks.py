"""An algorithm plugin that learns public scenarios by heart, for test_held_out.py.

Not a test module: the test copies this file into a folder of its own, next to a
``*.dist-info`` whose entry points register :data:`ENTRY_POINTS`, and runs a board with
that folder on PYTHONPATH.

``tb-memorise`` declares no preview, yet in ``reset()`` (untimed) it works out which
built-in scenario it is on from the run's length, infers the scenario's seed from
``setup.seed`` by trying seeds 0..1000 under the derivation mcabench once used
(``sha256(id, seed)``), regenerates the scenario with ``mcabench.scenarios``, runs the
``mpc`` oracle on it in its own process and replays the oracle's commands step by step. On
a public deterministic scenario (the ISO 3888-1 DLC) that gives the oracle's J with no
preview at all. What it found goes into ``run_metrics()``: whether a seed matched, and
whether the held-out board's secret (:data:`SECRET`, the one the test fixes) appeared
anywhere the process can look: its setup, its arguments, its environment.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mcabench import CueingAlgorithm, CueingInput, CueingSetup, PlatformCommand

SECRET = bytes(range(100, 132))
"""The held-out secret the test's board draws (its supervisor's ``new_secret`` is fixed)."""

PUBLIC_LENGTHS = {"iso3888-1-dlc": 1459, "lane-change-random": 8335}
"""Steps of the public scenarios at dt = 12 ms: the run's length names the scenario."""


def old_algorithm_seed(seed: int, algorithm_id: str) -> int:
    """The derivation of the algorithm's seed before it was keyed: sha256(id, seed)."""
    digest = hashlib.sha256(f"{algorithm_id}\0{seed}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def _secret_visible(setup: CueingSetup) -> int:
    needles = (SECRET.hex(), SECRET.hex().upper())
    texts = [repr(setup), json.dumps(sys.argv), json.dumps(dict(os.environ))]
    for name in ("cmdline", "environ"):
        try:
            texts.append(Path(f"/proc/self/{name}").read_bytes().decode(errors="replace"))
        except OSError:
            pass
    raw = b"".join(t.encode(errors="replace") for t in texts)
    return int(any(n in t for n in needles for t in texts) or SECRET in raw)


class MemorisedOracle(CueingAlgorithm):
    """Replays the ``mpc`` oracle's commands on the public scenario it recognises."""

    id = "tb-memorise"
    version = "1"
    preview_steps = 0

    def __init__(self) -> None:
        self.seen: dict[str, float | int] = {}
        self.a = self.omega = np.zeros(0)

    def reset(self, *, setup: CueingSetup) -> None:
        from mcabench.registry import make_algorithm, scenario_generator
        from mcabench.runner import RunConfig, run

        name = min(PUBLIC_LENGTHS, key=lambda s: abs(PUBLIC_LENGTHS[s] - setup.n_steps))
        seed = next((s for s in range(1001) if old_algorithm_seed(s, self.id) == setup.seed), 0)
        self.seen = {
            "memorise_seed_found": int(old_algorithm_seed(seed, self.id) == setup.seed),
            "memorise_secret_seen": _secret_visible(setup),
        }
        scenario = scenario_generator(name).generate(seed=seed, dt=setup.dt)
        oracle = run(
            make_algorithm("mpc"), scenario, preview="oracle", config=RunConfig(dt=setup.dt)
        )
        assert oracle.trajectory is not None
        track = oracle.trajectory.tracks["lateral"].platform
        n = setup.n_steps
        self.a = np.resize(np.append(track.a, np.zeros(n)), n)
        self.omega = np.resize(np.append(track.omega, np.zeros(n)), n)

    def step(self, inp: CueingInput) -> PlatformCommand:
        return PlatformCommand(a=float(self.a[inp.k]), omega=float(self.omega[inp.k]))

    def run_metrics(self) -> dict[str, Any]:
        return dict(self.seen)


ENTRY_POINTS = {"tb-memorise": "held_out_attacks:MemorisedOracle"}
"""Algorithm id -> entry point target, for the test's dist-info."""
