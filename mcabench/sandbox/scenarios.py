"""A plugin's scenario generator, run behind the trust boundary like an algorithm.

A scenario generator that a plugin registers (entry-point group ``mcabench.scenarios``) is
plugin code as much as an algorithm is: importing it in the supervisor would run it there,
outside every sandbox (a plugin that keeps a scenario and an algorithm in one module runs
the algorithm's module-level code too). So the trusted side never imports it:
:func:`scenario_generator` gives a stand-in instead (:func:`sandboxed_generator`), which
reads the generator's description and flags from a sandboxed process of its own
(:class:`ScenarioProcess`, the same layers as an algorithm's, docs/security.md), and every
``generate`` call runs in a fresh one, under the board's limits, whose scenario comes back
as checked plain data (:func:`~mcabench.sandbox.protocol.scenario_from_document`).
Built-in generators are mcabench's own code and are imported as they are.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from mcabench.sandbox import protocol
from mcabench.sandbox.supervised import HostLimits, SandboxedProcess, SandboxError
from mcabench.types import Scenario, ScenarioGenerator


class ScenarioProcess(SandboxedProcess):
    """A plugin scenario generator in its own process: its declaration (``description``,
    ``seeded``, ``varied``), then :meth:`generate` calls."""

    role = "scenario"

    def __init__(self, scenario_id: str, *, limits: HostLimits | None = None) -> None:
        from mcabench.registry import scenario_entries

        entry = scenario_entries().get(scenario_id)
        super().__init__(
            scenario_id, limits=limits, module=entry.target if entry is not None else None
        )
        doc = self.declared
        self.description = str(doc.get("description") or "")[:500]
        self.seeded = doc.get("seeded") is not False
        self.varied = doc.get("varied") is True

    def generate(self, *, seed: int | None, dt: float, variation: int | None = None) -> Scenario:
        """The generator's scenario for ``seed`` at ``dt`` (``variation``: the seed of the
        random generator :meth:`~mcabench.types.ScenarioGenerator.generate_varied` draws
        from; None: :meth:`~mcabench.types.ScenarioGenerator.generate`)."""
        protocol.send_json(self.sock, b"G", {"seed": seed, "dt": dt, "variation": variation})
        kind, payload = self._recv(step=-1)
        if kind != b"V":
            raise SandboxError(f"answered a scenario request with a {kind!r} frame", -1)
        try:
            doc = protocol.load_json(payload, "its scenario", limit=protocol.MAX_FRAME)
            return protocol.scenario_from_document(doc)
        except protocol.ProtocolError as exc:
            raise SandboxError(f"sent a bad scenario: {exc}", -1) from None


class SandboxedGenerator(ScenarioGenerator):
    """The trusted side's stand-in for a plugin's generator (:func:`sandboxed_generator`)."""

    def __init__(self, scenario_id: str, limits: HostLimits) -> None:
        self.scenario_id = scenario_id
        self.limits = limits

    def _run(self, seed: int | None, dt: float, variation: int | None) -> Scenario:
        try:
            with ScenarioProcess(self.scenario_id, limits=self.limits) as proc:
                return proc.generate(seed=seed, dt=dt, variation=variation)
        except SandboxError as exc:
            raise ValueError(f"scenario plugin {self.scenario_id!r}: {exc}") from None

    def generate(self, *, seed: int, dt: float) -> Scenario:
        return self._run(seed, dt, None)

    def generate_varied(self, *, rng: np.random.Generator, dt: float) -> Scenario:
        return self._run(None, dt, int(rng.integers(2**62)))


def scenario_generator(name: str, *, limits: HostLimits | None = None) -> ScenarioGenerator:
    """The generator registered as ``name``, as the trusted side may use it: a built-in one
    (mcabench's own code, imported: :func:`mcabench.registry.scenario_generator`), or the
    stand-in of a plugin's (:func:`sandboxed_generator`, kept per id and limits), whose
    code runs only in sandboxed processes held to ``limits``. Raises
    :class:`~mcabench.registry.RegistryError` when it is unknown or cannot be loaded."""
    from mcabench.registry import RegistryError, import_scenario_generator, scenario_entries

    entry = scenario_entries().get(name)
    if entry is None or entry.builtin:
        return import_scenario_generator(name)
    try:
        return _stand_in(name, limits or HostLimits())
    except SandboxError as exc:
        raise RegistryError(f"scenario {name!r} cannot be loaded: {exc}") from None


@functools.cache
def _stand_in(name: str, limits: HostLimits) -> ScenarioGenerator:
    return sandboxed_generator(name, limits)


def sandboxed_generator(scenario_id: str, limits: HostLimits | None = None) -> ScenarioGenerator:
    """The stand-in for the plugin generator registered as ``scenario_id``: its description
    and flags are read once, here, from a process of its own; SandboxError when that
    process cannot be built or declare itself."""
    limits = limits or HostLimits()
    with ScenarioProcess(scenario_id, limits=limits) as proc:
        attrs: dict[str, Any] = {
            "description": proc.description,
            "seeded": proc.seeded,
            "varied": proc.varied,
            "__doc__": proc.description,
        }
    cls = type(f"Sandboxed_{scenario_id}", (SandboxedGenerator,), attrs)
    generator: ScenarioGenerator = cls(scenario_id, limits)
    return generator


__all__ = ["SandboxedGenerator", "ScenarioProcess", "sandboxed_generator", "scenario_generator"]
