"""The cueing interface: the types every algorithm, scenario and the runner share.

All quantities are SI (m, s, rad, m/s^2, rad/s) on ISO 8855 axes (x forward, y left,
z up; positive roll lowers the right side). See docs/metrics.md for the sign convention.
The module is over 500 lines because it is the whole interface in one place, each class
with its Examples section.

Timing convention of one step ``k`` (the runner and every algorithm follow it):

- the algorithm receives the platform state at ``t_k`` and the reference ``f_v[k]``,
  ``omega_v[k]`` that the motion of this step should reproduce, plus ``preview`` rows for
  ``k+1 .. k+n``;
- it returns a :class:`PlatformCommand` held over ``[t_k, t_k + dt)``;
- the platform integrates it, and the simulator's specific force of step ``k`` is
  ``a_k + g sin(phi_{k+1})``, compared with ``f_v[k]``.

So the reference of "now" is already the target one step ahead of the platform state: the
seed paper's state vector holds ``f_v(t+1)`` for exactly this reason.
"""

from __future__ import annotations

import hashlib
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from mcabench.axes import AXIS_PAIRS
from mcabench.constants import GRAVITY
from mcabench.offline import OfflineCommand

if TYPE_CHECKING:
    from mcabench.vestibular import VestibularModel

PreviewMode = Literal["oracle", "hold", "none", "whole-run"]
"""What an algorithm sees of the future, recorded in every row: ``oracle`` (the true next
rows), ``hold`` (the present value held), ``none``, or ``whole-run`` (the whole scenario
before the run starts: an algorithm tuned on the run it is scored on)."""


@dataclass(frozen=True)
class Workspace:
    """Motion limits of the platform. ``None`` means unbounded.

    Attributes
    ----------
    y_max : float
        Largest allowed |sway position|, m.
    phi_max : float
        Largest allowed |roll angle|, rad.
    v_max, a_max, omega_max : float or None
        Optional bounds on |sway velocity| (m/s), |sway acceleration| (m/s^2) and
        |roll rate| (rad/s).

    Examples
    --------
    >>> limits = Workspace(y_max=1.2, phi_max=0.35)
    >>> limits.breaches(PlatformState(y=1.5, phi=0.1))
    ('y',)
    >>> limits.breaches(PlatformState(y=0.5, phi=0.1))
    ()
    """

    y_max: float = 1.2
    phi_max: float = math.pi / 2
    v_max: float | None = None
    a_max: float | None = None
    omega_max: float | None = None

    def __post_init__(self) -> None:
        for name in ("y_max", "phi_max", "v_max", "a_max", "omega_max"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"Workspace.{name} must be a positive finite number, got {value!r}"
                )

    def breaches(self, state: PlatformState) -> tuple[str, ...]:
        """Names of the limits that ``state`` exceeds (empty when inside)."""
        out = []
        if abs(state.y) > self.y_max:
            out.append("y")
        if abs(state.phi) > self.phi_max:
            out.append("phi")
        if self.v_max is not None and abs(state.v) > self.v_max:
            out.append("v")
        if self.a_max is not None and abs(state.a) > self.a_max:
            out.append("a")
        if self.omega_max is not None and abs(state.omega) > self.omega_max:
            out.append("omega")
        return tuple(out)


@dataclass(frozen=True)
class PlatformState:
    """Measured platform state: sway y (m), v (m/s), a (m/s^2); roll phi (rad), omega (rad/s).

    Examples
    --------
    >>> state = PlatformState(a=0.5, phi=0.1)
    >>> round(state.specific_force(), 4)
    1.4794
    """

    y: float = 0.0
    v: float = 0.0
    a: float = 0.0
    phi: float = 0.0
    omega: float = 0.0

    def specific_force(self, g: float = GRAVITY) -> float:
        """Lateral specific force at the head, ``a + g sin(phi)``, m/s^2."""
        return self.a + g * math.sin(self.phi)


NEUTRAL = PlatformState()
"""The platform at rest in the middle of its workspace."""


