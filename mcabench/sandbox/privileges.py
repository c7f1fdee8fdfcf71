"""Giving up root: a board run as root runs its algorithms as an unprivileged user.

Landlock and seccomp hold for root as for anyone, but a process with root's uid still owns
root's files and could act on them wherever a layer has a gap. So, when the board runs as
root, the algorithm process becomes ``nobody`` (uid and gid 65534, no supplementary groups)
before it restricts itself, with every capability gone but one: ``CAP_DAC_READ_SEARCH``,
so that it can still read the files Landlock lets it read in folders that only root may
open (a root user's virtual environment, a test's temporary site folder). It cannot write,
change, signal or trace anything of root's. The bounding and ambient sets are emptied, so
nothing it executes gets a capability back.
"""

from __future__ import annotations

import ctypes
import os
import sys

UNPRIVILEGED_ID = 65534
"""The uid and gid an algorithm process runs as when the board runs as root (``nobody``)."""

_CAP_DAC_READ_SEARCH = 2
_PR_SET_KEEPCAPS = 8
_PR_CAPBSET_DROP = 24
_PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL = 47, 4
_CAPABILITY_VERSION_3 = 0x20080522
_SYS_CAPSET = 126  # x86-64


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [
        ("effective", ctypes.c_uint32),
        ("permitted", ctypes.c_uint32),
        ("inheritable", ctypes.c_uint32),
    ]


def drop_root(uid: int = UNPRIVILEGED_ID, gid: int = UNPRIVILEGED_ID) -> int | None:
    """Become ``uid``/``gid`` keeping only ``CAP_DAC_READ_SEARCH`` when this process is root;
    the uid it runs as now, or None when it was not root (nothing changed). Linux only
    (elsewhere None). Raises OSError when a step is refused."""
    if not sys.platform.startswith("linux") or os.geteuid() != 0:
        return None
    libc = ctypes.CDLL(None, use_errno=True)

    def prctl(*args: int) -> None:
        if libc.prctl(*args, *([0] * (5 - len(args)))) != 0:
            raise OSError(ctypes.get_errno(), f"prctl{args} failed")

    for cap in range(64):  # the bounding set: nothing it executes gains these
        if cap != _CAP_DAC_READ_SEARCH and libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            break  # past the kernel's last capability
    prctl(_PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL)
    prctl(_PR_SET_KEEPCAPS, 1)
    os.setgroups([])
    os.setresgid(gid, gid, gid)
    os.setresuid(uid, uid, uid)
    prctl(_PR_SET_KEEPCAPS, 0)
    header = _CapHeader(_CAPABILITY_VERSION_3, 0)
    keep = 1 << _CAP_DAC_READ_SEARCH
    data = (_CapData * 2)(_CapData(keep, keep, 0), _CapData(0, 0, 0))
    if libc.syscall(_SYS_CAPSET, ctypes.byref(header), ctypes.byref(data)) != 0:
        raise OSError(ctypes.get_errno(), "capset failed")
    return os.getuid()


__all__ = ["UNPRIVILEGED_ID", "drop_root"]
