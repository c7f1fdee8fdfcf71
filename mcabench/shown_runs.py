"""What a board's figures and report show: one seed per scenario, every row's signals.

Both :mod:`mcabench.plotting` (PNG) and :mod:`mcabench.html_report` (HTML) draw, for each
scenario, the run of its lowest seed of every (algorithm, preview) against the vehicle
reference, and J with its 95% interval per row. This module reads those from a board folder
(results.json and the trajectories it lists) and says which rows moved the platform
identically, so that a figure can say so instead of drawing one line over the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mcabench.metrics import SensedSignals, sense
from mcabench.results import trajectory_path
from mcabench.runner import RunResult
from mcabench.trajectory import Trajectory
from mcabench.types import Workspace
from mcabench.vestibular import VestibularModel

OFF_SCALE = 5.0
"""A workspace limit more than this many times the largest |value| of its panel is left off
the scale (the axis would flatten the data: 90 deg of roll against a few degrees used) and
named in the panel instead; closer limits are drawn in view."""


@dataclass(frozen=True)
class ShownRun:
    """One row's run as the figures draw it.

    Attributes
    ----------
    label : str
        The algorithm, with its preview mode when it has one (``"mpc (oracle)"``).
    trajectory : Trajectory
        Its signals (reference, platform motion), as saved by the board.
    sensed : SensedSignals
        What the vestibular model of the board makes of vehicle and simulator.
    identical_to : str or None
        Label of an earlier run of the list whose platform motion is the same, sample for
        sample (``ppo`` and ``ppo-guarded`` when the guard never acts), else ``None``.
    """

    label: str
    trajectory: Trajectory
    sensed: SensedSignals
    identical_to: str | None = None


@dataclass(frozen=True)
class ScenarioRuns:
    """The runs shown for one scenario: its seed, and how many seeds the board ran."""

    scenario: str
    seed: int
    seeds: tuple[int, ...]
    runs: tuple[ShownRun, ...]

    @property
    def seed_text(self) -> str:
        """``"seed 0 of 5 (0-4)"`` or ``"seed 0"`` for a scenario that ran once."""
        if len(self.seeds) == 1:
            return f"seed {self.seed}"
        return f"seed {self.seed} of {len(self.seeds)} ({self.seeds[0]}-{self.seeds[-1]})"


@dataclass(frozen=True)
class CostInterval:
    """J of one (algorithm, scenario, preview) group: its mean over seeds and 95% interval."""

    label: str
    scenario: str
    mean: float | None
    ci95: tuple[float, float] | None
    n: int
    status: str


def row_label(algorithm: str, preview: str) -> str:
    """How figures name a row: the algorithm, with its preview mode unless ``none``."""
    return algorithm if preview == "none" else f"{algorithm} ({preview})"


def _motion(tr: Trajectory) -> NDArray[np.float64]:
    p = tr.platform
    return np.vstack((p.y, p.v, p.a, p.phi, p.omega))


def mark_identical(runs: Sequence[ShownRun]) -> list[ShownRun]:
    """``runs`` with :attr:`ShownRun.identical_to` set to the first earlier identical run."""
    out: list[ShownRun] = []
    for run in runs:
        twin = next(
            (
                r.label
                for r in out
                if r.identical_to is None
                and r.trajectory.n_steps == run.trajectory.n_steps
                and np.array_equal(_motion(r.trajectory), _motion(run.trajectory))
            ),
            None,
        )
        out.append(ShownRun(run.label, run.trajectory, run.sensed, twin))
    return out


def vestibular_of(doc: dict[str, Any]) -> VestibularModel:
    """The vestibular model a board was scored with."""
    settings = doc.get("settings", {})
    return VestibularModel(settings.get("vestibular", "telban2005"), settings.get("dt", 0.012))


def workspace_of(doc: dict[str, Any]) -> Workspace:
    """The workspace a board ran in (the default one for a results.json without it)."""
    ws = doc.get("settings", {}).get("workspace")
    return Workspace(**ws) if ws else Workspace()


def scenario_runs(doc: dict[str, Any], folder: str | Path) -> list[ScenarioRuns]:
    """Per scenario (sorted by name), the lowest seed's run of every row that has one."""
    folder = Path(folder)
    vestibular = vestibular_of(doc)
    seeds: dict[str, set[int]] = {}
    for run in doc["runs"]:
        seeds.setdefault(run["scenario"], set()).add(run["seed"])
    out = []
    for scenario in sorted(seeds):
        lowest = min(seeds[scenario])
        shown = []
        for run in doc["runs"]:
            if run["scenario"] != scenario or run["seed"] != lowest or run["status"] == "failed":
                continue
            path = trajectory_path(folder, RunResult.from_json(run))
            if not path.exists():
                continue
            tr = Trajectory.load(path)
            label = row_label(run["algorithm"], run["preview"])
            shown.append(ShownRun(label, tr, sense(tr, vestibular)))
        if shown:
            all_seeds = tuple(sorted(seeds[scenario]))
            out.append(ScenarioRuns(scenario, lowest, all_seeds, tuple(mark_identical(shown))))
    return out


def cost_intervals(doc: dict[str, Any]) -> list[CostInterval]:
    """J per group from results.json's summary, by scenario then mean J (groups without J
    last)."""
    out = []
    for g in doc.get("summary", []):
        j = g.get("metrics", {}).get("tuning_cost") or {}
        ci = j.get("ci95")
        statuses = g.get("statuses", {})
        status = (
            next(iter(statuses))
            if len(statuses) == 1
            else ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
        )
        out.append(
            CostInterval(
                label=row_label(g["algorithm"], g["preview"]),
                scenario=g["scenario"],
                mean=j.get("mean"),
                ci95=(float(ci[0]), float(ci[1])) if ci else None,
                n=int(j.get("n", 0)),
                status=status,
            )
        )
    return sorted(out, key=lambda c: (c.scenario, c.mean is None, c.mean or 0.0, c.label))
