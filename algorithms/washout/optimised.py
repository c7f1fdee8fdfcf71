"""Optimised washout: the seed paper's comparison algorithm (REFERENCE.md §3).

The classical washout of :mod:`mcabench.algorithms.washout.classical`, unchanged, run with
parameters that SHGO + SLSQP chose offline to minimise the seed paper's cost over a whole run
(:mod:`mcabench.algorithms.washout.tuning` does the search)::

    J(p) = 1.0 * MSE(sensed f) + 20.0 * MSE(sensed omega, rad/s)
    subject to  |y(p)| < y_max (and every other bound of the workspace) over the whole run

Two algorithms, so that the board shows how much of the score is the oracle tuning:

- ``optimised-washout`` (:class:`OptimisedWashout`) is *tuned on test*, the paper's
  setting: in ``reset`` it picks the tuned-parameter file made for the very run it is about
  to be scored on (matched by the scenario's content hash, dt, gravity, vestibular preset and
  workspace) and refuses to run without one, or with a stale one;
- ``optimised-washout-train`` (:class:`OptimisedWashoutTrain`) is *tuned on train*: one
  parameter set tuned on lane changes the board never scores (``lane-change-random`` seeds
  100-104), used on every scenario. Its sway limit holds not only on those runs but for every
  input no larger than their largest |f_y| (a worst-case guarantee, ``--constraint
  worst-case``): a washout that only fits its training runs left the workspace on the
  harsher DLC.

Tuned files live in ``algorithms/washout/tuned/`` (JSON, described in
docs/algorithms/optimised-washout.md); ``mcabench tune optimised-washout ...`` and
``mcabench tune optimised-washout-train ...`` make them.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

from mcabench.algorithms.washout.classical import ClassicalWashout, WashoutConfig
from mcabench.types import (
    DEFAULT_DT,
    CueingAlgorithm,
    CueingInput,
    CueingSetup,
    PlatformCommand,
    Workspace,
)
from mcabench.vestibular import DEFAULT_PRESET

TUNED_DIR = Path(__file__).with_name("tuned")
"""The shipped tuned-parameter files (and the default output folder of the tune step)."""

SCHEMA = 1
"""Version of the tuned-parameter file format."""

TRAIN_SCENARIO = "lane-change-random"
"""Scenario of the shipped tuned-on-train set: the seed paper's training distribution."""

TRAIN_SEEDS: tuple[int, ...] = (100, 101, 102, 103, 104)
"""Its episodes: seeds the default board (seeds 0..N-1) never scores."""

TunedOn = Literal["test", "train"]


@dataclass(frozen=True)
class TunedRun:
    """One run a parameter set was tuned on: scenario name, seed and content hash."""

    scenario: str
    seed: int | None
    hash: str
    n_steps: int


@dataclass(frozen=True)
class TunedParameters:
    """A tuned-parameter file, read.

    Attributes
    ----------
    path : Path
        Where it was read from.
    tuned_on : {"test", "train"}
        Whether it was tuned on the run it is meant to be scored on, or on training runs.
    runs : tuple of TunedRun
        The runs it was tuned on (one for ``"test"``).
    dt, g : float
        Step length (s) and gravity (m/s^2) it was tuned with.
    vestibular : str
        Vestibular preset it was tuned with.
    workspace : dict
        The :class:`Workspace` it was tuned for, as a dict.
    config : WashoutConfig
        The tuned washout.
    cost : float
        J on the tuning runs.
    """

    path: Path
    tuned_on: TunedOn
    runs: tuple[TunedRun, ...]
    dt: float
    g: float
    vestibular: str
    workspace: dict[str, Any]
    config: WashoutConfig
    cost: float

    @property
    def scenario(self) -> str:
        """Name of the (first) scenario it was tuned on."""
        return self.runs[0].scenario

    def mismatch(self, setup: CueingSetup) -> list[str]:
        """How the run of ``setup`` differs from what this set was tuned for (empty: none)."""
        out = []
        if abs(setup.dt - self.dt) > 1e-12:
            out.append(f"dt {setup.dt} s (tuned at {self.dt} s)")
        if abs(setup.g - self.g) > 1e-12:
            out.append(f"g {setup.g} m/s^2 (tuned with {self.g})")
        if setup.vestibular.name != self.vestibular:
            out.append(f"vestibular preset {setup.vestibular.name} (tuned with {self.vestibular})")
        if workspace_json(setup.workspace) != self.workspace:
            out.append(f"workspace {workspace_json(setup.workspace)} (tuned for {self.workspace})")
        return out


def workspace_json(workspace: Workspace) -> dict[str, Any]:
    """``workspace`` as the JSON object a tuned file stores (floats or null)."""
    return {k: (None if v is None else float(v)) for k, v in asdict(workspace).items()}


