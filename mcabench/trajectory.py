"""The record of one run: reference, platform motion and step timing, step by step.

A run carries one track per axis pair the scenario has (:mod:`mcabench.axes`), each in the
pair's cueing frame: the reference force and rate, and the platform's states after each
step, whose acceleration and tilt rate are the commands the algorithm returned
(:func:`replay` integrates them again, with the loop's own step,
:func:`mcabench.platform.advance`).
The head's specific force and body rate of each pair come from all tracks together (on a
combined run the pitch tilts gravity's share of f_y, and the roll turns the pitch rate).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mcabench.axes import AXIS_PAIRS
from mcabench.constants import GRAVITY
from mcabench.platform import PlatformTrajectory, advance, head_signals

if TYPE_CHECKING:
    import pandas as pd

FloatArray = NDArray[np.float64]

_STATE_FIELDS = ("y", "v", "a", "phi", "omega")


@dataclass(frozen=True)
class Track:
    """One axis pair of a run, in the pair's cueing frame (:mod:`mcabench.axes`).

    Attributes
    ----------
    f_v, omega_v : ndarray, shape (n,)
        Vehicle reference: specific force (m/s^2) and rate (rad/s, frame sign).
    platform : PlatformTrajectory
        Platform state of the pair after each step (translation m, m/s, m/s^2; frame tilt
        rad and tilt rate rad/s); ``a`` and ``omega`` are the commands of each step, which
        the platform model holds over it (:class:`~mcabench.platform.Platform`).

    Examples
    --------
    >>> from mcabench.platform import integrate
    >>> platform = integrate(np.ones(3), np.zeros(3), 0.01)
    >>> track = Track(f_v=np.ones(3), omega_v=np.zeros(3), platform=platform)
    >>> track.platform.v
    array([0.01, 0.02, 0.03])
    """

    f_v: FloatArray
    omega_v: FloatArray
    platform: PlatformTrajectory


def _column_names(pair: str) -> dict[str, str]:
    """File and table names of a track's signals. The lateral pair keeps the names runs
    had before axis pairs existed, so earlier trajectory files still load."""
    if pair == "lateral":
        return {n: n for n in ("f_v", "omega_v", "f_m", "omega_m", *_STATE_FIELDS)}
    ax = AXIS_PAIRS[pair]
    return {
        "f_v": f"{ax.force}_v", "omega_v": f"{ax.rate}_v", "f_m": f"{ax.force}_m",
        "omega_m": f"{ax.rate}_m", "y": ax.position, "v": f"v_{ax.position}",
        "a": f"a_{ax.position}", "phi": ax.angle, "omega": f"{ax.angle}_rate",
    }  # fmt: skip


def replay(a: FloatArray, omega: FloatArray, dt: float) -> PlatformTrajectory:
    """The platform states that the commands ``a`` (m/s^2) and ``omega`` (rad/s), shape
    (n,), give from the neutral state: step by step with the closed loop's own
    :func:`~mcabench.platform.advance` on Python floats, so the numbers are the loop's to
    the last bit (a vectorised sum would round differently).

    Examples
    --------
    >>> track = replay(np.ones(100), np.zeros(100), 0.01)
    >>> round(float(track.y[-1]), 4), round(float(track.v[-1]), 4)
    (0.5, 1.0)
    """
    n = len(a)
    y, v, phi = np.empty(n), np.empty(n), np.empty(n)
    yk = vk = pk = 0.0
    for k, (ak, wk) in enumerate(zip(a.tolist(), omega.tolist(), strict=True)):
        yk, vk, pk = advance(yk, vk, pk, ak, wk, dt)
        y[k], v[k], phi[k] = yk, vk, pk
    return PlatformTrajectory(y=y, v=v, a=np.array(a, dtype=np.float64), phi=phi,
                              omega=np.array(omega, dtype=np.float64))  # fmt: skip


@dataclass(frozen=True)
class Trajectory:
    """One run, sample ``k`` being the reference of step ``k`` and the motion it produced.

    Attributes
    ----------
    dt : float
        Step length, s.
    tracks : mapping of str to Track
        One track per axis pair, in the canonical order (:data:`mcabench.axes.AXIS_PAIRS`).
    latency_ns : ndarray of int64, shape (n,)
        Wall time of each step's ``step()`` calls, ns (on a combined run the pairs' calls
        together: the cueing cost of one platform cycle).
    warmup_steps : int
        Leading steps left out of the latency statistics.
    g : float
        Gravity, m/s^2.
    cpu_ns : ndarray of int64, shape (n,), optional
        CPU time of the thread during each step's calls, ns (time spent preempted by other
        processes is in ``latency_ns`` only).
    self_ns : ndarray of int64, shape (n,), optional
        The algorithm's own timing of each step, ns, as it reported it from its process (a
        secondary figure: the algorithm could report anything).

    Examples
    --------
    >>> from mcabench.platform import integrate
    >>> n = 3
    >>> track = integrate(np.ones(n), np.zeros(n), 0.012)
    >>> traj = Trajectory.single(0.012, np.ones(n), np.zeros(n), track, np.zeros(n, np.int64))
    >>> traj.axis_pairs, traj.n_steps, [round(float(x), 4) for x in traj.t]
    (('lateral',), 3, [0.0, 0.012, 0.024])
    >>> list(traj.to_pandas().columns)[:4]
    ['t', 'f_v', 'omega_v', 'f_m']
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = pathlib.Path(folder) / "run.npz"
    ...     traj.save(path)
    ...     Trajectory.load(path).n_steps
    3
    """

    dt: float
    tracks: Mapping[str, Track]
    latency_ns: NDArray[np.int64]
    warmup_steps: int = 0
    g: float = GRAVITY
    cpu_ns: NDArray[np.int64] | None = None
    self_ns: NDArray[np.int64] | None = None
    _head: dict[str, tuple[FloatArray, FloatArray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        unknown = set(self.tracks) - set(AXIS_PAIRS)
        if not self.tracks or unknown:
            raise ValueError(
                f"a trajectory needs tracks of known axis pairs, got {list(self.tracks)}"
            )
        ordered = {p: self.tracks[p] for p in AXIS_PAIRS if p in self.tracks}
        object.__setattr__(self, "tracks", ordered)

    @classmethod
    def single(
        cls,
        dt: float,
        f_v: FloatArray,
        omega_v: FloatArray,
        platform: PlatformTrajectory,
        latency_ns: NDArray[np.int64],
        *,
        pair: str = "lateral",
        **kwargs: Any,
    ) -> Trajectory:
        """A run of one axis pair (``kwargs``: the other fields)."""
        return cls(dt=dt, tracks={pair: Track(f_v, omega_v, platform)}, latency_ns=latency_ns,
                   **kwargs)  # fmt: skip

    @property
    def axis_pairs(self) -> tuple[str, ...]:
        """The pairs of the run, canonical order."""
        return tuple(self.tracks)

    def track(self, pair: str) -> Track:
        """The track of ``pair``; ValueError when the run has none."""
        if pair not in self.tracks:
            raise ValueError(f"the run has no {pair} track (it has {', '.join(self.tracks)})")
        return self.tracks[pair]

    def head(self, pair: str) -> tuple[FloatArray, FloatArray]:
        """Simulator ``(specific force m/s^2, body rate rad/s)`` of ``pair`` at the head,
        frame signs (:func:`mcabench.platform.head_signals`)."""
        if not self._head:
            self._head.update(head_signals({p: t.platform for p, t in self.tracks.items()}, self.g))
        self.track(pair)
        return self._head[pair]

    # -- one-pair view: the fields of a run before axis pairs existed --------------------

    def _only(self) -> str:
        if len(self.tracks) != 1:
            raise ValueError(
                "a combined run has one track per axis pair: use traj.track(pair) and "
                "traj.head(pair)"
            )
        return next(iter(self.tracks))

    @property
    def f_v(self) -> FloatArray:
        """Reference specific force of a one-pair run, m/s^2."""
        return self.tracks[self._only()].f_v

    @property
    def omega_v(self) -> FloatArray:
        """Reference rate of a one-pair run, rad/s (frame sign)."""
        return self.tracks[self._only()].omega_v

    @property
    def platform(self) -> PlatformTrajectory:
        """Platform motion of a one-pair run."""
        return self.tracks[self._only()].platform

    @property
    def f_m(self) -> FloatArray:
        """Simulator specific force of a one-pair run, ``a + g sin(tilt)``, m/s^2."""
        return self.head(self._only())[0]

    @property
    def omega_m(self) -> FloatArray:
        """Simulator rate of a one-pair run, rad/s."""
        return self.head(self._only())[1]

    @property
    def n_steps(self) -> int:
        """Number of steps."""
        return len(self.latency_ns)

    @property
    def t(self) -> FloatArray:
        """Time of each sample, s."""
        return np.asarray(np.arange(self.n_steps) * self.dt, dtype=np.float64)

    def columns(self, *, iso_signs: bool = False) -> dict[str, NDArray[Any]]:
        """All signals by name, for tables and files; ``iso_signs`` turns the longitudinal
        pair's angles and rates from its cueing frame into ISO 8855 signs (theta positive
        nose down), as people read them."""
        out: dict[str, NDArray[Any]] = {"t": self.t}
        for pair, track in self.tracks.items():
            names = _column_names(pair)
            f_m, omega_m = self.head(pair)
            p = track.platform
            sign = AXIS_PAIRS[pair].tilt_sign if iso_signs else 1.0
            signals = {
                "f_v": track.f_v, "omega_v": sign * track.omega_v, "f_m": f_m,
                "omega_m": sign * omega_m, "y": p.y, "v": p.v, "a": p.a, "phi": sign * p.phi,
            }  # fmt: skip
            if pair != "lateral":
                signals["omega"] = sign * p.omega  # the lateral one is omega_m already
            out.update({names[k]: v for k, v in signals.items()})
        out["latency_ns"] = self.latency_ns
        return out

    @classmethod
    def of_run(
        cls,
        references: Mapping[str, tuple[FloatArray, FloatArray]],
        states: Mapping[str, FloatArray],
        *,
        dt: float,
        g: float,
        latency_ns: NDArray[np.int64],
        cpu_ns: NDArray[np.int64] | None = None,
        self_ns: NDArray[np.int64] | None = None,
        warmup_steps: int = 0,
    ) -> Trajectory:
        """A closed-loop run from each pair's reference ``(f_v, omega_v)`` (frame signs) and
        its platform states, shape (5, n): y, v, a, phi, omega after each step (a and omega
        the step's commands)."""
        tracks = {}
        for pair, (f_v, omega_v) in references.items():
            y, v, a, phi, omega = states[pair]
            platform = PlatformTrajectory(y=y, v=v, a=a, phi=phi, omega=omega)
            tracks[pair] = Track(np.array(f_v), np.array(omega_v), platform)
        return cls(
            dt=dt, tracks=tracks, latency_ns=latency_ns, cpu_ns=cpu_ns, self_ns=self_ns,
            warmup_steps=min(warmup_steps, len(latency_ns)), g=g,
        )  # fmt: skip

    def to_pandas(self) -> pd.DataFrame:
        """The signals as a DataFrame indexed by step, ISO 8855 signs (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.columns(iso_signs=True))

    def save(self, path: str | Path) -> None:
        """Write the run to a compressed ``.npz`` file, signals in float64 and frame signs:
        integrating its commands (each pair's ``a`` and ``omega``) again gives the platform
        states to the last bit and scoring them the row's metrics (resume checks both)."""
        cols = self.columns()
        arrays: dict[str, Any] = {
            k: v.astype(np.float64) for k, v in cols.items() if k not in ("t", "latency_ns")
        }
        timings: dict[str, Any] = {
            name: values
            for name, values in (("cpu_ns", self.cpu_ns), ("self_ns", self.self_ns))
            if values is not None
        }
        np.savez_compressed(
            path, dt=np.float64(self.dt), g=np.float64(self.g),
            warmup_steps=np.int64(self.warmup_steps), latency_ns=self.latency_ns,
            axis_pairs=np.array(self.axis_pairs), **timings, **arrays,
        )  # fmt: skip

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save` (a file without ``axis_pairs`` is a lateral
        run of the format before axis pairs)."""
        with np.load(path, allow_pickle=False) as z:
            pairs = [str(p) for p in z["axis_pairs"]] if "axis_pairs" in z.files else ["lateral"]
            tracks = {}
            for pair in pairs:
                names = _column_names(pair)
                f = {k: np.asarray(z[names[k]], dtype=np.float64)
                     for k in ("f_v", "omega_v", "y", "v", "a", "phi")}  # fmt: skip
                rate = names["omega_m"] if pair == "lateral" else names["omega"]
                platform = PlatformTrajectory(
                    y=f["y"], v=f["v"], a=f["a"], phi=f["phi"],
                    omega=np.asarray(z[rate], dtype=np.float64),
                )  # fmt: skip
                tracks[pair] = Track(f["f_v"], f["omega_v"], platform)
            return cls(
                dt=float(z["dt"]), tracks=tracks, latency_ns=np.asarray(z["latency_ns"]),
                warmup_steps=int(z["warmup_steps"]), g=float(z["g"]),
                cpu_ns=np.asarray(z["cpu_ns"]) if "cpu_ns" in z.files else None,
                self_ns=np.asarray(z["self_ns"]) if "self_ns" in z.files else None,
            )  # fmt: skip
