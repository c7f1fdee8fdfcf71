"""The trust boundary: each algorithm runs in a process of its own, behind a plain-data
channel, and everything that scores it stays on the trusted side (docs/security.md).

- :mod:`~mcabench.sandbox.client` (trusted side): :class:`AlgorithmProcess`, :func:`declare`;
- :mod:`~mcabench.sandbox.protocol`: the frames both sides exchange (JSON and packed floats);
- :mod:`~mcabench.sandbox.zygote`: the clean interpreter algorithm processes are forked from;
- :mod:`~mcabench.sandbox.host`: the algorithm side, the only code that imports an algorithm;
- :mod:`~mcabench.sandbox.landlock`: the kernel restrictions the algorithm process takes on.
"""

from mcabench.sandbox.client import (
    AlgorithmProcess,
    Declaration,
    HostLimits,
    SandboxError,
    declare,
    declare_all,
    setup_document,
)

__all__ = [
    "AlgorithmProcess",
    "Declaration",
    "HostLimits",
    "SandboxError",
    "declare",
    "declare_all",
    "setup_document",
]
