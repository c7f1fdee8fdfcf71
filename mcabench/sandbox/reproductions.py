"""A plugin's reproduction, read behind the trust boundary.

A reproduction (:class:`mcabench.reproduce.Reproduction`) is plain data, but a plugin's
lives in a module of the plugin, and importing that module runs the plugin's code. So the
trusted side reads it from a sandboxed process of its own, with the layers of an
algorithm's (docs/security.md), as JSON: :func:`declared_reproduction`. Its rows then run
as board rows do, each algorithm in a process of its own.
"""

from __future__ import annotations

from typing import Any

from mcabench.sandbox.supervised import HostLimits, SandboxedProcess, SandboxError


class ReproductionProcess(SandboxedProcess):
    """A plugin's reproduction in its own process; its declaration is the specification."""

    role = "reproduction"

    def __init__(self, name: str, *, limits: HostLimits | None = None) -> None:
        from mcabench.registry import reproduction_entries

        entry = reproduction_entries().get(name)
        super().__init__(name, limits=limits, module=entry.target if entry is not None else None)


def declared_reproduction(name: str, *, limits: HostLimits | None = None) -> dict[str, Any]:
    """The specification of the plugin reproduction ``name``, as plain data (for
    :func:`mcabench.reproduce.from_json`); :class:`~mcabench.registry.RegistryError` when
    its process cannot declare it."""
    from mcabench.registry import RegistryError

    try:
        with ReproductionProcess(name, limits=limits) as proc:
            spec = proc.declared.get("reproduction")
    except SandboxError as exc:
        raise RegistryError(f"reproduction {name!r} cannot be loaded: {exc}") from None
    if not isinstance(spec, dict):
        raise RegistryError(f"reproduction {name!r} sent no specification")
    return spec


__all__ = ["ReproductionProcess", "declared_reproduction"]
