"""report.html: a board in one self-contained page, for a browser with no network.

The page holds the ranked table (sortable, filtered by algorithm and scenario, with each
metric's 95% interval over seeds), J per row with its interval, and per scenario one Plotly
figure of the sensed signals, the sensed errors and the platform motion: zoom and pan on a
shared time axis, and one legend per figure that stays at the top of the window while any of
its nine panels is in view; a click on a row's entry hides or shows that row in all of them.
No two rows of a figure share both colour and dash, however many there are. The run's machine
and mcabench version head the page. On a hexapod board each scenario also has its legs'
figure (length against the stroke, speed against the limit, per row) and a 3D view of the
rig moving, with a time slider (:mod:`mcabench.hexapod_figures`).

plotly.js comes from the plotly package, inlined gzip-compressed (4.8 MB of script become
about 2 MB of text; the page unpacks it with the browser's ``DecompressionStream``), so the
file stays under 5 MB. The traces are decimated for display (:func:`minmax_decimate`: each
bucket keeps its lowest and highest sample, so peaks and limit crossings stay exact); the
full signals stay in ``trajectories/``.

The module is over 500 lines because the page is one piece: its figures, their legends and
its table are tied together by the template's element ids and the rows' styles, and a change
to one is checked against the others (tests/framework/test_report_browser.py).
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from importlib.resources import files
from pathlib import Path
from string import Template
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mcabench.axes import AXIS_PAIRS
from mcabench.channels import labels
from mcabench.figure_runs import (
    OFF_SCALE,
    CostInterval,
    LineStyle,
    ScenarioRuns,
    ShownRun,
    cost_intervals,
    line_styles,
    log_ticks,
    row_label,
    scenario_runs,
    workspace_of,
)
from mcabench.hexapod_figures import (
    FRAMES_MAX,
    LEG_COLOURS,
    SCENES_MAX,
    HexapodScenario,
    board_groups,
    frames_for,
    hexapod_scenarios,
    pose_figure,
    row_name,
)
from mcabench.hexapod_workspace import geometry_phrase
from mcabench.leaderboard import channel_names
from mcabench.results import atomic_write_text, read_results, safe_name
from mcabench.types import Workspace

POINTS_BUDGET = 200_000
"""Samples drawn in all the report's traces together (about 1.1 MB of data) for any size of
board; each trace gets an equal share, within :data:`BUCKETS_RANGE`."""

BUCKETS_RANGE = (150, 1000)
"""Fewest and most decimation buckets per trace (two samples each)."""

LINE_WIDTH = 1.3
"""Width of a row's traces, px."""

TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("tuning_cost", "J", "{:.4f}"),
    ("sensed_{f}_rmse", "f RMSE m/s²", "{:.3f}"),
    ("sensed_{w}_rmse_deg_s", "ω RMSE deg/s", "{:.3f}"),
    ("sensed_{f}_pearson", "f r", "{:.3f}"),
    ("sensed_{w}_pearson", "ω r", "{:.3f}"),
    ("false_cue_fraction", "false cues", "{:.3f}"),
    ("incongruence_rating_mean", "rating", "{:.2f}"),
    ("max_abs_{p}", "max |y| m", "{:.3f}"),
    ("workspace_violations", "viol.", "{:.0f}"),
    ("step_latency_us.p99", "p99 µs", "{:.1f}"),
)
"""Metric columns of the report's table: (summary name or per-channel template of
:func:`~mcabench.leaderboard.channel_names`, header, format). A row of a combined run
shows the longitudinal then the lateral value, as the text table does."""

FloatArray = NDArray[np.float64]
Signal = Callable[[ShownRun], FloatArray]


def minmax_decimate(t: FloatArray, y: FloatArray, buckets: int) -> tuple[FloatArray, FloatArray]:
    """``(t, y)`` reduced to at most ``2 * buckets + 2`` of its own samples.

    The samples are cut into ``buckets`` runs of equal length; each run keeps its lowest and
    its highest sample, in time order, and the first and last samples are kept. Every kept
    point is a sample of the input, and the input's extremes are among them.
    """
    n = len(y)
    if n <= 2 * buckets + 2:
        return t, y
    size = math.ceil(n / buckets)
    blocks = np.concatenate((y, np.full(buckets * size - n, y[-1]))).reshape(buckets, size)
    base = np.arange(buckets) * size
    keep = np.concatenate(
        ([0, n - 1], base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1))
    )
    keep = np.unique(np.minimum(keep, n - 1))
    return t[keep], y[keep]