@dataclass(frozen=True)
class PlatformCommand:
    """What an algorithm asks of the platform for one step.

    Attributes
    ----------
    a : float
        Sway acceleration, m/s^2, held over the step.
    omega : float
        Roll rate, rad/s, held over the step.

    Examples
    --------
    >>> PlatformCommand(a=0.5, omega=0.02)
    PlatformCommand(a=0.5, omega=0.02)
    """

    a: float
    omega: float


@dataclass(frozen=True)
class CueingSetup:
    """Everything an algorithm may know before a run starts.

    Attributes
    ----------
    dt : float
        Step length, s.
    workspace : Workspace
        Platform limits.
    vestibular : VestibularModel
        The perception model the run is scored with (discretised at ``dt``).
    g : float
        Gravity, m/s^2.
    preview_steps : int
        Future reference rows granted in every :class:`CueingInput` (``preview`` has this many
        rows).
    preview_mode : {"oracle", "hold", "none"}
        How the preview is filled: the true future, the present value held, or no preview.
    seed : int
        Seed for any randomness of the algorithm. On a board it is derived from the row's
        seed and the algorithm's id: it does not name the seed the scenario came from.
    n_steps : int
        Length of the run in steps (known in advance, as in an offline benchmark).
    axis_pair : {"lateral", "longitudinal"}
        The axis pair this algorithm cues in this run, seen in its cueing frame
        (:mod:`mcabench.axes`): ``f_v``/``omega_v`` are that pair's force and rate, the
        platform state is that pair's translation and tilt, the command that pair's
        acceleration and tilt rate. On a combined run each pair has its own algorithm.
    run : Scenario or None
        The whole run (its name, seed and data), given only to an algorithm that declares
        :attr:`CueingAlgorithm.sees_whole_run` (one that tunes itself on the run it is scored
        on, ``optimised-washout``); ``None`` for every other algorithm, which learns nothing
        of the scenario but its length and each step's input.

    Examples
    --------
    >>> from mcabench.vestibular import VestibularModel
    >>> model = VestibularModel("telban2005", 0.012)
    >>> setup = CueingSetup(dt=0.012, workspace=Workspace(), vestibular=model)
    >>> setup.axis_pair, setup.preview_steps, setup.preview_mode
    ('lateral', 0, 'none')
    """

    dt: float
    workspace: Workspace
    vestibular: VestibularModel
    g: float = GRAVITY
    preview_steps: int = 0
    preview_mode: PreviewMode = "none"
    seed: int = 0
    n_steps: int = 0
    run: Scenario | None = field(default=None, repr=False, compare=False)
    axis_pair: str = "lateral"


@dataclass(frozen=True)
class CueingInput:
    """One step's input to an algorithm.

    Attributes
    ----------
    k : int
        Step index, from 0.
    f_v : float
        Vehicle lateral specific force to reproduce at this step, m/s^2.
    omega_v : float
        Vehicle roll rate to reproduce at this step, rad/s.
    preview : ndarray, shape (n, 2)
        Future reference rows ``[f_v, omega_v]`` for steps ``k+1 .. k+n``
        (n = ``CueingSetup.preview_steps``; 0 rows when no preview is granted).
    platform : PlatformState
        Measured platform state at the start of this step.

    Examples
    --------
    >>> inp = CueingInput(k=0, f_v=1.0, omega_v=0.0, preview=np.zeros((0, 2)), platform=NEUTRAL)
    >>> inp.f_v, inp.preview.shape, inp.platform.y
    (1.0, (0, 2), 0.0)
    """

    k: int
    f_v: float
    omega_v: float
    preview: NDArray[np.float64]
    platform: PlatformState


