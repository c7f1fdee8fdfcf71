"""Each layer of the sandbox on its own (docs/security.md, "The layers"), in a child
process that takes on that layer only and reports what it could still do."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mcabench.sandbox import landlock, seccomp


def _child(code: str, cwd: Path) -> dict[str, int]:
    """Run ``code`` (which fills the dict ``seen``) in a fresh interpreter; its ``seen``."""
    script = "import json, os, socket, sys\nseen = {}\n" + textwrap.dedent(code)
    script += "\nprint(json.dumps(seen))\n"
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    seen: dict[str, int] = json.loads(done.stdout.splitlines()[-1])
    return seen


TRY = """
def attempt(name, action):
    try:
        action()
        seen[name] = 1
    except OSError:
        seen[name] = 0
"""


@pytest.mark.skipif(not seccomp.supported(), reason="the filter is built for x86-64 Linux")
def test_the_seccomp_filter_refuses_sockets_and_metadata_and_keeps_the_channel(
    tmp_path: Path,
) -> None:
    (tmp_path / "file").write_text("x")
    seen = _child(
        TRY
        + """
a, b = socket.socketpair()
from mcabench.sandbox import seccomp
seccomp.install()
attempt("socket", lambda: socket.socket().close())
attempt("socketpair", lambda: socket.socketpair())
attempt("chmod", lambda: os.chmod("file", 0o600))
attempt("utime", lambda: os.utime("file", (0, 0)))
attempt("setxattr", lambda: os.setxattr("file", "user.x", b"1"))
attempt("sendto_with_address", lambda: a.sendto(b"x", "/nonexistent"))
attempt("write", lambda: open("file", "a").write("y"))
a.sendall(b"step")
seen["channel"] = int(b.recv(4) == b"step")
pid = os.fork()
if pid == 0:
    os._exit(7)
seen["fork_status"] = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
""",
        tmp_path,
    )
    for refused in ("socket", "socketpair", "chmod", "utime", "setxattr", "sendto_with_address"):
        assert seen[refused] == 0, refused
    assert (seen["write"], seen["channel"], seen["fork_status"]) == (1, 1, 7)
    assert (tmp_path / "file").stat().st_mode & 0o777 != 0o600


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root")
def test_a_root_process_becomes_nobody_and_keeps_only_its_reading(tmp_path: Path) -> None:
    secret = tmp_path / "secret"
    secret.write_text("root's")
    secret.chmod(0o600)
    seen = _child(
        TRY
        + f"""
from mcabench.sandbox.privileges import UNPRIVILEGED_ID, drop_root
seen["uid"] = drop_root()
seen["read"] = int(open({str(secret)!r}).read() == "root's")
attempt("write", lambda: open({str(secret)!r}, "a").write("x"))
attempt("signal_init", lambda: os.kill(1, 0))
attempt("setuid_back", lambda: os.setuid(0))
""",
        tmp_path,
    )
    assert seen["uid"] == 65534
    assert seen["read"] == 1  # CAP_DAC_READ_SEARCH: what Landlock lets it read
    assert (seen["write"], seen["signal_init"], seen["setuid_back"]) == (0, 0, 0)
    assert secret.read_text() == "root's"


@pytest.mark.skipif(landlock.abi_version() < 1, reason="no Landlock on this kernel")
def test_landlock_takes_every_right_the_kernel_offers(tmp_path: Path) -> None:
    rights = landlock.offered()
    own = tmp_path / "own"
    own.mkdir()
    listener = socket.socket(socket.AF_UNIX)
    listener.bind(str(tmp_path / "sock"))
    listener.listen(1)
    try:
        seen = _child(
            TRY
            + f"""
from mcabench.sandbox.landlock import restrict
restrict([os.getcwd()])
def connect():
    with socket.socket(socket.AF_UNIX) as s:
        s.connect({str(tmp_path / "sock")!r})
attempt("path_socket", connect)
attempt("read_outside", lambda: open({str(Path(__file__))!r}).read())
attempt("write_own", lambda: open("mine", "w").write("x"))
""",
            own,
        )
    finally:
        listener.close()
    assert (seen["read_outside"], seen["write_own"]) == (0, 1)
    if rights.to_json()["pathname_unix_sockets"]:
        assert seen["path_socket"] == 0