def _typed(values: FloatArray) -> dict[str, str]:
    """plotly.js's typed-array form: float32, base64 (a third of the size of JSON numbers)."""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return {"dtype": "f4", "bdata": base64.b64encode(data).decode("ascii")}


def _panels(workspace: Workspace, pair: str) -> list[tuple[str, str, Signal, float | None, str]]:
    """(title, unit, signal, ±line, line kind) of every panel of a scenario's figure."""
    lab = labels(pair)
    d = math.degrees(1.0)

    def platform(attr: str, scale: float = 1.0) -> Signal:
        return lambda r: np.asarray(getattr(r.trajectory.platform, attr)) * scale

    def deg(x: float | None) -> float | None:
        return None if x is None else math.degrees(x)

    spec = AXIS_PAIRS[pair]
    thr_f, thr_w = spec.force_threshold, math.degrees(spec.rate_threshold)
    f, w = lab["f"], lab["w"]
    force = [
        (f"sensed specific force {f}; black: vehicle", "m/s²", lambda r: r.sensed.f_m, None, ""),
        (f"sensed {f} error, simulator − vehicle", "m/s²", lambda r: r.sensed.f_error,
         thr_f, "threshold"),
    ] if spec.force else []  # fmt: skip
    rate = [
        (f"sensed rate {w}; black: vehicle", "deg/s", lambda r: r.sensed.omega_m * d, None,
         ""),
        (f"sensed {w} error, simulator − vehicle", "deg/s", lambda r: r.sensed.omega_error * d,
         thr_w, "threshold"),
    ] if spec.rate else []  # fmt: skip
    translation = [
        (f"platform {lab['position']}", "m", platform("position"), workspace.position_max,
         "limit"),
        (f"platform {lab['v']}", "m/s", platform("velocity"), workspace.velocity_max, "limit"),
        (f"platform {lab['a']}", "m/s²", platform("acceleration"), workspace.acceleration_max,
         "limit"),
    ] if spec.translation else []  # fmt: skip
    tilt = [
        (f"platform {lab['angle']}", "deg", platform("tilt", d), deg(workspace.tilt_max),
         "limit"),
        (f"platform {lab['rate']}", "deg/s", platform("tilt_rate", d),
         deg(workspace.tilt_rate_max), "limit"),
    ] if spec.tilt else []  # fmt: skip
    # The order of the figures of an axis pair: forces and rates, then errors, then motion.
    sensed = [force[0], rate[0], force[1], rate[1]] if force and rate else force + rate
    # What a person would report of the whole run (mcabench.perception), on every figure.
    rating = [("predicted incongruence rating, 0-10 (all groups)", "0-10",
               lambda r: r.rating if r.rating is not None else np.zeros(len(r.trajectory.t)),
               None, "")]  # fmt: skip
    return [*sensed, *translation, *tilt, *rating]


def _legend_name(run: ShownRun) -> str:
    if run.identical_to is None:
        return run.label
    return f"{run.label} (identical to {run.identical_to})"


def plotly_dash(style: LineStyle, width: float = LINE_WIDTH) -> str:
    """plotly.js's ``line.dash`` of ``style`` for a line ``width`` px wide (``"solid"`` or
    a dash length list, ``"5.2px,3.9px"``)."""
    if not style.dashes:
        return "solid"
    return ",".join(f"{d * width:.3g}px" for d in style.dashes)


def legend_entries(shown: ScenarioRuns) -> list[dict[str, str]]:
    """The figure's legend: the vehicle, then every row with its legend group, name,
    colour and dash (as in :func:`plotly_dash`)."""
    styles = line_styles([r.identical_to is not None for r in shown.runs])
    vehicle = {"group": "vehicle", "name": "vehicle", "colour": "black", "dash": "solid"}
    return [vehicle] + [
        {"group": r.label, "name": _legend_name(r), "colour": st.colour, "dash": plotly_dash(st)}
        for r, st in zip(shown.runs, styles, strict=True)
    ]


