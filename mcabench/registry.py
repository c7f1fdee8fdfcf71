"""Where algorithms and scenarios come from: built-ins and entry-point plugins.

Built-ins are listed by the ``mcabench.algorithms`` and ``mcabench.scenarios`` packages
(``BUILTIN_ALGORITHMS`` / ``BUILTIN_SCENARIOS``: id -> ``"module:attribute"``). Third-party
packages add entries to the entry-point groups of the same names. Nothing is imported until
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
SCENARIO_GROUP = "mcabench.scenarios"

Kind = Literal["algorithm", "scenario"]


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
    kind : {"algorithm", "scenario"}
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


def _import_target(target: str) -> Any:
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


@cache
def _entries(kind: Kind) -> dict[str, Entry]:
    package = importlib.import_module(
        "mcabench.algorithms" if kind == "algorithm" else "mcabench.scenarios"
    )
    builtin: dict[str, str] = getattr(
        package, "BUILTIN_ALGORITHMS" if kind == "algorithm" else "BUILTIN_SCENARIOS"
    )
    extra: frozenset[str] = getattr(package, "NOT_ON_DEFAULT_BOARD", frozenset())
    group = ALGORITHM_GROUP if kind == "algorithm" else SCENARIO_GROUP
    entries = {
        name: Entry(name, target, "built-in", kind, default=name not in extra)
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


def default_ids(kind: Kind) -> list[str]:
    """Ids of the default board's algorithms or scenarios (built-ins, in registry order)."""
    return [e.id for e in _entries(kind).values() if e.default]


def algorithm_entries() -> dict[str, Entry]:
    """All registered algorithms by id (built-ins first, then plugins), unloaded."""
    return dict(_entries("algorithm"))


def scenario_entries() -> dict[str, Entry]:
    """All registered scenario generators by id (built-ins first, then plugins), unloaded."""
    return dict(_entries("scenario"))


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
        return check(entry, _import_target(entry.target))
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        if not entry.builtin:
            warnings.warn(
                f"{kind} plugin {name!r} ({entry.origin}) is broken: {reason}",
                PluginWarning,
                stacklevel=3,
            )
        raise RegistryError(f"{kind} {name!r} cannot be loaded: {reason}") from exc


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
