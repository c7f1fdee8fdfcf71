"""The record of one run: reference, platform motion and step timing, step by step."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mcabench.constants import GRAVITY
from mcabench.platform import PlatformTrajectory

if TYPE_CHECKING:
    import pandas as pd

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """One run, sample ``k`` being the reference of step ``k`` and the motion it produced.

    Attributes
    ----------
    dt : float
        Step length, s.
    f_v, omega_v : ndarray, shape (n,)
        Vehicle reference: specific force (m/s^2) and roll rate (rad/s).
    platform : PlatformTrajectory
        Platform state after each step (y m, v m/s, a m/s^2, phi rad, omega rad/s).
    latency_ns : ndarray of int64, shape (n,)
        Wall time of each ``step()`` call, ns.
    cpu_ns : ndarray of int64, shape (n,), optional
        CPU time of the thread during each ``step()`` call, ns (time spent preempted by
        other processes is in ``latency_ns`` only).
    self_ns : ndarray of int64, shape (n,), optional
        The algorithm's own timing of each ``step()`` call, ns, as it reported it from its
        process (a secondary figure: the algorithm could report anything).
    warmup_steps : int
        Leading steps left out of the latency statistics.
    g : float
        Gravity, m/s^2.
    """

    dt: float
    f_v: FloatArray
    omega_v: FloatArray
    platform: PlatformTrajectory
    latency_ns: NDArray[np.int64]
    warmup_steps: int = 0
    g: float = GRAVITY
    cpu_ns: NDArray[np.int64] | None = None
    self_ns: NDArray[np.int64] | None = None

    @property
    def n_steps(self) -> int:
        """Number of steps."""
        return len(self.f_v)

    @property
    def t(self) -> FloatArray:
        """Time of each sample, s."""
        return np.asarray(np.arange(self.n_steps) * self.dt, dtype=np.float64)

    @property
    def f_m(self) -> FloatArray:
        """Simulator specific force at the head, ``a + g sin(phi)``, m/s^2."""
        return self.platform.a + self.g * np.sin(self.platform.phi)

    @property
    def omega_m(self) -> FloatArray:
        """Simulator roll rate, rad/s."""
        return self.platform.omega

    def columns(self) -> dict[str, NDArray[Any]]:
        """All signals by name, for tables and files."""
        p = self.platform
        return {
            "t": self.t,
            "f_v": self.f_v,
            "omega_v": self.omega_v,
            "f_m": self.f_m,
            "omega_m": self.omega_m,
            "y": p.y,
            "v": p.v,
            "a": p.a,
            "phi": p.phi,
            "latency_ns": self.latency_ns,
        }

    @classmethod
    def of_run(
        cls,
        f_v: FloatArray,
        omega_v: FloatArray,
        states: FloatArray,
        *,
        dt: float,
        g: float,
        latency_ns: NDArray[np.int64],
        cpu_ns: NDArray[np.int64] | None = None,
        self_ns: NDArray[np.int64] | None = None,
        warmup_steps: int = 0,
    ) -> Trajectory:
        """A closed-loop run from its reference and its platform states, ``states`` of
        shape (5, n): y, v, a, phi, omega after each step."""
        y, v, a, phi, omega = states
        return cls(
            dt=dt, f_v=np.array(f_v), omega_v=np.array(omega_v),
            platform=PlatformTrajectory(y=y, v=v, a=a, phi=phi, omega=omega),
            latency_ns=latency_ns, cpu_ns=cpu_ns, self_ns=self_ns,
            warmup_steps=min(warmup_steps, len(f_v)), g=g,
        )  # fmt: skip

    def to_pandas(self) -> pd.DataFrame:
        """The signals as a DataFrame indexed by step (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def save(self, path: str | Path) -> None:
        """Write the run to a compressed ``.npz`` file, signals in float64: scoring the file
        again gives the row's metrics exactly (resume checks that)."""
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
            **timings, **arrays,
        )  # fmt: skip

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save`."""
        with np.load(path) as z:
            f = {
                k: np.asarray(z[k], dtype=np.float64)
                for k in ("f_v", "omega_v", "y", "v", "a", "phi")
            }
            platform = PlatformTrajectory(
                y=f["y"], v=f["v"], a=f["a"], phi=f["phi"],
                omega=np.asarray(z["omega_m"], dtype=np.float64),
            )  # fmt: skip
            return cls(
                dt=float(z["dt"]), f_v=f["f_v"], omega_v=f["omega_v"], platform=platform,
                latency_ns=np.asarray(z["latency_ns"]), warmup_steps=int(z["warmup_steps"]),
                g=float(z["g"]),
                cpu_ns=np.asarray(z["cpu_ns"]) if "cpu_ns" in z.files else None,
                self_ns=np.asarray(z["self_ns"]) if "self_ns" in z.files else None,
            )  # fmt: skip