def _legend_html(plot_id: str, entries: Sequence[dict[str, str]]) -> str:
    """The HTML legend of a figure: one button per legend group, with its line drawn in
    SVG; it stays at the top of the window while any panel of the figure is in view."""
    e = html.escape
    buttons = []
    for entry in entries:
        dash = "" if entry["dash"] == "solid" else entry["dash"].replace("px", "")
        width = "2.5" if entry["group"] == "vehicle" else "2"
        buttons.append(
            f'<button type="button" data-group="{e(entry["group"])}" aria-pressed="true">'
            f'<svg width="28" height="10" aria-hidden="true"><line x1="0" y1="5" x2="28" y2="5"'
            f' stroke="{e(entry["colour"])}" stroke-width="{width}"'
            + (f' stroke-dasharray="{e(dash)}"' if dash else "")
            + f"/></svg>{e(entry['name'])}</button>"
        )
    return (
        f'<div class="row-legend" id="legend-{e(plot_id)}" data-plot="{e(plot_id)}">'
        f"{''.join(buttons)}</div>"
    )


def scenario_figure(shown: ScenarioRuns, workspace: Workspace, buckets: int) -> dict[str, Any]:
    """Plotly figure (``data``, ``layout``) of one scenario: nine panels on one time axis;
    a row's traces share a legend group, so its entry of the page's legend
    (:func:`legend_entries`) toggles it in every panel. Every trace of a row has the row's
    colour and dash, and no two rows share both."""
    panels = _panels(workspace, shown.pair)
    n = len(panels)
    gap, height = 0.025, 190
    span = (1.0 - gap * (n - 1)) / n
    styles = line_styles([r.identical_to is not None for r in shown.runs])
    data: list[dict[str, Any]] = []
    layout: dict[str, Any] = {
        "height": height * n + 120,
        "margin": {"l": 70, "r": 20, "t": 40, "b": 50},
        "hovermode": "closest",
        "showlegend": False,  # the page's legend serves every panel (_legend_html)
        "shapes": [],
        "annotations": [],
        "title": {"text": f"{shown.title}, {shown.seed_text}", "x": 0.01},
    }
    for i, (title, unit, signal, line, kind) in enumerate(panels):
        axis = "" if i == 0 else str(i + 1)
        top = 1.0 - i * (span + gap)
        values = [signal(r) for r in shown.runs]
        peak = max(float(np.max(np.abs(v))) for v in values)
        if i < 2:  # the vehicle's sensed signals, under the rows
            ref = shown.runs[0].sensed
            v = ref.f_v if i == 0 else np.rad2deg(ref.omega_v)
            peak = max(peak, float(np.max(np.abs(v))))
            tv, yv = minmax_decimate(shown.runs[0].trajectory.t, v, buckets)
            data.append(
                {
                    "type": "scatter", "mode": "lines", "x": _typed(tv), "y": _typed(yv),
                    "xaxis": f"x{axis}", "yaxis": f"y{axis}", "name": "vehicle",
                    "legendgroup": "vehicle", "showlegend": False,
                    "line": {"color": "black", "width": 2.5, "dash": "solid"},
                }
            )  # fmt: skip
        for run, y, look in zip(shown.runs, values, styles, strict=True):
            tt, yy = minmax_decimate(run.trajectory.t, y, buckets)
            data.append(
                {
                    "type": "scatter", "mode": "lines", "x": _typed(tt), "y": _typed(yy),
                    "xaxis": f"x{axis}", "yaxis": f"y{axis}", "name": _legend_name(run),
                    "legendgroup": run.label, "showlegend": False,
                    "line": {"color": look.colour, "width": LINE_WIDTH,
                             "dash": plotly_dash(look)},
                }
            )  # fmt: skip
        y_axis: dict[str, Any] = {
            "domain": [max(0.0, top - span), top],
            "title": {"text": unit, "font": {"size": 11}},
            "zeroline": False,
        }
        if line is not None:
            colour, style = ("grey", "dash") if kind == "threshold" else ("#d62728", "dot")
            for sign in (1, -1):
                layout["shapes"].append(
                    {
                        "type": "line", "xref": f"x{axis} domain", "x0": 0, "x1": 1,
                        "yref": f"y{axis}", "y0": sign * line, "y1": sign * line,
                        "line": {"color": colour, "dash": style, "width": 1.2},
                    }
                )  # fmt: skip
            what = "perception threshold" if kind == "threshold" else "workspace limit"
            if peak > 0 and line > OFF_SCALE * peak:
                title += f"; {what} ±{line:.4g} {unit}: off scale"
                y_axis["range"] = [-1.1 * peak, 1.1 * peak]
            else:
                shown_as = "grey dashes" if kind == "threshold" else "red dots"
                title += f"; {shown_as}: {what} ±{line:.4g} {unit}"
                y_axis["range"] = [-1.08 * max(line, peak), 1.08 * max(line, peak)]
        layout[f"yaxis{axis}"] = y_axis
        layout[f"xaxis{axis}"] = {
            "anchor": f"y{axis}",
            "matches": None if i == 0 else "x",
            "showticklabels": i == n - 1,
            "title": {"text": "t [s]"} if i == n - 1 else None,
        }
        layout["annotations"].append(
            {
                "text": title, "xref": "paper", "yref": "paper", "x": 0, "y": top,
                "xanchor": "left", "yanchor": "bottom", "showarrow": False,
                "font": {"size": 12},
            }
        )  # fmt: skip
    return {"data": data, "layout": layout}


