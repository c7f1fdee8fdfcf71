"""Offline steps an algorithm declares: ``mcabench tune ID ...`` and ``mcabench train ID ...``.

An algorithm class lists what it offers in ``offline_commands`` (a tuple of
:class:`OfflineCommand`); the CLI reads that declaration instead of probing the class.
The command's code is named by a ``"module:function"`` string and imported only when the
command runs, so that listing algorithms never imports a training stack.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

OfflineStep = Literal["tune", "train"]

OFFLINE_STEPS: dict[OfflineStep, str] = {
    "tune": "optimise an algorithm's parameters offline",
    "train": "train an algorithm's policy offline",
}
"""The offline subcommands of the CLI, with their one-line help."""


@dataclass(frozen=True)
class OfflineCommand:
    """One offline step of an algorithm.

    Attributes
    ----------
    step : {"tune", "train"}
        The CLI subcommand it answers.
    target : str
        ``"package.module:function"``; the function takes the command's arguments
        (``list[str]``, parsed by itself) and returns an exit status.
    summary : str
        One line for help texts.
    """

    step: OfflineStep
    target: str
    summary: str = ""

    def __post_init__(self) -> None:
        if self.step not in OFFLINE_STEPS:
            raise ValueError(f"unknown offline step {self.step!r}: {', '.join(OFFLINE_STEPS)}")
        if ":" not in self.target:
            raise ValueError(f"target must read 'module:function', got {self.target!r}")

    def load(self) -> Callable[[list[str]], int]:
        """Import and return the command's function."""
        module, _, name = self.target.partition(":")
        func: Callable[[list[str]], int] = getattr(importlib.import_module(module), name)
        return func

    def __call__(self, argv: list[str]) -> int:
        """Run the command with ``argv``; its exit status."""
        return int(self.load()(list(argv)))


def find_command(commands: Iterable[OfflineCommand], step: str) -> OfflineCommand | None:
    """The command of ``commands`` (an algorithm's ``offline_commands``) for ``step``."""
    for command in commands:
        if command.step == step:
            return command
    return None
