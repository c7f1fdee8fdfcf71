"""Linux Landlock: the algorithm process gives up writing files, networking and signalling.

Landlock (Linux 5.13+) lets an unprivileged process restrict itself and every process it
starts, irrevocably. The algorithm process calls :func:`restrict` after its set-up and
before it imports the algorithm, so that the algorithm's code

- can write, create or remove files only beneath the folders it is given (its own
  temporary folder and its own cache folder) and ``/dev/null``;
- can read only what it is given to read (the Python installation, its import path, the
  packages of mcabench and of the algorithm) and the system's libraries, configuration and
  devices: not the board's output folder, not the scenario files, not the supervisor's
  command line in ``/proc``;
- can neither bind nor connect TCP sockets (ABI 4+);
- can neither signal nor connect to the abstract Unix sockets of processes outside its
  sandbox (ABI 6+), nor ``ptrace`` them or read their memory (any ABI).

Where the kernel has no Landlock, :func:`restrict` returns ``None`` and the row says so
(docs/security.md).
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Sequence

_SYS_CREATE_RULESET = 444
_SYS_ADD_RULE = 445
_SYS_RESTRICT_SELF = 446
_PR_SET_NO_NEW_PRIVS = 38
_RULE_PATH_BENEATH = 1
_CREATE_RULESET_VERSION = 1

# Filesystem access rights (linux/landlock.h), by the ABI that introduced them.
_EXECUTE, _WRITE_FILE, _READ_FILE, _READ_DIR = 1 << 0, 1 << 1, 1 << 2, 1 << 3
_WRITE_RIGHTS = {
    1: (
        _WRITE_FILE
        | (1 << 4)  # REMOVE_DIR
        | (1 << 5)  # REMOVE_FILE
        | (1 << 6)  # MAKE_CHAR
        | (1 << 7)  # MAKE_DIR
        | (1 << 8)  # MAKE_REG
        | (1 << 9)  # MAKE_SOCK
        | (1 << 10)  # MAKE_FIFO
        | (1 << 11)  # MAKE_BLOCK
        | (1 << 12)  # MAKE_SYM
    ),
    2: 1 << 13,  # REFER (link or rename across folders)
    3: 1 << 14,  # TRUNCATE
    5: 1 << 15,  # IOCTL_DEV
}
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1
_SCOPE_ABSTRACT_UNIX_SOCKET, _SCOPE_SIGNAL = 1 << 0, 1 << 1


class _RulesetAttr(ctypes.Structure):
    _fields_ = [
        ("handled_access_fs", ctypes.c_uint64),
        ("handled_access_net", ctypes.c_uint64),
        ("scoped", ctypes.c_uint64),
    ]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1  # the kernel's struct is packed
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def abi_version() -> int:
    """The kernel's Landlock ABI (0: none, or not Linux)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        version = int(libc.syscall(_SYS_CREATE_RULESET, None, 0, _CREATE_RULESET_VERSION))
    except (OSError, AttributeError):
        return 0
    return max(version, 0)


_FILE_RIGHTS = _EXECUTE | _WRITE_FILE | _READ_FILE | (1 << 14) | (1 << 15)
"""The rights a rule on a single file (not a folder) may grant."""

SYSTEM_READABLE = ("/usr", "/lib", "/lib64", "/lib32", "/bin", "/sbin", "/etc", "/sys", "/dev",
                   "/proc/self", "/proc/thread-self", "/proc/sys", "/proc/cpuinfo",
                   "/proc/meminfo", "/proc/stat", "/proc/loadavg")  # fmt: skip
"""What every process needs to read: libraries, configuration, devices, CPU topology, its
own ``/proc`` entries (not other processes')."""


def restrict(writable: Sequence[str], readable: Sequence[str] = ()) -> int | None:
    """Restrict this process (and its future children) as the module docstring says.

    ``writable``: folders the process may still read and write beneath; ``readable``: files
    and folders it may still read (and execute) beneath, besides :data:`SYSTEM_READABLE`;
    everything else can be neither read nor written. Paths that do not exist are skipped.
    Returns the ABI version enforced, or ``None`` when the kernel offers no Landlock
    (nothing is restricted then). Raises OSError when Landlock refuses the ruleset.
    """
    abi = abi_version()
    if abi <= 0:
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    write = 0
    for since, rights in _WRITE_RIGHTS.items():
        if abi >= since:
            write |= rights
    read = _EXECUTE | _READ_FILE | _READ_DIR
    attr = _RulesetAttr(
        handled_access_fs=write | read,
        handled_access_net=(_NET_BIND_TCP | _NET_CONNECT_TCP) if abi >= 4 else 0,
        scoped=(_SCOPE_ABSTRACT_UNIX_SOCKET | _SCOPE_SIGNAL) if abi >= 6 else 0,
    )
    size = ctypes.sizeof(_RulesetAttr) if abi >= 6 else (16 if abi >= 4 else 8)
    ruleset = int(libc.syscall(_SYS_CREATE_RULESET, ctypes.byref(attr), size, 0))
    if ruleset < 0:
        raise OSError(ctypes.get_errno(), "landlock_create_ruleset failed")
    rules = [(p, read) for p in (*SYSTEM_READABLE, *readable)]
    rules += [(p, read | write) for p in writable] + [("/dev/null", read | _WRITE_FILE)]
    try:
        for path, rights in rules:
            try:
                fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            except OSError:
                continue  # not on this machine
            try:
                if not os.path.isdir(path):
                    rights &= _FILE_RIGHTS  # a rule on a file may only grant file rights
                rule = _PathBeneathAttr(allowed_access=rights & (write | read), parent_fd=fd)
                if libc.syscall(_SYS_ADD_RULE, ruleset, _RULE_PATH_BENEATH, ctypes.byref(rule), 0):
                    raise OSError(ctypes.get_errno(), f"landlock_add_rule failed for {path}")
            finally:
                os.close(fd)
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0):
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
        if libc.syscall(_SYS_RESTRICT_SELF, ruleset, 0):
            raise OSError(ctypes.get_errno(), "landlock_restrict_self failed")
    finally:
        os.close(ruleset)
    return abi