LEG_BUCKETS = 200
"""Most decimation buckets per leg trace of a hexapod's leg figure (:func:`legs_figure`)."""

LEG_POINTS_BUDGET = 100_000
"""Samples drawn in all the leg figures of a report together (about 0.8 MB); each leg trace
gets an equal share, at most :data:`LEG_BUCKETS` buckets and at least the fewest of
:data:`BUCKETS_RANGE`."""


def _leg_buckets(scenarios: Sequence[HexapodScenario]) -> int:
    traces = sum(12 * len(s.runs) for s in scenarios)
    share = LEG_POINTS_BUDGET // (2 * max(traces, 1))
    return int(min(LEG_BUCKETS, max(BUCKETS_RANGE[0], share)))


def legs_figure(hs: HexapodScenario, buckets: int = LEG_BUCKETS) -> dict[str, Any]:
    """Plotly figure of a hexapod scenario's legs: per row, each leg's ``l_i - l_mid``
    against ``±half_stroke`` and its speed against ``±leg_speed_max`` (red dots), on one time
    axis; a leg's legend entry hides or shows it in every panel."""
    geo = hs.geometry
    panels = [
        panel
        for run in hs.runs
        for panel in (
            (f"{row_name(run)}: leg length − l_mid", "m", run, run.stroke, geo.half_stroke,
             "stroke"),
            (f"{row_name(run)}: leg speed", "m/s", run, run.speed, geo.leg_speed_max,
             "speed limit"),
        )
    ]  # fmt: skip
    n = len(panels)
    gap, height = 0.025 if n > 2 else 0.06, 170
    span = (1.0 - gap * (n - 1)) / n
    total = height * n + 140
    data: list[dict[str, Any]] = []
    layout: dict[str, Any] = {
        "height": total, "margin": {"l": 70, "r": 20, "t": 80, "b": 50},
        "hovermode": "closest", "shapes": [], "annotations": [],
        # the legend right of the title: a click on a leg hides it in every panel
        "legend": {"orientation": "h", "x": 1.0, "xanchor": "right", "y": 1.0 + 30 / total,
                   "yanchor": "bottom"},
        "title": {"text": f"{hs.scenario}, {hs.seed_text}: hexapod legs", "x": 0.01},
    }  # fmt: skip
    for i, (title, unit, run, values, limit, what) in enumerate(panels):
        axis = "" if i == 0 else str(i + 1)
        top = 1.0 - i * (span + gap)
        for leg in range(6):
            tt, yy = minmax_decimate(run.t, values[:, leg], buckets)
            data.append(
                {
                    "type": "scatter", "mode": "lines", "x": _typed(tt), "y": _typed(yy),
                    "xaxis": f"x{axis}", "yaxis": f"y{axis}", "name": f"leg {leg + 1}",
                    "legendgroup": f"leg {leg + 1}", "showlegend": i == 0,
                    "line": {"color": LEG_COLOURS[leg], "width": LINE_WIDTH},
                }
            )  # fmt: skip
        for sign in (1, -1):
            layout["shapes"].append(
                {
                    "type": "line", "xref": f"x{axis} domain", "x0": 0, "x1": 1,
                    "yref": f"y{axis}", "y0": sign * limit, "y1": sign * limit,
                    "line": {"color": "#d62728", "dash": "dot", "width": 1.2},
                }
            )  # fmt: skip
        peak = float(np.max(np.abs(values))) if values.size else 0.0
        reach = 1.08 * max(peak, limit)
        layout[f"yaxis{axis}"] = {
            "domain": [max(0.0, top - span), top], "range": [-reach, reach],
            "title": {"text": unit, "font": {"size": 11}}, "zeroline": False,
        }  # fmt: skip
        layout[f"xaxis{axis}"] = {
            "anchor": f"y{axis}", "matches": None if i == 0 else "x",
            "showticklabels": i == n - 1, "title": {"text": "t [s]"} if i == n - 1 else None,
        }  # fmt: skip
        layout["annotations"].append(
            {
                "text": f"{title}; red dots: {what} ±{limit:.4g} {unit}; largest |value| "
                f"{peak:.4g} {unit} ({100 * peak / limit:.1f}%)",
                "xref": "paper", "yref": "paper", "x": 0, "y": top, "xanchor": "left",
                "yanchor": "bottom", "showarrow": False, "font": {"size": 12},
            }
        )  # fmt: skip
    return {"data": data, "layout": layout}