def tuned_file_name(
    scenario: str, *, seed: int | None, tuned_on: TunedOn, vestibular: str, dt: float
) -> str:
    """File name for a parameter set: ``iso3888-1-dlc.json``, ``lane-change-random-seed3.json``,
    ``lane-change-random-train.json``; a non-default preset or dt is added to the name."""
    parts = [scenario]
    if tuned_on == "train":
        parts.append("train")
    elif seed is not None:
        parts.append(f"seed{seed}")
    if vestibular != DEFAULT_PRESET:
        parts.append(vestibular)
    if abs(dt - DEFAULT_DT) > 1e-12:
        parts.append(f"dt{dt:g}")
    return "-".join(parts) + ".json"


class TunedFileError(ValueError):
    """A tuned-parameter file is missing, unreadable or not of this format."""


def load_tuned(path: str | Path) -> TunedParameters:
    """Read a tuned-parameter file written by :func:`tune_step`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("schema") != SCHEMA:
            raise TunedFileError(f"{path}: schema {doc.get('schema')!r}, expected {SCHEMA}")
        tuned_on = doc["tuned_on"]
        if tuned_on not in ("test", "train"):
            raise TunedFileError(f"{path}: tuned_on must be 'test' or 'train', got {tuned_on!r}")
        runs = tuple(
            TunedRun(str(r["scenario"]), r["seed"], str(r["hash"]), int(r["n_steps"]))
            for r in doc["runs"]
        )
        if not runs:
            raise TunedFileError(f"{path}: no runs")
        return TunedParameters(
            path=path,
            tuned_on=tuned_on,
            runs=runs,
            dt=float(doc["dt"]),
            g=float(doc["g"]),
            vestibular=str(doc["vestibular"]),
            workspace=dict(doc["workspace"]),
            config=WashoutConfig.from_dict(doc["parameters"]),
            cost=float(doc["result"]["cost"]),
        )
    except TunedFileError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        reason = f"{type(exc).__name__}: {exc}"
        raise TunedFileError(f"{path}: not a tuned-parameter file ({reason})") from exc


def _files_digest(paths: Sequence[Path]) -> str:
    """Short digest of file names and contents: changes whenever a file is re-tuned."""
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _show_dir(directory: Path) -> str:
    return "shipped" if directory.resolve() == TUNED_DIR.resolve() else str(directory)


# -- the algorithms -----------------------------------------------------------------------


class _TunedWashout(CueingAlgorithm):
    """A :class:`ClassicalWashout` run with a tuned parameter set chosen in ``reset``."""

    version: ClassVar[str] = "1"

    def __init__(self) -> None:
        self._washout: ClassicalWashout | None = None
        self._chosen: TunedParameters | None = None
        self._max_tilt_step = 0.0
        self._dt = DEFAULT_DT

    def _select(self, setup: CueingSetup) -> TunedParameters:
        raise NotImplementedError

    def reset(self, *, setup: CueingSetup) -> None:
        """Choose the tuned parameters for ``setup`` (or raise ``ValueError`` saying what to
        tune) and start the washout from rest."""
        self._chosen = None
        self._washout = None
        chosen = self._select(setup)
        washout = ClassicalWashout(chosen.config)
        washout.reset(setup=setup)
        self._chosen, self._washout = chosen, washout
        self._max_tilt_step = 0.0
        self._dt = setup.dt

    def step(self, inp: CueingInput) -> PlatformCommand:
        """One step of the washout with the tuned parameters."""
        w = self._washout
        if w is None:
            raise RuntimeError("call reset(setup=...) before step()")
        # The tilt angle is the washout's own state; reading it here (same family) reports
        # the tilt rate apart from the roll channel, which the command's omega mixes in.
        before = w._phi_tilt
        cmd = w.step(inp)
        change = abs(w._phi_tilt - before)
        if change > self._max_tilt_step:
            self._max_tilt_step = change
        return cmd

    def run_metrics(self) -> dict[str, float | int]:
        """``max_tilt_rate_deg_s``: peak tilt-coordination rate of the run, deg/s."""
        return {"max_tilt_rate_deg_s": math.degrees(self._max_tilt_step / self._dt)}

    def _chosen_description(self) -> dict[str, Any]:
        c = self._chosen
        if c is None:
            return {}
        return {
            "parameter_file": c.path.name,
            "parameters": asdict(c.config),
            "tuned_runs": [asdict(r) for r in c.runs],
            "tuned_cost": c.cost,
        }


@dataclass(frozen=True)
class OptimisedWashoutConfig:
    """Settings of :class:`OptimisedWashout` (tuned on test).

    Attributes
    ----------
    tuned_dir : str or None
        Folder of tuned-parameter files; ``None``: the shipped ``algorithms/washout/tuned``.
    fallback : {"none", "train"}
        What to do on a run with no tuned file of its own: ``"none"`` (default, and what the
        board uses) raises ``ValueError``; ``"train"`` runs the tuned-on-train set instead and
        says so in :meth:`OptimisedWashout.describe`. Only for conformance checks and latency
        benchmarks on synthetic runs (:meth:`OptimisedWashout.for_checks`).
    """

    tuned_dir: str | None = None
    fallback: Literal["none", "train"] = "none"

    def __post_init__(self) -> None:
        if self.fallback not in ("none", "train"):
            raise ValueError(f"fallback must be 'none' or 'train', got {self.fallback!r}")


class OptimisedWashout(_TunedWashout):
    """Classical washout tuned by SHGO + SLSQP on the very run it is scored on.

    The seed paper's comparison algorithm (REFERENCE.md §3). ``reset`` picks the file of
    ``tuned_dir`` whose run has the content hash of ``setup.scenario_hash`` and was tuned at
    the same dt, g, vestibular preset and workspace, and raises ``ValueError`` naming the
    ``mcabench tune`` command to run when there is none, or when the file for this scenario
    is stale. Rows say ``"tuned_on": "test"``.

    Parameters
    ----------
    config : OptimisedWashoutConfig, optional
        Where the tuned files are, and whether a fallback is allowed.
    """

    id: ClassVar[str] = "optimised-washout"

    def __init__(self, config: OptimisedWashoutConfig | None = None) -> None:
        super().__init__()
        self.config = config or OptimisedWashoutConfig()
        self._dir = Path(self.config.tuned_dir) if self.config.tuned_dir else TUNED_DIR
        self._fallback_used = False

    @staticmethod
    def tune_main(argv: list[str]) -> int:
        """``mcabench tune optimised-washout ARGS`` (``--help`` lists them): one file per run."""
        from mcabench.algorithms.washout.tuning import tune_step

        return tune_step(argv, alg_id=OptimisedWashout.id, tuned_on="test")

    @classmethod
    def for_checks(cls) -> OptimisedWashout:
        """An instance for conformance checks and latency benchmarks on synthetic runs,
        which no tuned file can exist for: it runs the tuned-on-train set there."""
        return cls(OptimisedWashoutConfig(fallback="train"))

    def _files(self) -> list[Path]:
        return sorted(self._dir.glob("*.json"))

    def describe(self) -> dict[str, Any]:
        """Label, file set and (after ``reset``) the chosen file and its parameters."""
        fallback = self._fallback_used
        out: dict[str, Any] = {
            "tuned_on": "train" if fallback else "test",
            "label": "tuned on train (fallback: no tuned file for this run)"
            if fallback
            else "tuned on test",
            "tuned_dir": _show_dir(self._dir),
            "tuned_files_digest": _files_digest(self._files()),
            "fallback": self.config.fallback,
        }
        return out | self._chosen_description()

    def _select(self, setup: CueingSetup) -> TunedParameters:
        self._fallback_used = False
        records, unreadable = [], []
        for path in self._files():
            try:
                rec = load_tuned(path)
            except TunedFileError:
                unreadable.append(path.name)  # named in the refusal, if it comes to that
                continue
            if rec.tuned_on == "test":
                records.append(rec)
        same_data = [r for r in records if r.runs[0].hash == setup.scenario_hash]
        for rec in same_data:
            if not rec.mismatch(setup):
                return rec
        try:
            self._refuse(setup, records, same_data, unreadable)
        except ValueError:
            if self.config.fallback != "train":
                raise
        self._fallback_used = True
        return OptimisedWashoutTrain()._select(setup)

    def _refuse(
        self,
        setup: CueingSetup,
        records: list[TunedParameters],
        same_data: list[TunedParameters],
        unreadable: list[str],
    ) -> None:
        """Raise the ``ValueError`` that says why no file fits and what to tune."""
        name = setup.scenario or "(unnamed)"
        command = _tune_command(self.id, setup)
        head = f"{self.id} is tuned on the run it is scored on"
        if same_data:
            diffs = "; ".join(same_data[0].mismatch(setup))
            raise ValueError(
                f"{head}: {same_data[0].path.name} was tuned on this run of {name!r} but for "
                f"other settings, and this run has {diffs}; re-tune for them: `{command}`"
            )
        stale = [r for r in records if r.scenario == name]
        seeded = [r for r in stale if r.runs[0].seed is not None]
        same_seed = [r for r in seeded if r.runs[0].seed == setup.seed]
        h = setup.scenario_hash[:12]
        if stale and (not seeded or same_seed):
            old = (same_seed or stale)[0]
            raise ValueError(
                f"{head}: {old.path.name} is stale: it was tuned on scenario {name!r} with "
                f"content hash {old.runs[0].hash[:12]}, this run's data has {h} (the scenario "
                f"changed since); re-tune: `{command}`"
            )
        have = ""
        if seeded:
            seeds = ", ".join(str(r.runs[0].seed) for r in seeded)
            have = f" (tuned files for {name!r} exist for seeds {seeds})"
        if unreadable:
            have += f" ({', '.join(unreadable)} in {self._dir} cannot be read)"
        raise ValueError(
            f"{head} and has no tuned parameters for scenario {name!r} seed {setup.seed} "
            f"(content hash {h}, dt {setup.dt} s, vestibular {setup.vestibular.name}){have}; "
            f"tune it first: `{command}`, or run optimised-washout-train"
        )


def _tune_command(alg_id: str, setup: CueingSetup) -> str:
    from mcabench.registry import scenario_entries

    if setup.scenario in scenario_entries():
        src = f"--scenario {setup.scenario}"
        try:
            from mcabench.registry import scenario_generator

            if scenario_generator(setup.scenario).seeded:
                src += f" --seed {setup.seed}"
        except Exception:  # a broken plugin: the command is still the best advice
            pass
    else:
        src = f"--scenario-file {setup.scenario or 'FILE'}.csv"
    extra = ""
    if abs(setup.dt - DEFAULT_DT) > 1e-12:
        extra += f" --dt {setup.dt:g}"
    if setup.vestibular.name != DEFAULT_PRESET:
        extra += f" --vestibular {setup.vestibular.name}"
    if alg_id == OptimisedWashoutTrain.id:
        src = f"--scenario {TRAIN_SCENARIO} --seeds {','.join(map(str, TRAIN_SEEDS))}"
    return f"mcabench tune {alg_id} {src}{extra}"


@dataclass(frozen=True)
class OptimisedWashoutTrainConfig:
    """Settings of :class:`OptimisedWashoutTrain` (tuned on train).

    Attributes
    ----------
    parameter_file : str or None
        The tuned-on-train file; ``None``: the shipped ``lane-change-random-train.json``.
    """

    parameter_file: str | None = None


def _default_train_file() -> Path:
    return TUNED_DIR / tuned_file_name(
        TRAIN_SCENARIO, seed=None, tuned_on="train", vestibular=DEFAULT_PRESET, dt=DEFAULT_DT
    )


def _load_train(path: Path | None) -> TunedParameters:
    path = path or _default_train_file()
    rec = load_tuned(path)
    if rec.tuned_on != "train":
        raise TunedFileError(f"{path}: tuned_on is {rec.tuned_on!r}, expected 'train'")
    return rec


class OptimisedWashoutTrain(_TunedWashout):
    """Classical washout tuned by SHGO + SLSQP on training runs, scored anywhere.

    The tuned-on-test algorithm's honest counterpart: one parameter set tuned on
    ``lane-change-random`` seeds 100-104 (never on a board), so the gap between the two rows
    on the DLC is what the oracle tuning buys. Rows say ``"tuned_on": "train"``.

    Parameters
    ----------
    config : OptimisedWashoutTrainConfig, optional
        Which tuned-on-train file to use.
    """

    id: ClassVar[str] = "optimised-washout-train"

    def __init__(self, config: OptimisedWashoutTrainConfig | None = None) -> None:
        super().__init__()
        self.config = config or OptimisedWashoutTrainConfig()
        file = self.config.parameter_file
        # Read now, so that describe() shows the parameters before the run starts.
        self._record = _load_train(Path(file) if file else None)

    @staticmethod
    def tune_main(argv: list[str]) -> int:
        """``mcabench tune optimised-washout-train ARGS``: one file for the training runs."""
        from mcabench.algorithms.washout.tuning import tune_step

        return tune_step(argv, alg_id=OptimisedWashoutTrain.id, tuned_on="train")

    def describe(self) -> dict[str, Any]:
        """Label, file and parameters (known before ``reset``: one set for every run)."""
        rec = self._record
        return {
            "tuned_on": "train",
            "label": "tuned on train",
            "parameter_file": rec.path.name,
            "parameters": asdict(rec.config),
            "tuned_runs": [asdict(r) for r in rec.runs],
            "tuned_cost": rec.cost,
        }

    def _select(self, setup: CueingSetup) -> TunedParameters:
        diffs = self._record.mismatch(setup)
        if diffs:
            raise ValueError(
                f"{self.id}: {self._record.path.name} was tuned for other settings, and this "
                f"run has {'; '.join(diffs)}; re-tune for them: "
                f"`{_tune_command(self.id, setup)}`"
            )
        return self._record


__all__ = [
    "TRAIN_SCENARIO",
    "TRAIN_SEEDS",
    "TUNED_DIR",
    "OptimisedWashout",
    "OptimisedWashoutConfig",
    "OptimisedWashoutTrain",
    "OptimisedWashoutTrainConfig",
    "TunedFileError",
    "TunedParameters",
    "TunedRun",
    "load_tuned",
    "tuned_file_name",
]