@dataclass(frozen=True)
class JointSetup:
    """What an algorithm that cues a combined run's pairs together knows before the run.

    Attributes
    ----------
    pairs : dict of str to CueingSetup
        Each pair's setup, canonical order (:data:`mcabench.axes.AXIS_PAIRS`), as one
        instance per pair would get it: its cueing frame, its per-axis limits (on a disc,
        the box that holds the disc) and its vestibular model.
    workspace : dict
        The whole platform's workspace as results.json records it
        (:meth:`mcabench.workspace.PlatformWorkspace.to_json`), e.g. ``{"kind": "disc",
        "radius": 1.2, ...}``: the coupling the pairs' setups alone do not state.

    Examples
    --------
    >>> from mcabench.vestibular import VestibularModel
    >>> model = VestibularModel("telban2005", 0.012)
    >>> setup = CueingSetup(dt=0.012, workspace=Workspace(), vestibular=model)
    >>> joint = JointSetup(pairs={"lateral": setup}, workspace={"kind": "disc", "radius": 1.2})
    >>> list(joint.pairs), joint.workspace["radius"]
    (['lateral'], 1.2)
    """

    pairs: Mapping[str, CueingSetup]
    workspace: Mapping[str, Any]


class CueingAlgorithm(ABC):
    """Base class for motion cueing algorithms.

    Subclasses set :attr:`id` (a stable, unique name such as ``"classical-washout"``),
    optionally :attr:`version` (bump it when results change), :attr:`preview_steps`
    (how many future reference rows they want) and :attr:`axis_pairs` (the pairs they cue;
    the lateral pair by default), and implement :meth:`reset` and
    :meth:`step`. A subclass must be constructible with no arguments (its default
    configuration); settings go in a frozen dataclass passed as ``config=``.

    Examples
    --------
    >>> class Hold(CueingAlgorithm):
    ...     id = "hold"
    ...     def reset(self, *, setup): pass
    ...     def step(self, inp): return PlatformCommand(a=0.0, omega=0.0)
    >>> inp = CueingInput(k=0, f_v=1.0, omega_v=0.0, preview=np.zeros((0, 2)), platform=NEUTRAL)
    >>> Hold().step(inp)
    PlatformCommand(a=0.0, omega=0.0)
    >>> Hold.axis_pairs
    ('lateral',)
    """

    id: ClassVar[str]
    version: ClassVar[str] = "1"
    preview_steps: int = 0
    offline_commands: ClassVar[tuple[OfflineCommand, ...]] = ()
    """Offline steps (``mcabench tune ID``, ``mcabench train ID``) this algorithm offers."""
    axis_pairs: tuple[str, ...] = ("lateral",)
    """The axis pairs this algorithm can cue (:mod:`mcabench.axes`), one at a time: on a
    scenario with a pair it does not cue its row is ``unsupported``. A class attribute, or
    set in ``__init__`` when it depends on the configuration."""
    sees_whole_run: ClassVar[bool] = False
    """True for an algorithm given the whole run before it starts (``CueingSetup.run``), as
    a washout tuned on the run it is scored on; its rows say preview ``whole-run``."""
    cues_jointly: ClassVar[bool] = False
    """True for an algorithm that cues the pairs of a combined run together, in one
    instance, where the workspace couples them (a disc over x and y): the runner then calls
    :meth:`reset_joint` and :meth:`step_joint` instead of one instance per pair. Where the
    workspace does not couple them (a per-axis box), one instance per pair as usual."""

    @abstractmethod
    def reset(self, *, setup: CueingSetup) -> None:
        """Prepare a new run: clear all internal state, build models for ``setup``."""

    @abstractmethod
    def step(self, inp: CueingInput) -> PlatformCommand:
        """Return the platform command for one step. Must not train, print or do I/O."""

    def reset_joint(self, *, setup: JointSetup) -> None:
        """Prepare a combined run in which this one instance cues every pair of
        ``setup.pairs`` (only called when :attr:`cues_jointly` is True)."""
        raise NotImplementedError(f"{type(self).__name__} does not cue axis pairs jointly")

    def step_joint(self, inputs: Mapping[str, CueingInput]) -> Mapping[str, PlatformCommand]:
        """One step of every pair: their inputs by pair name in, a command per pair out.
        Must not train, print or do I/O."""
        raise NotImplementedError(f"{type(self).__name__} does not cue axis pairs jointly")

    def run_metrics(self) -> dict[str, float | int]:
        """Counters of the run just finished that only this algorithm knows (solver failures,
        say), added to the row's metrics. Names must not clash with mcabench's own."""
        return {}

    def describe(self) -> dict[str, Any]:
        """Configuration recorded with results (JSON-serialisable)."""
        config = getattr(self, "config", None)
        if config is None:
            return {}
        from dataclasses import asdict, is_dataclass

        return asdict(config) if is_dataclass(config) and not isinstance(config, type) else {}