def hexapod_section(
    hs: HexapodScenario, buckets: int = LEG_BUCKETS, frames: int = FRAMES_MAX
) -> tuple[str, list[dict[str, Any]]]:
    """The HTML of a hexapod scenario's section and its two figures: the legs
    (:func:`legs_figure`, ``buckets`` per trace) and the pose (``frames`` at most,
    :func:`mcabench.hexapod_figures.pose_figure`)."""
    e = html.escape
    key = safe_name(hs.scenario)
    legs_id, pose_id = f"legs-{key}", f"pose-{key}"
    left = len(hs.runs) - SCENES_MAX
    more = (
        f" The first {SCENES_MAX} rows are shown; all are in the figure above." if left > 0 else ""
    )
    text = (
        f'<section id="hexapod-{e(key)}"><h2>{e(hs.scenario)} · hexapod legs</h2>'
        f'<p class="hint">{e(hs.seed_text)} shown, on {e(hs.geometry.name)}. Each leg\'s length '
        "less the middle of its stroke, and its speed, per row, against the stroke and the "
        "speed limit (red dots). Click a leg in the legend to hide or show it in every panel."
        f'</p><div class="plot" id="{e(legs_id)}"></div>'
        f"<h3>{e(hs.scenario)} · the platform's pose</h3>"
        '<p class="hint">Base joints (grey), platform joints and a mark towards the front '
        "(black), legs coloured by the share of the half stroke they use. Press play (real "
        "time) or drag the slider; drag a scene to turn it, scroll to zoom. The frames include "
        f"each row's worst moment of stroke and of speed.{e(more)}</p>"
        f'<div class="plot" id="{e(pose_id)}"></div></section>'
    )
    figures = [{"id": legs_id, **legs_figure(hs, buckets)},
               {"id": pose_id, **pose_figure(hs, frames)}]  # fmt: skip
    return text, figures


def _log_axis(lo: float, hi: float) -> dict[str, Any]:
    """A log axis over ``lo``..``hi`` with a margin, its ticks at
    :func:`~mcabench.figure_runs.log_ticks` labelled in full (plotly labels the 2 and 5 of a
    decade as bare digits, and a panel within one decade would show one label)."""
    values = log_ticks(lo / 1.1, hi * 1.1)
    return {
        "type": "log",
        "tickvals": values,
        "ticktext": [f"{v:.3g}" for v in values],
        "range": [math.log10(values[0]), math.log10(values[-1])],
    }


