"""`mcabench check`: every registered algorithm passes; each kind of fault is caught."""

from __future__ import annotations

import random
from typing import ClassVar

import pytest

from mcabench import CueingAlgorithm, CueingInput, CueingSetup, PlatformCommand
from mcabench.checks import check_algorithm
from mcabench.cli import main
from mcabench.registry import algorithm_class, algorithm_entries

BUILTINS = [e.id for e in algorithm_entries().values() if e.builtin]


@pytest.mark.parametrize("alg_id", BUILTINS)
def test_every_builtin_passes_conformance(alg_id: str) -> None:
    results = check_algorithm(algorithm_class(alg_id))
    assert [r.name for r in results] == [
        "interface",
        "shapes",
        "determinism",
        "zero input",
        "reset",
    ]
    assert all(r.passed for r in results), [r for r in results if not r.passed]


class _Base(CueingAlgorithm):
    def reset(self, *, setup: CueingSetup) -> None:
        pass


class Unseeded(_Base):
    id: ClassVar[str] = "unseeded"

    def step(self, inp: CueingInput) -> PlatformCommand:
        return PlatformCommand(a=random.random() * inp.f_v, omega=0.0)


class Creeping(_Base):
    id: ClassVar[str] = "creeping"

    def step(self, inp: CueingInput) -> PlatformCommand:
        return PlatformCommand(a=1e-6, omega=0.0)


class Stateful(_Base):
    """Forgets to clear its integrator in reset()."""

    id: ClassVar[str] = "stateful"
    total = 0.0

    def step(self, inp: CueingInput) -> PlatformCommand:
        self.total += inp.f_v
        return PlatformCommand(a=1e-3 * self.total, omega=0.0)


class WrongType(_Base):
    id: ClassVar[str] = "wrong-type"

    def step(self, inp: CueingInput) -> PlatformCommand:
        return (0.0, 0.0)  # type: ignore[return-value]


@pytest.mark.parametrize(
    ("cls", "failing"),
    [
        (Unseeded, {"determinism", "reset"}),
        (Creeping, {"zero input"}),
        (Stateful, {"reset"}),
        (WrongType, {"shapes", "determinism", "zero input", "reset"}),
    ],
)
def test_each_fault_fails_its_check(cls: type[CueingAlgorithm], failing: set[str]) -> None:
    results = {r.name: r for r in check_algorithm(cls)}
    assert {n for n, r in results.items() if not r.passed} == failing
    for name in failing:
        assert results[name].message  # says why


def test_cli_check_exit_status(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "classical-washout"]) == 0
    assert "5 passed, 0 failed" in capsys.readouterr().out
    assert main(["check", "no-such-algorithm"]) == 2
    assert "unknown algorithm 'no-such-algorithm'" in capsys.readouterr().err
