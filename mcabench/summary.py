"""Multi-seed summaries: each metric's mean over seeds with a 95% bootstrap interval.

Rows of one (algorithm, scenario, preview) over several seeds form a group. Following
rliable, a group is reported as the mean over its seeds and a percentile-bootstrap 95%
confidence interval of that mean (seeded, so the same rows give the same interval).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.stats

from mcabench.records import RunResult

N_RESAMPLES = 10_000
CONFIDENCE = 0.95


def bootstrap_ci(
    values: Sequence[float],
    *,
    n_resamples: int = N_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of ``values`` (``scipy.stats.bootstrap``).

    With a single value the interval is that value (no spread to resample).
    """
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    if len(x) == 1 or np.all(x == x[0]):
        return float(x[0]), float(x[0])
    return _bootstrap_ci(tuple(x.tolist()), n_resamples, confidence, seed)


# A board summarises its rows for results.json, leaderboard.md and the printed table, each
# time the same values: one bootstrap (about a millisecond with scipy's checks) per group
# and metric, then the same interval from here.
@functools.lru_cache(maxsize=16384)
def _bootstrap_ci(
    values: tuple[float, ...], n_resamples: int, confidence: float, seed: int
) -> tuple[float, float]:
    ci = scipy.stats.bootstrap(
        (np.array(values),),
        np.mean,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
        vectorized=True,
    ).confidence_interval
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class MetricSummary:
    """Mean over seeds and its 95% interval; ``n`` values entered (nulls left out)."""

    mean: float | None
    ci95: tuple[float, float] | None
    n: int

    def to_json(self) -> dict[str, Any]:
        """JSON form."""
        return {"mean": self.mean, "ci95": list(self.ci95) if self.ci95 else None, "n": self.n}


@dataclass(frozen=True)
class GroupSummary:
    """All seeds of one (algorithm, scenario, preview)."""

    algorithm: str
    scenario: str
    preview: str
    seeds: tuple[int, ...]
    statuses: dict[str, int]
    metrics: dict[str, MetricSummary] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """``ok`` / ``violated`` / ``failed`` when all agree, else counts (``2 ok, 1 failed``)."""
        if len(self.statuses) == 1:
            return next(iter(self.statuses))
        return ", ".join(f"{n} {s}" for s, n in sorted(self.statuses.items()))

    def to_json(self) -> dict[str, Any]:
        """The results.json ``summary`` entry."""
        return {
            "algorithm": self.algorithm,
            "scenario": self.scenario,
            "preview": self.preview,
            "seeds": list(self.seeds),
            "statuses": self.statuses,
            "metrics": {k: v.to_json() for k, v in self.metrics.items()},
        }


def _scalar_metrics(row: RunResult) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for name, value in (row.metrics or {}).items():
        if isinstance(value, dict):  # step_latency_us
            for k, v in value.items():
                out[f"{name}.{k}"] = v
        else:
            out[name] = value
    return out


def summarise(rows: Iterable[RunResult]) -> list[GroupSummary]:
    """One :class:`GroupSummary` per (algorithm, scenario, preview), in first-seen order."""
    groups: dict[tuple[str, str, str], list[RunResult]] = {}
    for r in rows:
        groups.setdefault((r.algorithm, r.scenario, r.preview), []).append(r)
    out = []
    for (alg, sc, preview), members in groups.items():
        statuses: dict[str, int] = {}
        for r in members:
            statuses[r.status] = statuses.get(r.status, 0) + 1
        values: dict[str, list[float]] = {}
        names: list[str] = []
        for r in members:
            for name, v in _scalar_metrics(r).items():
                if name not in values:
                    values[name] = []
                    names.append(name)
                if v is not None:
                    values[name].append(float(v))
        metrics = {}
        for name in names:
            vals = values[name]
            if vals:
                metrics[name] = MetricSummary(float(np.mean(vals)), bootstrap_ci(vals), len(vals))
            else:
                metrics[name] = MetricSummary(None, None, 0)
        seeds = tuple(sorted(r.seed for r in members))
        out.append(GroupSummary(alg, sc, preview, seeds, statuses, metrics))
    return out