def comparison_figure(costs: Sequence[CostInterval]) -> dict[str, Any]:
    """J per row with its 95% interval, one panel per scenario, best at the top; red: the
    row left the workspace; a point without a bar: one seed."""
    scenarios = sorted({c.scenario for c in costs if c.mean is not None})
    m = max(len(scenarios), 1)
    gap = 0.12 if m > 1 else 0.0
    width = (1.0 - gap * (m - 1)) / m
    rows = max((sum(c.scenario == s and c.mean is not None for c in costs) for s in scenarios),
               default=1)  # fmt: skip
    data: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    layout: dict[str, Any] = {
        "height": 110 + 30 * rows,
        "margin": {"l": 170, "r": 20, "t": 40, "b": 50},
        "showlegend": False,
        "annotations": annotations,
    }
    for i, scenario in enumerate(scenarios):
        mine = [c for c in costs if c.scenario == scenario and c.mean is not None]
        axis = "" if i == 0 else str(i + 1)
        means = [float(c.mean or 0.0) for c in mine]
        # one seed: no interval, the bar has length 0
        lo = [c.ci95[0] if c.ci95 and c.n > 1 else x for c, x in zip(mine, means, strict=True)]
        hi = [c.ci95[1] if c.ci95 and c.n > 1 else x for c, x in zip(mine, means, strict=True)]
        data.append(
            {
                "type": "scatter", "mode": "markers", "x": means, "y": [c.label for c in mine],
                "xaxis": f"x{axis}", "yaxis": f"y{axis}", "name": scenario,
                "error_x": {
                    "type": "data", "symmetric": False,
                    "array": [h - x for h, x in zip(hi, means, strict=True)],
                    "arrayminus": [x - low for low, x in zip(lo, means, strict=True)],
                    "color": "#555", "thickness": 1.5, "width": 5,
                },
                "marker": {
                    "size": 9,
                    "color": ["#d62728" if "violated" in c.status else "#1f77b4" for c in mine],
                },
                "customdata": [
                    [low, high, c.n, c.status] for low, high, c in zip(lo, hi, mine, strict=True)
                ],
                "hovertemplate": "%{y}<br>J %{x:.4f}<br>95%: %{customdata[0]:.4f} .. "
                "%{customdata[1]:.4f}<br>seeds %{customdata[2]}, %{customdata[3]}<extra></extra>",
            }
        )  # fmt: skip
        seeds = max(c.n for c in mine)
        layout[f"xaxis{axis}"] = {
            "domain": [i * (width + gap), i * (width + gap) + width],
            "anchor": f"y{axis}",
            **(_log_axis(min(lo), max(hi)) if min(means) > 0 else {"type": "linear"}),
            "title": {"text": "J (lower is better)"},
        }
        layout[f"yaxis{axis}"] = {
            "anchor": f"x{axis}",
            "autorange": "reversed",  # best at the top
            "type": "category",
        }
        annotations.append(
            {
                "text": f"{scenario} ({seeds} seed{'s' if seeds != 1 else ''})",
                "xref": f"x{axis} domain", "yref": "paper", "x": 0.5, "y": 1.0,
                "yanchor": "bottom", "showarrow": False, "font": {"size": 13},
            }
        )  # fmt: skip
    return {"data": data, "layout": layout}


def _metric_cell(entries: Sequence[tuple[str, dict[str, Any] | None]], fmt: str) -> str:
    """One table cell from ``(axis, metric)`` per channel: the mean with its interval
    beneath when there are several seeds; on a combined row one line per channel, each
    led by its axis (``x``, ``y``); sorted by the first channel's mean. As in the text
    table, ``-``: the row has no such metric (unsupported, failed); ``null``: the metric
    is undefined (the correlation of a row that never moves)."""
    if all(m is None for _, m in entries):
        return '<td data-sort="">-</td>'
    texts = []
    for axis, m in entries:
        lead = f'<span class="ax">{axis}</span>' if len(entries) > 1 else ""
        mean = None if m is None else m.get("mean")
        if m is None or mean is None:
            texts.append(f'<span class="ch">{lead}{"-" if m is None else "null"}</span>')
            continue
        ci, n = m.get("ci95"), m.get("n", 0)
        interval = (
            f'<span class="ci">[{fmt.format(ci[0])}, {fmt.format(ci[1])}]</span>'
            if ci and n > 1 and ci[0] != ci[1]  # no spread (every seed 0 violations, say)
            else ""
        )
        texts.append(f'<span class="ch">{lead}{fmt.format(mean)}{interval}</span>')
    first = entries[0][1] or {}
    sort = "" if first.get("mean") is None else repr(first["mean"])
    kind = ' class="pairs"' if len(entries) > 1 else ""
    return f'<td data-sort="{sort}"{kind}>{"".join(texts)}</td>'


def _channels(template: str, metrics: dict[str, Any]) -> list[tuple[str, dict[str, Any] | None]]:
    """``(axis, metric)`` of each channel a column's template stands for in a group."""
    names = channel_names(template, metrics)
    axis = {
        template.format(f=ax.force, w=ax.rate, p=ax.position): ax.position or ax.name
        for ax in AXIS_PAIRS.values()
    }
    return [(axis.get(n, ""), metrics.get(n)) for n in names]


def _status(statuses: dict[str, int]) -> str:
    if len(statuses) == 1:
        return next(iter(statuses))
    return ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))