@dataclass(frozen=True)
class Scenario:
    """A reference motion to reproduce: the vehicle driver's cues over time, per axis pair.

    A scenario carries the lateral pair (``f_v``, ``omega_v``: f_y and omega_x), the
    longitudinal pair (``f_x``, ``omega_y``), or both (a combined run); the two channels of a
    pair come together. Signals are in ISO 8855 signs (:mod:`mcabench.axes`).

    Attributes
    ----------
    name : str
        Scenario id (a registry name or a file stem).
    dt : float
        Sample time, s.
    f_v : ndarray, shape (n,), or None
        Lateral specific force at the driver's head f_y, m/s^2.
    omega_v : ndarray, shape (n,), or None
        Roll rate of the vehicle omega_x, rad/s.
    seed : int or None
        Seed that generated it (``None`` for deterministic and file scenarios).
    provenance : dict
        How it was made (generator, parameters, source file, resampling), JSON-serialisable.
    f_x : ndarray, shape (n,), or None
        Longitudinal specific force at the driver's head, m/s^2 (braking < 0).
    omega_y : ndarray, shape (n,), or None
        Pitch rate of the vehicle, rad/s (positive nose down).

    Examples
    --------
    >>> run = Scenario(name="step", dt=0.012, f_v=np.ones(100), omega_v=np.zeros(100))
    >>> run.axis_pairs, run.n_steps, round(run.duration, 4)
    (('lateral',), 100, 1.2)
    >>> Scenario(name="half", dt=0.012, f_v=np.ones(100))
    Traceback (most recent call last):
        ...
    ValueError: scenario 'half': the lateral pair needs both f_v and omega_v
    """

    name: str
    dt: float
    f_v: NDArray[np.float64] | None = None
    omega_v: NDArray[np.float64] | None = None
    seed: int | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    f_x: NDArray[np.float64] | None = None
    omega_y: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        signals = {}
        for pair, (force, rate) in (
            ("lateral", ("f_v", "omega_v")),
            ("longitudinal", ("f_x", "omega_y")),
        ):
            given = [getattr(self, force) is not None, getattr(self, rate) is not None]
            if any(given) and not all(given):
                raise ValueError(
                    f"scenario {self.name!r}: the {pair} pair needs both {force} and {rate}"
                )
            if all(given):
                signals[force] = getattr(self, force)
                signals[rate] = getattr(self, rate)
        if not signals:
            raise ValueError(
                f"scenario {self.name!r}: needs the signals of at least one axis pair "
                "(f_v and omega_v for the lateral pair, f_x and omega_y for the longitudinal)"
            )
        arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in signals.items()}
        first = next(iter(arrays.values()))
        if first.ndim != 1 or any(a.shape != first.shape for a in arrays.values()):
            shapes = ", ".join(f"{k} {a.shape}" for k, a in arrays.items())
            raise ValueError(
                f"scenario {self.name!r}: the signals must be 1-D arrays of equal length, "
                f"got shapes {shapes}"
            )
        if len(first) < 2:
            raise ValueError(f"scenario {self.name!r}: needs at least 2 samples")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"scenario {self.name!r}: dt must be positive, got {self.dt!r}")
        if not all(np.all(np.isfinite(a)) for a in arrays.values()):
            raise ValueError(f"scenario {self.name!r}: signals must be finite")
        for k, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, k, a)

    @property
    def axis_pairs(self) -> tuple[str, ...]:
        """Names of the pairs the scenario carries, in the canonical order (x before y)."""
        have = {"longitudinal": self.f_x is not None, "lateral": self.f_v is not None}
        return tuple(p for p, present in have.items() if present)

    def reference(self, pair: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The pair's ``(specific force m/s^2, angular rate rad/s)`` in ISO 8855 signs."""
        arrays = {"lateral": (self.f_v, self.omega_v), "longitudinal": (self.f_x, self.omega_y)}
        if pair not in arrays:
            raise ValueError(f"unknown axis pair {pair!r}")
        force, rate = arrays[pair]
        if force is None or rate is None:
            raise ValueError(f"scenario {self.name!r} has no {pair} pair")
        return force, rate

    def frame_reference(self, pair: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The pair's reference in its cueing frame (:mod:`mcabench.axes`): the force as it
        is, the rate times the pair's ``tilt_sign`` (the longitudinal rate negated)."""
        force, rate = self.reference(pair)
        return (force, rate) if AXIS_PAIRS[pair].tilt_sign > 0 else (force, -rate)

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return len(self.reference(self.axis_pairs[0])[0])

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times from 0, s."""
        return np.asarray(np.arange(self.n_steps) * self.dt, dtype=np.float64)

    @property
    def duration(self) -> float:
        """Length of the run, s."""
        return self.n_steps * self.dt

    def content_hash(self) -> str:
        """SHA-256 of dt and the signals on a grid of 1e-6 (m/s^2, rad/s): identifies the
        data, whatever its name and whatever machine generated it.

        The same generator gives the same signals to the last bit or two on every machine,
        not to the bit: numpy's vectorised functions take other code paths on other CPUs
        (the scenarios of an AMD EPYC and an Intel Xeon host differ by about 1e-16,
        relatively). So the signals are rounded to integer multiples of
        :data:`HASH_RESOLUTION` first; a value then changes its hash only if a last-bit
        difference straddles a grid boundary (about 1 in 10^9 values), while any edit of a
        scenario moves its values by far more than the grid. The lateral pair is hashed
        first (dt, f_y, omega_x); a scenario with the longitudinal pair adds a tag and its
        two signals.
        """
        h = hashlib.sha256()
        h.update(np.float64(self.dt).tobytes())
        if self.f_v is not None and self.omega_v is not None:
            h.update(_on_grid(self.f_v))
            h.update(_on_grid(self.omega_v))
        if self.f_x is not None and self.omega_y is not None:
            h.update(b"longitudinal")
            h.update(_on_grid(self.f_x))
            h.update(_on_grid(self.omega_y))
        return h.hexdigest()


HASH_RESOLUTION = 1e-6
"""Grid of :meth:`Scenario.content_hash`, in the signals' SI units (m/s^2, rad/s)."""


def _on_grid(signal: NDArray[np.float64]) -> bytes:
    """``signal`` as int64 multiples of :data:`HASH_RESOLUTION` (no -0.0 to tell apart)."""
    return np.rint(np.asarray(signal, dtype=np.float64) / HASH_RESOLUTION).astype("<i8").tobytes()


class ScenarioGenerator(ABC):
    """A named source of scenarios, registered by id (built-in or through an entry point).

    ``seeded`` says whether ``generate`` depends on ``seed``: the runner runs a deterministic
    scenario once, whatever ``--seeds`` says. ``varied`` says whether
    :meth:`generate_varied` draws more than a seed (speeds, driver, track): a held-out board
    runs a scenario that is seeded or varied (docs/security.md).

    Examples
    --------
    >>> class Step(ScenarioGenerator):
    ...     id = "step"
    ...     seeded = False
    ...     def generate(self, *, seed, dt):
    ...         n = int(round(2.0 / dt))
    ...         return Scenario(name=self.id, dt=dt, f_v=np.ones(n), omega_v=np.zeros(n))
    >>> Step().generate(seed=0, dt=0.012).n_steps
    167
    """

    id: ClassVar[str]
    description: ClassVar[str] = ""
    seeded: ClassVar[bool] = True
    varied: ClassVar[bool] = False

    @abstractmethod
    def generate(self, *, seed: int, dt: float) -> Scenario:
        """Make the scenario sampled at ``dt`` seconds; same ``seed`` and ``dt``, same data."""

    def generate_varied(self, *, rng: np.random.Generator, dt: float) -> Scenario:
        """A held-out scenario drawn with ``rng`` (a held-out board's secret stands behind
        it); by default the scenario of a seed drawn from ``rng``, in ``[0, 2**63)``."""
        return self.generate(seed=int(rng.integers(2**63)), dt=dt)
