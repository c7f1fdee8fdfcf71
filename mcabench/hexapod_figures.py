"""What a hexapod board's figures draw: each leg over time, and the rig's pose in 3D.

On a board that ran on a hexapod (results.json's ``settings.workspace`` is ``{"kind":
"hexapod", "geometry": ...}``), the report and the PNG figures show, for the runs that
:mod:`mcabench.figure_runs` picks (one seed per scenario, every row), what the legs did:

- :class:`RunLegs`: the pose at every step, rebuilt from the run's tracks as the board
  scored it (:func:`mcabench.hexapod_workspace.pose_from_tracks`, every group's track
  together), each leg's ``l_i - l_mid`` against the half stroke and its speed against
  ``leg_speed_max`` (:func:`mcabench.hexapod.leg_lengths`, :func:`mcabench.hexapod.leg_speeds`);
- :class:`PoseFrames`: a few hundred poses of a run with the base joints, the platform
  joints in the base frame and the legs between them, for a 3D view with a time slider.

This module computes the numbers only; :mod:`mcabench.html_report` and
:mod:`mcabench.plotting` draw them.

Examples
--------
>>> geo = default_geometry()
>>> frames = pose_frames(geo, np.zeros((1000, 6)), np.arange(1000) * 0.012, max_frames=50)
>>> len(frames.t), frames.platform.shape
(50, (50, 6, 3))
>>> bool(np.ptp(frames.lengths) < 1e-12), round(float(frames.lengths[0, 0]), 4)  # l_mid
(True, 1.2648)
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mcabench.channels import GROUPS, unregister_group
from mcabench.figure_runs import ScenarioRuns, row_label
from mcabench.hexapod import (
    HexapodGeometry,
    default_geometry,  # noqa: F401  (the examples use it)
    leg_lengths,
    leg_speeds,
    leg_vectors,
    parse_geometry,
    rotation_matrix,
)
from mcabench.hexapod_workspace import pose_from_tracks, register_six_dof_groups
from mcabench.records import RunResult
from mcabench.results import trajectory_path
from mcabench.trajectory import Trajectory

FloatArray = NDArray[np.float64]

FRAMES_MAX = 200
"""Most poses of a run the 3D view holds (its slider's steps), whatever the run's length: a
17.5 s run is then drawn every 88 ms. A frame of a row that moves takes about 0.7 kB of the
report (its platform and legs to 1 mm), so 140 kB per row at most."""

FRAMES_MIN = 40
"""Fewest poses of a run the 3D view holds however many scenarios a board has."""

POSE_FRAMES_BUDGET = 1600
"""Frames times 3D scenes in a whole report (about 1.1 MB): each scenario's 3D view gets
:func:`frames_for` frames, so a board of many scenarios keeps its report under about 5 MB."""

LEG_COLOURS: tuple[str, ...] = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02")
"""Leg 1..6's colours: ColorBrewer's qualitative "Dark2" scheme (Brewer, colorbrewer2.org),
apart from the rows' colours (:data:`mcabench.figure_runs.PALETTE`), since a leg figure has
one panel per row and six legs in each."""

SCENES_MAX = 4
"""Most rows the 3D view of a scenario shows side by side (the first ones of the figures'
order); every row's legs are in the leg figure."""

FORWARD_MARK = 0.5
"""Length of the mark from the platform's centre towards its x axis (forward) in the 3D
view, as a fraction of the platform joints' largest distance from the centre."""


def geometry_of(doc: Mapping[str, Any]) -> HexapodGeometry | None:
    """The hexapod a board ran on, from its results.json (``settings.workspace``), or None
    for a board on the per-axis workspaces.

    Examples
    --------
    >>> from mcabench.hexapod_workspace import HexapodWorkspace
    >>> doc = {"settings": {"workspace": HexapodWorkspace().to_json()}}
    >>> geometry_of(doc) == default_geometry(), geometry_of({"settings": {"workspace": {}}})
    (True, None)
    """
    ws = (doc.get("settings") or {}).get("workspace") or {}
    if ws.get("kind") != "hexapod":
        return None
    return parse_geometry(ws.get("geometry") or {}, "results.json settings.workspace.geometry")


@dataclass(frozen=True)
class RunLegs:
    """One run's legs at every step.

    Attributes
    ----------
    label : str
        The row (:func:`mcabench.figure_runs.row_label`).
    t : ndarray, shape (n,)
        Time of each step, s.
    pose : ndarray, shape (n, 6)
        The platform's pose, :data:`mcabench.hexapod.POSE_DOFS` order (m, rad).
    stroke : ndarray, shape (n, 6)
        ``l_i - l_mid`` of each leg, m: outside ``±half_stroke`` the leg left its stroke.
    speed : ndarray, shape (n, 6)
        ``d l_i / dt`` of each leg, m/s: above ``leg_speed_max`` in size it went too fast.
    identical_to : str or None
        The earlier row whose platform motion is the same (:func:`figure_runs.mark_identical`).
    """

    label: str
    t: FloatArray
    pose: FloatArray
    stroke: FloatArray
    speed: FloatArray
    identical_to: str | None = None


@contextmanager
def board_groups(doc: Mapping[str, Any]) -> Iterator[bool]:
    """Heave and yaw registered while a hexapod board's folder is drawn again (its runs
    carry their channels, registered when the board ran), in this process and, through the
    environment, in the workers it starts; unregistered after where they were not before.
    Yields whether ``doc`` (a results.json) is a hexapod board's."""
    if geometry_of(doc) is None:
        yield False
        return
    before = set(GROUPS)
    register_six_dof_groups()
    try:
        yield True
    finally:
        for name in ("heave", "yaw"):
            if name not in before:
                unregister_group(name)


def run_legs(
    geometry: HexapodGeometry, trajectory: Trajectory, label: str, identical_to: str | None = None
) -> RunLegs:
    """The legs of one run: its pose from all its groups' tracks, the legs' lengths against
    the stroke's middle and their speeds (the board's constraints, recomputed).

    Examples
    --------
    >>> from mcabench.platform import integrate
    >>> geo = default_geometry()
    >>> sway = integrate(np.full(100, 1.0), np.zeros(100), 0.01)
    >>> traj = Trajectory.single(0.01, np.zeros(100), np.zeros(100), sway,
    ...                          np.zeros(100, np.int64), group="lateral")
    >>> legs = run_legs(geo, traj, "demo")
    >>> legs.stroke.shape, bool(abs(legs.pose[-1, 1] - sway.y[-1]) < 1e-15)
    ((100, 6), True)
    """
    pose, rate = pose_from_tracks({g: tr.platform for g, tr in trajectory.tracks.items()})
    return RunLegs(
        label=label,
        t=trajectory.t,
        pose=pose,
        stroke=leg_lengths(geometry, pose) - geometry.leg_length_mid,
        speed=leg_speeds(geometry, pose, rate),
        identical_to=identical_to,
    )


@dataclass(frozen=True)
class HexapodScenario:
    """The runs of one scenario that the figures show, with their legs.

    Attributes
    ----------
    scenario : str
        The scenario's id (a combined scenario once: the pose has every group's DOFs).
    seed_text : str
        Which seed is shown (:attr:`mcabench.figure_runs.ScenarioRuns.seed_text`).
    geometry : HexapodGeometry
    runs : tuple of RunLegs
        One per row, in the figures' order.
    """

    scenario: str
    seed_text: str
    geometry: HexapodGeometry
    runs: tuple[RunLegs, ...]


def hexapod_scenarios(
    doc: Mapping[str, Any], folder: str | Path, shown: Sequence[ScenarioRuns]
) -> list[HexapodScenario]:
    """The legs of the runs :func:`mcabench.figure_runs.scenario_runs` shows, per scenario;
    empty for a board on the per-axis workspaces.

    ``shown`` gives the seed and rows of each scenario (a combined scenario's pairs share
    them); each row's whole trajectory is read again here, for the pose takes every group's
    track at once.
    """
    geometry = geometry_of(doc)
    if geometry is None:
        return []
    folder = Path(folder)
    picked: dict[str, tuple[ScenarioRuns, dict[str, str | None]]] = {}
    for s in shown:
        rows = picked.setdefault(s.scenario, (s, {}))[1]
        for r in s.runs:
            rows.setdefault(r.label, r.identical_to)
    out = []
    for scenario, (first, rows) in picked.items():
        legs: dict[str, RunLegs] = {}
        for run in doc["runs"]:
            label = row_label(run["algorithm"], run["preview"])
            if (run["scenario"] != scenario or run["seed"] != first.seed or label not in rows
                    or run["status"] == "failed" or label in legs):  # fmt: skip
                continue
            path = trajectory_path(folder, RunResult.from_json(run))
            if path.exists():
                legs[label] = run_legs(geometry, Trajectory.load(path), label, rows[label])
        runs = tuple(legs[label] for label in rows if label in legs)
        if runs:
            out.append(HexapodScenario(scenario, first.seed_text, geometry, runs))
    return out


def frames_for(scenarios: Sequence[HexapodScenario]) -> int:
    """Frames per 3D view of a report with these scenarios: an equal share of
    :data:`POSE_FRAMES_BUDGET` per scene, within :data:`FRAMES_MIN` .. :data:`FRAMES_MAX`.

    Examples
    --------
    >>> geo = default_geometry()
    >>> one = HexapodScenario("s", "seed 0", geo, (None,) * 3)  # type: ignore[arg-type]
    >>> frames_for([one]), frames_for([one] * 4), frames_for([one] * 100)
    (200, 133, 40)
    """
    scenes = sum(min(len(s.runs), SCENES_MAX) for s in scenarios)
    return int(min(FRAMES_MAX, max(FRAMES_MIN, POSE_FRAMES_BUDGET // max(scenes, 1))))


def frame_steps(n: int, max_frames: int = FRAMES_MAX, keep: Sequence[int] = ()) -> NDArray[np.intp]:
    """At most ``max_frames`` steps of ``0..n-1``, evenly spread, first and last included,
    together with every step of ``keep`` (a leg's worst moment must not fall between two
    frames), sorted and distinct.

    Examples
    --------
    >>> frame_steps(10, 4).tolist()
    [0, 3, 6, 9]
    >>> frame_steps(1000, 5, keep=[501]).tolist()
    [0, 333, 501, 666, 999]
    >>> frame_steps(3, 200).tolist()
    [0, 1, 2]
    """
    if n <= 0:
        return np.zeros(0, dtype=np.intp)
    extra = np.asarray(sorted({int(k) for k in keep if 0 <= k < n})[: max(max_frames - 2, 0)],
                       dtype=np.intp)  # fmt: skip
    target = min(n, max_frames)

    def spread(count: int) -> NDArray[np.intp]:
        even = np.round(np.linspace(0, n - 1, count)).astype(np.intp)
        return np.unique(np.concatenate([even, extra]))

    count = max(target - len(extra), 2 if n > 1 else 1)
    steps = spread(count)
    # a kept step on the even grid (the first, say) leaves room for one more
    while len(steps) < target and count < n:
        count += 1
        more = spread(count)
        if len(more) > target:
            break
        steps = more
    return steps


@dataclass(frozen=True)
class PoseFrames:
    """Poses of a run for a 3D view, in the base frame (ISO 8855: x forward, y left, z up).

    Attributes
    ----------
    t : ndarray, shape (k,)
        Time of each frame, s.
    base : ndarray, shape (6, 3)
        The base joints ``a_i``, m.
    platform : ndarray, shape (k, 6, 3)
        The platform joints ``p + R b_i`` at each frame, m; leg ``i`` runs from ``base[i]``
        to ``platform[:, i]``.
    centre : ndarray, shape (k, 3)
        The platform's centre ``p``, m.
    forward : ndarray, shape (k, 3)
        The end of the forward mark, ``p + R (FORWARD_MARK r, 0, 0)``, m.
    lengths : ndarray, shape (k, 6)
        ``|l_i|`` at each frame, m.
    """

    t: FloatArray
    base: FloatArray
    platform: FloatArray
    centre: FloatArray
    forward: FloatArray
    lengths: FloatArray


def pose_frames(
    geometry: HexapodGeometry,
    pose: ArrayLike,
    t: ArrayLike,
    max_frames: int = FRAMES_MAX,
    keep: Sequence[int] = (),
) -> PoseFrames:
    """The poses of :func:`frame_steps` of a run (``pose`` of shape (n, 6), ``t`` its times).

    Examples
    --------
    >>> geo = default_geometry()
    >>> up = np.zeros((3, 6)); up[:, 2] = 0.1
    >>> frames = pose_frames(geo, up, np.arange(3) * 0.01)
    >>> round(float(frames.centre[0, 2] - geo.neutral_height), 12)
    0.1
    """
    q = np.asarray(pose, dtype=np.float64)
    steps = frame_steps(len(q), max_frames, keep)
    q = q[steps]
    legs = leg_vectors(geometry, q)
    centre = q[:, :3] + np.array([0.0, 0.0, geometry.neutral_height])
    reach = FORWARD_MARK * float(np.max(np.linalg.norm(geometry.platform, axis=1)))
    R = rotation_matrix(q[:, 3], q[:, 4], q[:, 5])
    return PoseFrames(
        t=np.asarray(t, dtype=np.float64)[steps],
        base=np.array(geometry.base),
        platform=geometry.base + legs,
        centre=centre,
        forward=centre + reach * R[:, :, 0],
        lengths=np.linalg.norm(legs, axis=-1),
    )


def worst_steps(runs: Sequence[RunLegs], geometry: HexapodGeometry) -> list[int]:
    """Each run's step of its largest ``|l_i - l_mid| / half_stroke`` and of its largest
    ``|d l_i/dt| / leg_speed_max`` (the moments a 3D view must show).

    Examples
    --------
    >>> geo = default_geometry()
    >>> legs = RunLegs("a", np.arange(3.0), np.zeros((3, 6)),
    ...                np.array([[0.0] * 6, [0.0] * 5 + [0.2], [0.1] * 6]), np.zeros((3, 6)))
    >>> worst_steps([legs], geo)
    [1, 0]
    """
    out = []
    for r in runs:
        out.append(int(np.argmax(np.max(np.abs(r.stroke), axis=1))))
        out.append(int(np.argmax(np.max(np.abs(r.speed), axis=1))))
    return out


LEG_COLOURSCALE = [[0.0, "#4a6fa5"], [0.7, "#4a6fa5"], [0.9, "#f0a020"], [1.0, "#d62728"]]
"""A leg's colour in the 3D view by the share of its half stroke it uses: blue up to 70%,
orange at 90%, red at the stroke's end and beyond."""


def row_name(run: RunLegs) -> str:
    """How figures name a row: its label, and the row whose motion it repeats."""
    return (
        run.label if run.identical_to is None else f"{run.label} (identical to {run.identical_to})"
    )


def _short(value: float, digits: int) -> float | int | None:
    """``value`` rounded for the page's JSON: None for NaN, an int when whole (``1`` is a
    third of ``1.0``)."""
    if math.isnan(value):
        return None
    r = round(value, digits)
    return int(r) if r.is_integer() else r


def _xyz(points: FloatArray) -> dict[str, list[float | int | None]]:
    """Points of shape (m, 3) as a 3D trace's x, y, z, to 1 mm; a NaN row breaks the line."""
    return {axis: [_short(float(v), 3) for v in points[:, k]] for k, axis in enumerate("xyz")}


def _pose_traces(
    frames: PoseFrames, k: int, half_stroke: float, l_mid: float
) -> list[dict[str, Any]]:
    """The moving traces of one 3D scene at frame ``k``: the platform (its joints' hexagon and
    the forward mark from its centre) and the six legs, each coloured by
    ``|l_i - l_mid| / half_stroke``."""
    gap = np.full((1, 3), np.nan)
    plate = np.concatenate([frames.platform[k], frames.platform[k, :1], gap,
                            frames.centre[k : k + 1], frames.forward[k : k + 1]])  # fmt: skip
    legs = np.concatenate([np.stack([frames.base[i], frames.platform[k, i], gap[0]])
                           for i in range(6)])  # fmt: skip
    share = np.abs(frames.lengths[k] - l_mid) / half_stroke
    colour = [_short(float(min(s, 1.0)), 2) for s in np.repeat(share, 3)]
    return [
        {"type": "scatter3d", **_xyz(plate)},
        {"type": "scatter3d", **_xyz(legs), "line": {"color": colour}},
    ]


def pose_figure(hs: HexapodScenario, max_frames: int = FRAMES_MAX) -> dict[str, Any]:
    """Plotly figure of the rig moving: one 3D scene per row (the first :data:`SCENES_MAX`),
    base joints, platform and legs, with a time slider and a play button shared by every
    scene (``frames``: at most ``max_frames``, each row's worst moments among them)."""
    geo = hs.geometry
    runs = hs.runs[:SCENES_MAX]
    n = min(len(r.t) for r in runs)
    keep = worst_steps(runs, geo)
    every = [pose_frames(geo, r.pose[:n], r.t[:n], max_frames, keep) for r in runs]
    points = np.concatenate([geo.base] + [f.platform.reshape(-1, 3) for f in every])
    centre = 0.5 * (points.max(axis=0) + points.min(axis=0))
    half = 0.55 * float(np.max(points.max(axis=0) - points.min(axis=0)))
    columns = 2 if len(runs) > 1 else 1
    lines = math.ceil(len(runs) / columns)
    height = 460
    layout: dict[str, Any] = {
        "height": height * lines + 150, "margin": {"l": 10, "r": 10, "t": 50, "b": 10},
        "showlegend": False, "annotations": [],
        "title": {"text": f"{hs.scenario}, {hs.seed_text}: the platform's pose", "x": 0.01},
    }  # fmt: skip
    data: list[dict[str, Any]] = []
    moving: list[int] = []
    for j, (run, frames) in enumerate(zip(runs, every, strict=True)):
        scene = "scene" if j == 0 else f"scene{j + 1}"
        col, line = j % columns, j // columns
        x0, y1 = col / columns, 1.0 - line / lines
        layout[scene] = {
            "domain": {"x": [x0, x0 + 1 / columns], "y": [y1 - 1 / lines, y1 - 0.06 / lines]},
            "aspectmode": "cube", "camera": {"eye": {"x": 1.5, "y": -1.4, "z": 0.8}},
            **{f"{a}axis": {"range": [centre[k] - half, centre[k] + half], "title": f"{a} [m]"}
               for k, a in enumerate("xyz")},
        }  # fmt: skip
        layout["annotations"].append(
            {"text": row_name(run), "xref": "paper", "yref": "paper", "x": x0 + 0.5 / columns,
             "y": y1, "xanchor": "center", "yanchor": "top", "showarrow": False,
             "font": {"size": 13}}
        )  # fmt: skip
        base = np.concatenate([frames.base, frames.base[:1]])
        plate, legs = _pose_traces(frames, 0, geo.half_stroke, geo.leg_length_mid)
        data += [
            {"type": "scatter3d", "mode": "lines+markers", "scene": scene, **_xyz(base),
             "name": "base joints", "line": {"color": "#888", "width": 4},
             "marker": {"size": 3, "color": "#555"}, "hoverinfo": "skip"},
            {**plate, "mode": "lines+markers", "scene": scene, "name": "platform",
             "line": {"color": "black", "width": 5}, "marker": {"size": 3, "color": "black"},
             "hoverinfo": "skip"},
            {**legs, "mode": "lines", "scene": scene, "name": "legs", "hoverinfo": "skip",
             "line": {**legs["line"], "width": 7, "colorscale": LEG_COLOURSCALE, "cmin": 0.0,
                      "cmax": 1.0, "showscale": j == 0,
                      "colorbar": {"title": {"text": "|l − l_mid| / half stroke"},
                                   "len": 0.5, "thickness": 12}}},
        ]  # fmt: skip
        if np.ptp(frames.platform, axis=0).any():  # a rig that never moves needs no frames
            moving.append(j)
    frame_list = [
        {"name": str(k), "traces": [3 * j + m for j in moving for m in (1, 2)],
         "data": [t for j in moving for t in _pose_traces(every[j], k, geo.half_stroke,
                                                          geo.leg_length_mid)]}
        for k in range(len(every[0].t))
    ]  # fmt: skip
    spacing = float(np.median(np.diff(every[0].t))) if len(every[0].t) > 1 else 0.05
    play = {"frame": {"duration": max(round(1000 * spacing), 20), "redraw": True},
            "transition": {"duration": 0}, "fromcurrent": True, "mode": "immediate"}  # fmt: skip
    still = {"frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0},
             "mode": "immediate"}  # fmt: skip
    layout["updatemenus"] = [
        {"type": "buttons", "direction": "left", "x": 0.0, "y": 0.0, "xanchor": "left",
         "yanchor": "top", "pad": {"t": 30, "r": 10}, "showactive": False,
         "buttons": [{"label": "▶ play", "method": "animate", "args": [None, play]},
                     {"label": "❚❚ pause", "method": "animate", "args": [[None], still]}]}
    ]  # fmt: skip
    layout["sliders"] = [
        {"x": 0.16, "len": 0.84, "y": 0.0, "yanchor": "top", "pad": {"t": 20},
         "currentvalue": {"prefix": "t = ", "suffix": " s", "font": {"color": "#222"}},
         # a label per frame would overlap: the current one shows above the slider
         "font": {"color": "rgba(0, 0, 0, 0)"}, "ticklen": 3,
         "steps": [{"label": f"{t:.2f}", "method": "animate",
                    "args": [[str(k)], still]} for k, t in enumerate(every[0].t)]}
    ]  # fmt: skip
    return {"data": data, "layout": layout, "frames": frame_list}
