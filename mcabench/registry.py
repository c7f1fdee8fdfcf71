"""Where algorithms, scenarios and reproductions come from: built-ins and entry-point plugins.

Built-ins are listed by the packages named as the algorithm and scenario entry-point groups
(:data:`ALGORITHM_GROUP`, :data:`SCENARIO_GROUP`): ``BUILTIN_ALGORITHMS``,
``BUILTIN_REPRODUCTIONS`` and ``BUILTIN_METRICS`` in the first, ``BUILTIN_SCENARIOS`` in the
second, each id -> ``"module:attribute"``. Third-party packages add algorithms, scenarios and
reproductions to the entry-point groups (:data:`REPRODUCTION_GROUP` for the last). The
framework names no algorithm and no scenario: those two constants are the only place it
spells the packages' names (``tests/framework/test_structure.py``). Nothing is imported until
an entry is used; the entry-point table is read once, on first use, never at import of
mcabench. A plugin that fails to load is reported as broken (with a warning) and never takes
the rest of the registry down with it.
"""

from __future__ import annotations

import difflib
import importlib
import re
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from importlib.metadata import entry_points
from typing import Any, Literal

from mcabench.types import CueingAlgorithm, ScenarioGenerator

ALGORITHM_GROUP = "mcabench.algorithms"
"""Entry-point group of algorithm plugins, and the package of the built-in algorithms (whose
tables list the built-in algorithms, reproductions and metrics)."""
SCENARIO_GROUP = "mcabench.scenarios"
"""Entry-point group of scenario plugins, and the package of the built-in scenarios."""
REPRODUCTION_GROUP = "mcabench.reproductions"
"""Entry-point group of a plugin's reproductions: name -> ``"module:attribute"`` of a
:class:`mcabench.reproduce.Reproduction`."""

Kind = Literal["algorithm", "scenario", "reproduction"]

ALGORITHMS_TABLE = "BUILTIN_ALGORITHMS"
"""The built-in package's table of algorithms: id -> ``"module:Class"``."""
_SOURCES: dict[Kind, tuple[str, str, str]] = {
    "algorithm": (ALGORITHM_GROUP, ALGORITHMS_TABLE, ALGORITHM_GROUP),
    "scenario": (SCENARIO_GROUP, "BUILTIN_SCENARIOS", SCENARIO_GROUP),
    "reproduction": (ALGORITHM_GROUP, "BUILTIN_REPRODUCTIONS", REPRODUCTION_GROUP),
}
"""Per kind: the package whose table lists the built-ins, the table, the plugins' group."""


class RegistryError(LookupError):
    """An id is unknown, or its entry cannot be loaded (the message says why)."""


class PluginWarning(UserWarning):
    """A plugin could not be loaded; the rest of mcabench goes on without it."""


@dataclass(frozen=True)
class Entry:
    """One registered algorithm or scenario, before it is loaded.

    Attributes
    ----------
    id : str
        The name used on the command line and in results.
    target : str
        ``"module:attribute"`` of the class (algorithms) or generator instance (scenarios).
    origin : str
        ``"built-in"`` or ``"plugin <distribution> <version>"``.
    kind : {"algorithm", "scenario", "reproduction"}
        What it registers.
    default : bool
        Whether the default board (``mcabench run`` with no ids) includes it: built-ins not
        listed in their package's ``NOT_ON_DEFAULT_BOARD``.
    """

    id: str
    target: str
    origin: str
    kind: Kind
    default: bool = False

    @property
    def builtin(self) -> bool:
        """Whether mcabench itself ships this entry."""
        return self.origin == "built-in"


def import_target(target: str) -> Any:
    """The object ``"module:attribute"`` names, imported into this process (built-in code,
    or a plugin's behind the trust boundary: never a plugin's on the trusted side)."""
    module_name, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def _plugin_entries(group: str, kind: Kind) -> dict[str, Entry]:
    out: dict[str, Entry] = {}
    for ep in entry_points(group=group):
        dist = getattr(ep, "dist", None)
        origin = f"plugin {dist.name} {dist.version}" if dist is not None else "plugin"
        out.setdefault(ep.name, Entry(ep.name, ep.value, origin, kind))
    return out


def builtin_table(package: str, table: str) -> dict[str, str]:
    """A built-in package's table (``BUILTIN_METRICS`` of :data:`ALGORITHM_GROUP`): id ->
    ``"module:attribute"``, empty where the package has none. Imports only the package's
    ``__init__``, which holds the tables."""
    found: dict[str, str] = getattr(importlib.import_module(package), table, {})
    return dict(found)