def _headers(doc: dict[str, Any]) -> list[str]:
    """The metric columns' headers; the position column names both axes when a row has
    the longitudinal pair."""
    longitudinal = any("sensed_f_x_rmse" in g["metrics"] for g in doc["summary"])
    return [h.replace("|y|", "|x|, |y|") if longitudinal else h for _, h, _ in TABLE_COLUMNS]


def table_html(doc: dict[str, Any]) -> str:
    """``<tbody>`` rows of the ranked table, in the order of
    :func:`~mcabench.figure_runs.cost_intervals`; each metric cell holds the mean, its
    interval beneath when there are several seeds, and its value for sorting. Rows without
    J (unsupported, failed) come last and have no rank."""
    groups = {(g["scenario"], row_label(g["algorithm"], g["preview"])): g for g in doc["summary"]}
    ranks: dict[str, int] = {}
    lines = []
    for c in cost_intervals(doc):
        g = groups[(c.scenario, c.label)]
        rank = ""
        if c.mean is not None:
            ranks[c.scenario] = ranks.get(c.scenario, 0) + 1
            rank = str(ranks[c.scenario])
        status = _status(g["statuses"])
        e = html.escape
        cells = [
            f'<td class="name">{e(g["scenario"])}</td><td data-sort="{rank}">{rank or "-"}</td>',
            f'<td class="name">{e(g["algorithm"])}</td><td class="name">{e(g["preview"])}</td>',
            f'<td data-sort="{len(g["seeds"])}">{len(g["seeds"])}</td>'
            f'<td class="name status">{e(status)}</td>',
        ]
        for template, _, fmt in TABLE_COLUMNS:
            cells.append(_metric_cell(_channels(template, g["metrics"] or {}), fmt))
        kind = "violated" if "violated" in status else (status if c.mean is None else "ok")
        lines.append(
            f'<tr class="{kind}" data-algorithm="{e(g["algorithm"])}" '
            f'data-scenario="{e(g["scenario"])}">{"".join(cells)}</tr>'
        )
    return "\n".join(lines)


def _header(doc: dict[str, Any]) -> str:
    e = html.escape
    m = doc.get("machine", {})
    s = doc.get("settings", {})
    ws = s.get("workspace", {})
    steal = m.get("steal_share")
    state = "" if doc.get("complete", True) else "; <strong>incomplete board</strong>"
    if doc.get("interrupted"):
        state += f" (interrupted by {e(str(doc['interrupted']))})"
    lines = [
        f"mcabench {e(str(doc.get('mcabench_version')))}, commit "
        f"<code>{e(str(doc.get('git_sha') or 'unknown'))}</code>{state}.",
        f"Machine: {e(str(m.get('cpu') or m.get('machine')))}, {m.get('cores')} cores, "
        f"{e(str(m.get('system')))} {e(str(m.get('machine')))}, Python {e(str(m.get('python')))}"
        f", numpy {e(str(m.get('numpy')))}"
        + (
            f"; the hypervisor took {100 * steal:.1f}% of the CPU time during the board."
            if steal is not None
            else "."
        ),
        f"Settings: dt {s.get('dt')} s, vestibular model <code>{e(str(s.get('vestibular')))}"
        f"</code>, workspace {e(workspace_phrase(ws))}.",
    ]
    return "\n".join(f'<p class="meta">{line}</p>' for line in lines)


def workspace_phrase(ws: dict[str, Any]) -> str:
    """results.json's ``settings.workspace`` in one phrase, angles in degrees as the plots
    draw them (``|y| (and |x|) ≤ 1.2 m, |φ| (and |θ|) ≤ 90°``); a hexapod's legs
    (:func:`mcabench.hexapod_workspace.geometry_phrase`)."""
    if ws.get("kind") == "hexapod":
        return geometry_phrase(ws.get("geometry") or {})
    default = Workspace()
    if ws.get("kind") == "disc":
        parts = [f"√(x² + y²) ≤ {ws.get('radius')} m"]
    else:
        parts = [f"|y| (and |x|) ≤ {ws.get('y_max', default.y_max)} m"]
    parts.append(f"|φ| (and |θ|) ≤ {math.degrees(ws.get('phi_max', default.phi_max)):.4g}°")
    for key, what, unit in (("v_max", "|v|", "m/s"), ("a_max", "|a|", "m/s²")):
        if ws.get(key) is not None:
            parts.append(f"{what} ≤ {ws[key]} {unit}")
    if ws.get("omega_max") is not None:
        parts.append(f"tilt rate ≤ {math.degrees(ws['omega_max']):.4g} deg/s")
    return ", ".join(parts)


