"""Signatures of a board's files: HMAC-SHA256 with a key only the user's supervisor reads.

A board folder holds ``signatures.json``: for results.json and every trajectory file, the
HMAC-SHA256 of its name and bytes under the user's signing key. The key lives in the
user's config folder (:func:`user_config_dir`), created with mode 0600 on first use;
no algorithm process can read it (its Landlock rules allow neither the config folder nor
anything outside its import path, its own folders and the system, docs/security.md). So a
file that an algorithm, a plugin or anyone without the key rewrote after the board fails
:func:`check_file`; ``mcabench verify DIR`` checks a whole folder, and resume reuses nothing
that fails.

Examples
--------
>>> import tempfile
>>> from pathlib import Path
>>> folder = Path(tempfile.mkdtemp())
>>> _ = (folder / "results.json").write_text("{}")
>>> sign_file(folder, folder / "results.json")
>>> check_file(folder, folder / "results.json") is None
True
>>> _ = (folder / "results.json").write_text("{ }")
>>> check_file(folder, folder / "results.json")
'its signature does not match its bytes (changed after the board wrote it)'
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import os
import secrets
import stat
import sys
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcabench.cache import user_cache_dir

CONFIG_VARIABLE = "MCABENCH_CONFIG"
"""Environment variable that names the user's config folder (the signing key's)."""
KEY_NAME = "signing.key"
"""The key's file in the config folder: 32 random bytes, mode 0600."""
SIGNATURES_NAME = "signatures.json"
"""The file in a board folder that holds its files' signatures."""
FORMAT = 1
"""``format`` of signatures.json: 1, HMAC-SHA256 over ``mcabench-signature-v1 NUL name NUL
bytes`` (the name relative to the board folder, ``/``-separated)."""
_DOMAIN = b"mcabench-signature-v1\0"


class SigningError(ValueError):
    """The signing key cannot be read or made (one line: which file, what to do)."""


def user_config_dir() -> Path:
    """The user's config folder: ``$MCABENCH_CONFIG``, else ``$XDG_CONFIG_HOME/mcabench``,
    else ``~/.config/mcabench``."""
    if os.environ.get(CONFIG_VARIABLE):
        return Path(os.environ[CONFIG_VARIABLE])
    xdg = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(xdg) / "mcabench"


def _readable_by_algorithms(folder: Path) -> Path | None:
    """The folder an algorithm process may read that holds ``folder``, if any: the cache
    (an algorithm's own folder is beneath it), the Python installation, the import path."""
    real = Path(os.path.realpath(folder))
    here = os.path.realpath(os.getcwd())
    roots = {str(user_cache_dir()), sys.prefix, sys.base_prefix, sys.exec_prefix}
    roots.update(p for p in sys.path if p and os.path.realpath(p) != here)
    for root in sorted(roots):
        r = Path(os.path.realpath(root))
        if r != Path("/") and (real == r or r in real.parents):
            return r
    return None


