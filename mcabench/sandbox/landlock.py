"""Linux Landlock: the algorithm process gives up writing files, networking and signalling.

Landlock (Linux 5.13+) lets an unprivileged process restrict itself and every process it
starts, irrevocably. The algorithm process calls :func:`restrict` after its set-up and
before it imports the algorithm, so that the algorithm's code

- can write, create or remove files only beneath the folders it is given (its own
  temporary folder) and ``/dev/null``;
- can read only what it is given to read (the Python installation, its import path, the
  packages of mcabench and of the algorithm, its cache folder) and the system's libraries,
  configuration and devices: not the board's output folder, not the scenario files, not
  the supervisor's command line in ``/proc``;
- can neither bind nor connect TCP sockets, nor bind, connect or send UDP datagrams, nor
  connect to Unix sockets that have a path, as far as the kernel offers those rights;
- can neither signal nor connect to the abstract Unix sockets of processes outside its
  sandbox (where the kernel scopes them), nor ``ptrace`` them or read their memory.

Which rights exist is asked of the kernel itself (:func:`offered`): every right this
module knows and the kernel accepts is handled, so a newer kernel restricts more without a
change here. Where the kernel has no Landlock, :func:`restrict` returns ``None`` and the row
says so (docs/security.md).
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

_SYS_CREATE_RULESET = 444
_SYS_ADD_RULE = 445
_SYS_RESTRICT_SELF = 446
_PR_SET_NO_NEW_PRIVS = 38
_RULE_PATH_BENEATH = 1
_CREATE_RULESET_VERSION = 1

# Filesystem access rights (linux/landlock.h); a right the kernel does not know is refused
# by landlock_create_ruleset, which is how :func:`offered` finds those it has.
_EXECUTE, _WRITE_FILE, _READ_FILE, _READ_DIR = 1 << 0, 1 << 1, 1 << 2, 1 << 3
_WRITE_RIGHTS = (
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
    | (1 << 13)  # REFER (link or rename across folders)
    | (1 << 14)  # TRUNCATE
    | (1 << 15)  # IOCTL_DEV
)
_RESOLVE_UNIX = 1 << 16
"""Connecting to a Unix socket that has a path: granted nowhere, so that no such socket
(a fork server's, a desktop session's) can be reached."""
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1
_NET_BIND_UDP, _NET_CONNECT_SEND_UDP = 1 << 2, 1 << 3
_NET_RIGHTS = _NET_BIND_TCP | _NET_CONNECT_TCP | _NET_BIND_UDP | _NET_CONNECT_SEND_UDP
_SCOPE_ABSTRACT_UNIX_SOCKET, _SCOPE_SIGNAL = 1 << 0, 1 << 1
_SCOPES = _SCOPE_ABSTRACT_UNIX_SOCKET | _SCOPE_SIGNAL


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


@dataclass(frozen=True)
class Offered:
    """The Landlock rights this kernel accepts, of those this module knows (bit masks)."""

    abi: int
    fs: int
    net: int
    scoped: int

    def to_json(self) -> dict[str, Any]:
        """What a row records of its Landlock layer."""
        return {
            "abi": self.abi,
            "pathname_unix_sockets": bool(self.fs & _RESOLVE_UNIX),
            "tcp": _all(self.net, _NET_BIND_TCP | _NET_CONNECT_TCP),
            "udp": _all(self.net, _NET_BIND_UDP | _NET_CONNECT_SEND_UDP),
            "abstract_unix_sockets": bool(self.scoped & _SCOPE_ABSTRACT_UNIX_SOCKET),
            "signals": bool(self.scoped & _SCOPE_SIGNAL),
        }


def _all(mask: int, rights: int) -> bool:
    return mask & rights == rights


def _accepted(libc: Any, fs: int = 0, net: int = 0, scoped: int = 0) -> bool:
    attr = _RulesetAttr(handled_access_fs=fs, handled_access_net=net, scoped=scoped)
    fd = int(libc.syscall(_SYS_CREATE_RULESET, ctypes.byref(attr), ctypes.sizeof(attr), 0))
    if fd < 0:
        return False
    os.close(fd)
    return True


@functools.cache
def offered() -> Offered:
    """Ask the kernel which rights it has: each known right is tried in a ruleset of its
    own (a ruleset is a file descriptor, closed at once; nothing is restricted)."""
    abi = abi_version()
    if abi <= 0:
        return Offered(0, 0, 0, 0)
    libc = ctypes.CDLL(None, use_errno=True)
    known_fs = _EXECUTE | _READ_FILE | _READ_DIR | _WRITE_RIGHTS | _RESOLVE_UNIX
    masks = []
    for field, known in (("fs", known_fs), ("net", _NET_RIGHTS), ("scoped", _SCOPES)):
        mask = 0
        for bit in range(64):
            if known >> bit & 1 and _accepted(libc, **{field: 1 << bit}):
                mask |= 1 << bit
        masks.append(mask)
    return Offered(abi, *masks)


_FILE_RIGHTS = _EXECUTE | _WRITE_FILE | _READ_FILE | (1 << 14) | (1 << 15)
"""The rights a rule on a single file (not a folder) may grant."""

SYSTEM_READABLE = ("/usr", "/lib", "/lib64", "/lib32", "/bin", "/sbin", "/etc", "/sys", "/dev",
                   "/proc/self", "/proc/thread-self", "/proc/sys", "/proc/cpuinfo",
                   "/proc/meminfo", "/proc/stat", "/proc/loadavg")  # fmt: skip
"""What every process needs to read: libraries, configuration, devices, CPU topology, its
own ``/proc`` entries (not other processes')."""


def restrict(writable: Sequence[str], readable: Sequence[str] = ()) -> Offered | None:
    """Restrict this process (and its future children) as the module docstring says.

    ``writable``: folders the process may still read and write beneath; ``readable``: files
    and folders it may still read (and execute) beneath, besides :data:`SYSTEM_READABLE`;
    everything else can be neither read nor written. Paths that do not exist are skipped.
    Returns the rights enforced (:func:`offered`), or ``None`` when the kernel offers no
    Landlock (nothing is restricted then). Raises OSError when Landlock refuses the ruleset.
    """
    rights = offered()
    if rights.abi <= 0:
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    read = _EXECUTE | _READ_FILE | _READ_DIR
    write = rights.fs & _WRITE_RIGHTS
    attr = _RulesetAttr(
        handled_access_fs=rights.fs, handled_access_net=rights.net, scoped=rights.scoped
    )
    ruleset = int(libc.syscall(_SYS_CREATE_RULESET, ctypes.byref(attr), ctypes.sizeof(attr), 0))
    if ruleset < 0:
        raise OSError(ctypes.get_errno(), "landlock_create_ruleset failed")
    rules = [(p, read) for p in (*SYSTEM_READABLE, *readable)]
    rules += [(p, read | write) for p in writable] + [("/dev/null", read | _WRITE_FILE)]
    try:
        for path, allowed in rules:
            try:
                fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            except OSError:
                continue  # not on this machine
            try:
                if not os.path.isdir(path):
                    allowed &= _FILE_RIGHTS  # a rule on a file may only grant file rights
                rule = _PathBeneathAttr(allowed_access=allowed & rights.fs, parent_fd=fd)
                if libc.syscall(_SYS_ADD_RULE, ruleset, _RULE_PATH_BENEATH, ctypes.byref(rule), 0):
                    raise OSError(ctypes.get_errno(), f"landlock_add_rule failed for {path}")
            finally:
                os.close(fd)
        set_no_new_privs()
        if libc.syscall(_SYS_RESTRICT_SELF, ruleset, 0):
            raise OSError(ctypes.get_errno(), "landlock_restrict_self failed")
    finally:
        os.close(ruleset)
    return rights


def set_no_new_privs() -> None:
    """``prctl(PR_SET_NO_NEW_PRIVS)``: nothing this process executes can gain privileges
    (set-user-ID programs, file capabilities). Landlock and seccomp both need it."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0):
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