@lru_cache(maxsize=1)
def plotly_bundle() -> tuple[str, str]:
    """``(version, base64 of gzip of plotly.min.js)`` from the installed plotly package."""
    import plotly
    from plotly.offline import get_plotlyjs

    packed = gzip.compress(get_plotlyjs().encode("utf-8"), compresslevel=6, mtime=0)
    return plotly.__version__, base64.b64encode(packed).decode("ascii")


def _buckets(shown: Sequence[ScenarioRuns]) -> int:
    traces = sum(len(s.runs) * len(_panels(Workspace(), s.pair)) + 2 for s in shown)
    lo, hi = BUCKETS_RANGE
    return int(min(hi, max(lo, POINTS_BUDGET // (2 * max(traces, 1)))))


def _script_json(value: Any) -> str:
    """JSON safe inside a ``<script>`` element."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def write_report(board_dir: str | Path) -> Path:
    """Write ``board_dir/report.html`` from its results.json and trajectories; returns its
    path."""
    folder = Path(board_dir)
    doc = read_results(folder)
    with board_groups(doc):
        return _write_report(folder, doc)


def _write_report(folder: Path, doc: dict[str, Any]) -> Path:
    shown = scenario_runs(doc, folder)
    workspace = workspace_of(doc)
    buckets = _buckets(shown)
    e = html.escape
    figures = [{"id": "comparison", **comparison_figure(cost_intervals(doc))}]
    sections = []
    hexapod = {h.scenario: h for h in hexapod_scenarios(doc, folder, shown)}
    leg_buckets, frames = _leg_buckets(list(hexapod.values())), frames_for(list(hexapod.values()))
    for k, s in enumerate(shown):
        plot_id = f"plot-{s.key}"
        figures.append({"id": plot_id, **scenario_figure(s, workspace, buckets)})
        identical = [f"{r.label} = {r.identical_to}" for r in s.runs if r.identical_to]
        note = f" Identical motion: {e(', '.join(identical))} (drawn dashed)." if identical else ""
        sections.append(
            f'<section id="scenario-{e(s.key)}"><h2>{e(s.title)}</h2>'
            f'<p class="hint">{e(s.seed_text)} shown.{note} Click a legend entry to hide or '
            "show that row in every panel; drag to zoom, double-click to zoom out.</p>"
            f"{_legend_html(plot_id, legend_entries(s))}"
            f'<div class="plot" id="{e(plot_id)}"></div></section>'
        )
        # A hexapod's legs and pose follow the scenario's last figure (one per pair).
        if s.scenario in hexapod and (k + 1 == len(shown) or shown[k + 1].scenario != s.scenario):
            text, hexapod_figures = hexapod_section(hexapod[s.scenario], leg_buckets, frames)
            sections.append(text)
            figures += hexapod_figures
    failed = [
        f"<li>{e(r['algorithm'])} on {e(r['scenario'])} (seed {r['seed']}): "
        f"{e(r.get('error') or '')}</li>"
        for r in doc["runs"]
        if r["status"] == "failed"
    ]
    algorithms = sorted({g["algorithm"] for g in doc["summary"]})
    scenarios = sorted({g["scenario"] for g in doc["summary"]})
    version, bundle = plotly_bundle()
    page = Template(files("mcabench").joinpath("report_template.html").read_text("utf-8"))
    text = page.substitute(
        title=e(f"mcabench board: {folder.resolve().name}"),
        header=_header(doc),
        headers="".join(f'<th data-type="number">{e(h)}</th>' for h in _headers(doc)),
        rows=table_html(doc),
        n_rows=len(doc["summary"]),
        algorithm_options="".join(f"<option>{e(a)}</option>" for a in algorithms),
        scenario_options="".join(f"<option>{e(s)}</option>" for s in scenarios),
        failures=f'<ul class="failures">{"".join(failed)}</ul>' if failed else "",
        sections="\n".join(sections),
        samples=2 * buckets + 2,
        plotly_version=e(version),
        plotly_gz=bundle,
        figures=_script_json(figures),
    )
    path = folder / "report.html"
    atomic_write_text(path, text)
    return path