@cache
def _entries(kind: Kind) -> dict[str, Entry]:
    package, table, group = _SOURCES[kind]
    builtin = builtin_table(package, table)
    # A reproduction is on no board; the others are unless their package leaves them out.
    extra: frozenset[str] = getattr(
        importlib.import_module(package), "NOT_ON_DEFAULT_BOARD", frozenset()
    )
    entries = {
        name: Entry(
            name, target, "built-in", kind, default=kind != "reproduction" and name not in extra
        )
        for name, target in builtin.items()
    }
    for name, entry in _plugin_entries(group, kind).items():
        if name in entries:
            warnings.warn(
                f"{entry.origin} registers {kind} {name!r}, which is built in; "
                "the plugin's entry is ignored",
                PluginWarning,
                stacklevel=3,
            )
            continue
        entries[name] = entry
    return entries


def default_ids(kind: Kind, platform: str = "axes") -> list[str]:
    """Ids of the default board's algorithms or scenarios (built-ins, in registry order).

    ``platform``: ``"hexapod"`` adds the built-ins its package lists in
    ``ON_HEXAPOD_BOARD`` (runs that need six channels, a country road's heave and yaw),
    which a default board on the axes platform leaves out, and leaves out those in
    ``NOT_ON_HEXAPOD_BOARD``."""
    module = importlib.import_module(_SOURCES[kind][0])
    extra: frozenset[str] = frozenset()
    left: frozenset[str] = frozenset()
    if platform == "hexapod":
        extra = getattr(module, "ON_HEXAPOD_BOARD", frozenset())
        left = getattr(module, "NOT_ON_HEXAPOD_BOARD", frozenset())
    return [
        e.id
        for e in _entries(kind).values()
        if (e.default or (e.builtin and e.id in extra)) and not (e.builtin and e.id in left)
    ]


def algorithm_entries() -> dict[str, Entry]:
    """All registered algorithms by id (built-ins first, then plugins), unloaded."""
    return dict(_entries("algorithm"))


def scenario_entries() -> dict[str, Entry]:
    """All registered scenario generators by id (built-ins first, then plugins), unloaded."""
    return dict(_entries("scenario"))


def reproduction_entries() -> dict[str, Entry]:
    """All registered reproductions by name (built-ins first, then plugins), unloaded: their
    names come from the tables and the entry-point metadata, without importing any."""
    return dict(_entries("reproduction"))


def refresh() -> None:
    """Forget the cached entry-point table and loaded entries (after installing a plugin)."""
    _entries.cache_clear()
    _load.cache_clear()


def _check_algorithm(entry: Entry, obj: Any) -> type[CueingAlgorithm]:
    if not (isinstance(obj, type) and issubclass(obj, CueingAlgorithm)):
        raise TypeError(f"{entry.target} is not a CueingAlgorithm subclass")
    cls_id = getattr(obj, "id", None)
    if cls_id != entry.id:
        raise TypeError(f"{entry.target} has id {cls_id!r}, but is registered as {entry.id!r}")
    return obj


def _check_scenario(entry: Entry, obj: Any) -> ScenarioGenerator:
    if isinstance(obj, type) and issubclass(obj, ScenarioGenerator):
        obj = obj()
    if not isinstance(obj, ScenarioGenerator):
        raise TypeError(f"{entry.target} is not a ScenarioGenerator (class or instance)")
    if obj.id != entry.id:
        raise TypeError(f"{entry.target} has id {obj.id!r}, but is registered as {entry.id!r}")
    return obj


@cache
def _load(kind: Kind, name: str) -> Any:
    entries = _entries(kind)
    if name not in entries:
        raise RegistryError(
            f"unknown {kind} {name!r}{suggest(name, entries)}; `mcabench list` shows them all"
        )
    entry = entries[name]
    check: Callable[[Entry, Any], Any] = (
        _check_algorithm if kind == "algorithm" else _check_scenario
    )
    try:
        return check(entry, import_target(entry.target))
    except Exception as exc:
        raise _broken(entry, exc) from exc


def import_entry(entry: Entry) -> Any:
    """The object ``entry.target`` names, imported into this process (a reproduction's
    specification: the caller checks its type). A plugin's that fails to import warns
    (:class:`PluginWarning`); either way :class:`RegistryError` says why."""
    try:
        return import_target(entry.target)
    except Exception as exc:
        raise _broken(entry, exc) from exc


def _broken(entry: Entry, exc: Exception) -> RegistryError:
    """The error of an entry that cannot be loaded; a plugin's warns as well
    (:class:`PluginWarning`), so that a board that goes on without it still says why."""
    reason = f"{type(exc).__name__}: {exc}"
    if not entry.builtin:
        warnings.warn(
            f"{entry.kind} plugin {entry.id!r} ({entry.origin}) is broken: {reason}",
            PluginWarning,
            stacklevel=4,
        )
    return RegistryError(f"{entry.kind} {entry.id!r} cannot be loaded: {reason}")


