"""The seed paper's figures for a board: sensed signals, sensed errors, platform motion.

One PNG of each kind per scenario, overlaying every algorithm's run of the lowest seed
against the vehicle reference. Works from a board folder alone (results.json and the
trajectories it lists), so ``mcabench plot DIR`` can redraw an old board.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display on CI or servers
import matplotlib.pyplot as plt
import numpy as np

from mcabench.constants import ROLL_RATE_THRESHOLD, SF_THRESHOLD
from mcabench.metrics import SensedSignals, sense
from mcabench.results import atomic_write_bytes, read_results, trajectory_path
from mcabench.runner import RunResult
from mcabench.trajectory import Trajectory
from mcabench.vestibular import VestibularModel


def _label(run: dict[str, Any]) -> str:
    return (
        run["algorithm"] if run["preview"] == "none" else f"{run['algorithm']} ({run['preview']})"
    )


def _runs_by_scenario(doc: dict[str, Any], folder: Path) -> dict[str, list[tuple[str, Trajectory]]]:
    lowest: dict[str, int] = {}
    for run in doc["runs"]:
        lowest[run["scenario"]] = min(run["seed"], lowest.get(run["scenario"], run["seed"]))
    out: dict[str, list[tuple[str, Trajectory]]] = defaultdict(list)
    for run in doc["runs"]:
        if run["status"] == "failed" or run["seed"] != lowest[run["scenario"]]:
            continue
        path = trajectory_path(folder, RunResult.from_json(run))
        if path.exists():
            out[run["scenario"]].append((_label(run), Trajectory.load(path)))
    return out


def _save(fig: Any, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def plot_scenario(
    scenario: str, runs: list[tuple[str, Trajectory]], vestibular: VestibularModel, out: Path
) -> list[Path]:
    """Write the three figures of one scenario; returns their paths."""
    sensed: list[tuple[str, Trajectory, SensedSignals]] = [
        (label, tr, sense(tr, vestibular)) for label, tr in runs
    ]
    ref_tr, ref = sensed[0][1], sensed[0][2]
    t = ref_tr.t
    paths = []

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    axes[0].plot(t, ref.f_v, "k", lw=2, label="vehicle (sensed)")
    axes[1].plot(t, np.rad2deg(ref.omega_v), "k", lw=2, label="vehicle (sensed)")
    for label, tr, s in sensed:
        axes[0].plot(tr.t, s.f_m, lw=1, label=label)
        axes[1].plot(tr.t, np.rad2deg(s.omega_m), lw=1, label=label)
    axes[0].set_ylabel("sensed f_y [m/s²]")
    axes[1].set_ylabel("sensed ω_x [deg/s]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{scenario}: sensed signals")
    paths.append(out / f"{scenario}-sensed.png")
    _save(fig, paths[-1])

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for label, tr, s in sensed:
        axes[0].plot(tr.t, s.f_error, lw=1, label=label)
        axes[1].plot(tr.t, np.rad2deg(s.omega_error), lw=1, label=label)
    for ax, thr in ((axes[0], SF_THRESHOLD), (axes[1], np.rad2deg(ROLL_RATE_THRESHOLD))):
        ax.axhline(thr, color="grey", ls="--", lw=1)
        ax.axhline(-thr, color="grey", ls="--", lw=1, label="perception threshold")
    axes[0].set_ylabel("sensed f_y error [m/s²]")
    axes[1].set_ylabel("sensed ω_x error [deg/s]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{scenario}: sensed errors (simulator − vehicle)")
    paths.append(out / f"{scenario}-errors.png")
    _save(fig, paths[-1])

    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for label, tr, _ in sensed:
        p = tr.platform
        axes[0].plot(tr.t, p.y, lw=1, label=label)
        axes[1].plot(tr.t, p.v, lw=1)
        axes[2].plot(tr.t, p.a, lw=1)
        axes[3].plot(tr.t, np.rad2deg(p.phi), lw=1)
    for ax, name in zip(axes, ("y [m]", "v [m/s]", "a [m/s²]", "φ [deg]"), strict=True):
        ax.set_ylabel(name)
    axes[3].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{scenario}: platform motion")
    paths.append(out / f"{scenario}-motion.png")
    _save(fig, paths[-1])
    return paths


def plot_board(folder: str | Path) -> list[Path]:
    """Draw every figure of the board in ``folder`` into ``folder/plots``."""
    folder = Path(folder)
    doc = read_results(folder)
    settings = doc.get("settings", {})
    vestibular = VestibularModel(
        settings.get("vestibular", "telban2005"), settings.get("dt", 0.012)
    )
    paths: list[Path] = []
    for scenario, runs in sorted(_runs_by_scenario(doc, folder).items()):
        paths += plot_scenario(scenario, runs, vestibular, folder / "plots")
    return paths