def signing_key() -> bytes:
    """The user's signing key, made on first use (32 random bytes, file mode 0600, folder
    0700).

    Raises
    ------
    SigningError
        When the key file cannot be read or made, lies where an algorithm process may read
        it (under the cache or the import path), or others may read it.
    """
    folder = user_config_dir()
    path = folder / KEY_NAME
    inside = _readable_by_algorithms(folder)
    if inside is not None:
        raise SigningError(
            f"{path}: the signing key would lie under {inside}, which algorithms may read; "
            f"set ${CONFIG_VARIABLE} to a folder of its own"
        )
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            pass
        else:
            with os.fdopen(fd, "wb") as fh:
                fh.write(secrets.token_bytes(32))
                fh.flush()
                os.fsync(fh.fileno())
        with open(path, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            key = fh.read(1024)
    except OSError as exc:
        raise SigningError(f"{path}: cannot read or make the signing key: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"{path}: others may read the signing key: chmod 600 {path}")
    if len(key) < 16:
        raise SigningError(f"{path}: the signing key is {len(key)} bytes, expected 32")
    return key


def key_id(key: bytes) -> str:
    """A short name of ``key`` (16 hex digits of its SHA-256), to tell keys apart."""
    return hashlib.sha256(b"mcabench-key-id\0" + key).hexdigest()[:16]


def signature(key: bytes, name: str, data: bytes) -> str:
    """HMAC-SHA256 (hex) of a file's ``name`` (relative to its board folder) and bytes."""
    mac = hmac.new(key, _DOMAIN + name.encode("utf-8") + b"\0", hashlib.sha256)
    mac.update(data)
    return mac.hexdigest()


def relative_name(folder: str | Path, path: str | Path) -> str:
    """``path`` relative to the board folder, ``/``-separated; ValueError outside it."""
    folder, path = Path(folder), Path(path)
    rel = Path(os.path.abspath(path)).relative_to(os.path.abspath(folder))
    return rel.as_posix()


def _read_signatures(folder: Path) -> dict[str, Any]:
    path = folder / SIGNATURES_NAME
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        return {"files": "unreadable"}
    return doc if isinstance(doc, dict) else {"files": "unreadable"}


def _write_signatures(folder: Path, doc: dict[str, Any]) -> None:
    path = folder / SIGNATURES_NAME
    fd, name = tempfile.mkstemp(dir=folder, prefix=".signatures.", suffix=".json")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1, sort_keys=True)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(name, 0o644)
        os.replace(name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(name)
        raise


def sign_file(folder: str | Path, path: str | Path, data: bytes | None = None) -> None:
    """Sign the file ``path`` of the board folder ``folder`` (``data``: its bytes, when the
    caller holds them) into ``folder/signatures.json``; the other files' entries stay."""
    sign_files(folder, [(path, data)])


def sign_files(
    folder: str | Path, files: Iterable[str | Path | tuple[str | Path, bytes | None]]
) -> None:
    """:func:`sign_file` for several files at once (paths, or ``(path, bytes)`` pairs)."""
    folder = Path(folder)
    key = signing_key()
    doc = _read_signatures(folder)
    entries = doc.get("files")
    if doc.get("key_id") != key_id(key) or not isinstance(entries, dict):
        entries = {}  # another key's signatures (or none) say nothing this key can check
    for item in files:
        path, data = item if isinstance(item, tuple) else (item, None)
        name = relative_name(folder, path)
        if data is None:
            data = Path(path).read_bytes()
        entries[name] = signature(key, name, data)
    _write_signatures(
        folder,
        {"format": FORMAT, "algorithm": "hmac-sha256", "key_id": key_id(key), "files": entries},
    )


def check_file(folder: str | Path, path: str | Path, data: bytes | None = None) -> str | None:
    """None when ``path`` carries a good signature in ``folder/signatures.json``, else why
    not (unsigned, signed with another key, changed, unreadable)."""
    folder = Path(folder)
    try:
        key = signing_key()
    except SigningError as exc:
        return str(exc)
    return _check(folder, _read_signatures(folder), key, relative_name(folder, path), data)


def _check(
    folder: Path, doc: dict[str, Any], key: bytes, name: str, data: bytes | None = None
) -> str | None:
    if not doc:
        return f"not signed (the folder has no {SIGNATURES_NAME})"
    entries = doc.get("files")
    if doc.get("format") != FORMAT or not isinstance(entries, dict):
        return f"not signed ({SIGNATURES_NAME} cannot be read)"
    if doc.get("key_id") != key_id(key):
        return "signed with another key (another user's or machine's), not this user's"
    expected = entries.get(name)
    if not isinstance(expected, str):
        return "not signed"
    if data is None:
        try:
            data = (folder / name).read_bytes()
        except OSError as exc:
            return f"cannot be read: {exc.strerror}"
    if not hmac.compare_digest(expected, signature(key, name, data)):
        return "its signature does not match its bytes (changed after the board wrote it)"
    return None


@dataclass
class Verification:
    """What :func:`verify_folder` found.

    Attributes
    ----------
    verified : list of str
        Files (relative to the board folder) whose signature holds.
    bad : dict of str to str
        Every other file checked, with the reason.
    """

    verified: list[str] = field(default_factory=list)
    bad: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every file checked holds its signature."""
        return not self.bad


def verify_folder(folder: str | Path, files: Iterable[str] = ()) -> Verification:
    """Check the signatures of results.json, of ``files`` (names relative to the folder:
    the trajectories results.json refers to, :func:`mcabench.results.board_files`) and of
    every file signatures.json names, in the board folder ``folder``."""
    folder = Path(folder)
    report = Verification()
    try:
        key = signing_key()
    except SigningError as exc:
        report.bad[SIGNATURES_NAME] = str(exc)
        return report
    doc = _read_signatures(folder)
    names = dict.fromkeys(["results.json", *files])
    listed = doc.get("files")
    if isinstance(listed, dict):
        names.update(dict.fromkeys(sorted(listed)))
    for name in names:
        parts = Path(name).parts
        if not parts or Path(name).is_absolute() or ".." in parts:
            report.bad[name] = "names a file outside the board folder"
        elif not (folder / name).is_file():
            report.bad[name] = "signed, but missing"
        elif (why := _check(folder, doc, key, name)) is not None:
            report.bad[name] = why
        else:
            report.verified.append(name)
    return report