def algorithm_class(name: str) -> type[CueingAlgorithm]:
    """The class registered as ``name``. Raises :class:`RegistryError` when unknown or broken."""
    cls: type[CueingAlgorithm] = _load("algorithm", name)
    return cls


def make_algorithm(name: str, params: Mapping[str, Any] | None = None) -> CueingAlgorithm:
    """A new instance of algorithm ``name``: its default configuration, with ``params``
    (a variant's parameters, :mod:`mcabench.parameters`) set on it. Raises
    :class:`~mcabench.parameters.ParameterError` for a parameter it does not have."""
    from mcabench.parameters import build

    algorithm: CueingAlgorithm = build(algorithm_class(name), params or {})
    return algorithm


def scenario_generator(name: str) -> ScenarioGenerator:
    """The built-in generator registered as ``name``; :class:`RegistryError` when unknown,
    broken, or a plugin's: a plugin's generator is never imported on the trusted side, and
    :func:`mcabench.sandbox.scenarios.scenario_generator` gives its stand-in instead."""
    entry = _entries("scenario").get(name)
    if entry is not None and not entry.builtin:
        raise RegistryError(
            f"scenario {name!r} is a plugin's ({entry.origin}): its code runs behind the "
            "trust boundary, through mcabench.sandbox.scenarios.scenario_generator"
        )
    return import_scenario_generator(name)


def import_scenario_generator(name: str) -> ScenarioGenerator:
    """The generator registered as ``name``, imported into this process: what
    :func:`scenario_generator` gives for a built-in, and what the sandboxed process of a
    plugin's generator runs (never call it for a plugin on the trusted side)."""
    gen: ScenarioGenerator = _load("scenario", name)
    return gen


_ROLE = re.compile(r":[a-z:]+:`~?([^`]*)`")
_LITERAL = re.compile(r"``([^`]*)``")
_CODE = r"(?:``[^`]*``|:[a-z:]+:`[^`]*`)"
_CODE_ASIDE = re.compile(rf"\s*\(\s*{_CODE}(?:\s*,\s*{_CODE})*\s*\)")
"""A parenthesis that holds only code (``(``ppo-paper``)``): left out of a summary."""
_SENTENCE_END = re.compile(
    r"(?<!\be\.g)(?<!\bi\.e)(?<!\bal)(?<!\bcf)(?<!\bvs)[.!?](?=\s+[A-Z]|\s*$)"
)
"""The end of a sentence: not that of "e.g.", "et al." and the like."""
SUMMARY_CHARS = 300
"""Longest summary ``mcabench list`` prints, characters (cut at a word, with an ellipsis)."""


def summary(obj: Any) -> str:
    """One whole sentence on what ``obj`` (an algorithm or scenario, class or instance) is,
    for ``mcabench list``: the first sentence of its ``description`` or docstring, in plain
    text, with the classes of registered algorithms named by their ids.

    Examples
    --------
    >>> from mcabench.algorithms.ppo import PPOSensedCueing
    >>> summary(PPOSensedCueing)
    'As ppo, with the policy trained on the sensed reward.'
    """
    cls = obj if isinstance(obj, type) else type(obj)
    text = str(getattr(obj, "description", "") or "").strip() or (cls.__doc__ or "").strip()
    text = " ".join(text.split("\n\n", 1)[0].split())
    if not text:
        return ""
    text = _CODE_ASIDE.sub("", text)
    # A base class that is itself registered reads as its id ("As ppo, with ...").
    found = {c.__name__: getattr(c, "id", None) for c in cls.__mro__[1:]}
    ids: dict[str, str] = {name: i for name, i in found.items() if isinstance(i, str)}
    starts_with_id = False
    for name, base_id in ids.items():
        role = rf":class:`~?[\w.]*\b{name}`"
        text = re.sub(rf"^{role}\s+(with|without)\b", rf"As {base_id}, \1", text)
        starts_with_id |= bool(re.match(rf"^{role}", text))
        text = re.sub(role, base_id, text)
    text = plain_text(text)
    end = _SENTENCE_END.search(text)
    if end is not None:
        text = text[: end.end()]
    if len(text) > SUMMARY_CHARS:
        text = text[: SUMMARY_CHARS - 1].rsplit(" ", 1)[0] + "…"
    elif text[-1] not in ".!?":
        text += "."
    return text if starts_with_id else text[0].upper() + text[1:]


def plain_text(line: str) -> str:
    """A docstring line without reStructuredText markup: ``:class:`X``` and ````x```` become
    ``X`` and ``x`` (as ``mcabench list`` prints descriptions)."""
    line = _ROLE.sub(r"\1", line)
    return _LITERAL.sub(r"\1", line).replace("`", "")


def suggest(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``known`` ids, or ``""``."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    if not close:
        return ""
    return f" (did you mean {' or '.join(map(repr, close))}?)"
