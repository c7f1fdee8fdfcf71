"""An algorithm's settable parameters: their schema, checking a variant's values, building it.

An algorithm takes its settings as frozen dataclasses passed to ``__init__`` (``config=``,
and for some others such as ``longitudinal=``). Their fields of plain types (numbers,
booleans, strings, a ``Literal`` of strings, each optionally ``None``) are its parameters:
``hp_wn`` for a field of ``config``, ``longitudinal.hp_wn`` for one of ``longitudinal``.
The schema is plain data (:func:`parameter_schema`), computed in the algorithm's own process
and sent in its declaration, so that the supervisor checks a variant (:func:`check_params`)
without importing the algorithm; the algorithm's process applies the same check again and
builds the instance (:func:`build`).

A variant is written ``ID[name=value,...]`` on the command line (:func:`parse_spec`); the
board hands it to the algorithm's process as :func:`build_text`, the same form with values
in JSON, read back by :func:`parse_build`.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import json
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal

Value = float | int | bool | str | None
"""A parameter's value: JSON scalars only."""

TYPE_WORDS = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "text"}


class ParameterError(ValueError):
    """A variant names a parameter its algorithm does not have, or a value of the wrong type;
    the message is one line naming the algorithm, the parameter and the known ones.

    Examples
    --------
    >>> schema = [{"name": "gain", "type": "float", "optional": False, "choices": None,
    ...            "default": 0.5}]
    >>> check_params("my-mca", {"gain": "fast"}, schema)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
        ...
    mcabench.parameters.ParameterError: my-mca parameter gain takes a number (float), got 'fast' ...
    """


def _plain_type(hint: Any) -> tuple[str, bool, list[str] | None] | None:
    """``(type name, None allowed, choices)`` of a field's type hint; None when the field
    is not a plain parameter (a tuple, an array, a nested dataclass)."""
    optional = False
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        optional = len(rest) < len(args)
        if len(rest) != 1:
            return None
        hint = rest[0]
        args = typing.get_args(hint)
    if typing.get_origin(hint) is Literal:
        if args and all(isinstance(a, str) for a in args):
            return "str", optional, list(args)
        return None
    for kind in (bool, int, float, str):
        if hint is kind:
            return kind.__name__, optional, None
    return None


def _config_arguments(cls: type) -> dict[str, type]:
    """``__init__`` arguments of ``cls`` whose type is a dataclass (``X`` or ``X | None``)."""
    try:
        hints = typing.get_type_hints(cls.__init__)  # type: ignore[misc]
        params = inspect.signature(cls.__init__).parameters  # type: ignore[misc]
    except Exception:  # an unresolvable annotation: the class offers no parameters
        return {}
    out: dict[str, type] = {}
    for name in params:
        hint = hints.get(name)
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            rest = [a for a in typing.get_args(hint) if a is not type(None)]
            hint = rest[0] if len(rest) == 1 else None
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            out[name] = hint
    return out


def _current(algorithm: Any, name: str, config_type: type) -> Any:
    """The settings ``algorithm`` was built with for argument ``name`` (its attribute of that
    name, where it keeps one), else the dataclass's defaults; None when neither exists."""
    value = getattr(algorithm, name, None)
    if isinstance(value, config_type):
        return value
    try:
        return config_type()
    except TypeError:  # required fields: nothing to start a variant from
        return None


def parameter_schema(algorithm: Any) -> list[dict[str, Any]]:
    """The parameters of ``algorithm`` (an instance built with its defaults), as plain data.

    Each entry holds ``name`` (``field`` of ``config``, ``argument.field`` of another
    settings argument), ``type`` (``"float"``, ``"int"``, ``"bool"`` or ``"str"``),
    ``optional`` (``None`` allowed), ``choices`` (the strings a ``Literal`` allows, or
    ``None``) and ``default`` (the instance's value).

    Examples
    --------
    >>> from mcabench.algorithms.washout import ClassicalWashout
    >>> hp_wn = next(p for p in parameter_schema(ClassicalWashout()) if p["name"] == "hp_wn")
    >>> hp_wn["type"], hp_wn["default"]
    ('float', 1.0)
    """
    schema: list[dict[str, Any]] = []
    for arg, config_type in _config_arguments(type(algorithm)).items():
        current = _current(algorithm, arg, config_type)
        if current is None:
            continue
        try:
            hints = typing.get_type_hints(config_type)
        except Exception:
            continue
        prefix = "" if arg == "config" else f"{arg}."
        for f in dataclasses.fields(current):
            plain = _plain_type(hints.get(f.name))
            default = getattr(current, f.name)
            plain_default = default is None or isinstance(default, bool | int | float | str)
            if plain is None or not plain_default:
                continue
            kind, optional, choices = plain
            schema.append({"name": prefix + f.name, "type": kind, "optional": optional,
                           "choices": choices, "default": default})  # fmt: skip
    return schema


def _type_text(entry: Mapping[str, Any]) -> str:
    if entry.get("choices"):
        text = " or ".join(map(repr, entry["choices"]))
    else:
        text = f"{TYPE_WORDS.get(entry['type'], entry['type'])} ({entry['type']})"
    return text + (" or none" if entry.get("optional") else "")


def _coerce(value: Any, entry: Mapping[str, Any]) -> Value:
    """``value`` as the parameter's type; ValueError when it is not one. Text (as the command
    line gives it) is read as the type says; typed values (TOML, Python) must match."""
    kind = entry["type"]
    if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null")):
        if entry.get("optional"):
            return None
        raise ValueError
    if kind == "str":
        if not isinstance(value, str):
            raise ValueError
        if entry.get("choices") and value not in entry["choices"]:
            raise ValueError
        return value
    if kind == "bool":
        if isinstance(value, bool):
            return value
        words = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}
        if isinstance(value, str) and value.strip().lower() in words:
            return words[value.strip().lower()]
        raise ValueError
    if isinstance(value, bool):
        raise ValueError
    if isinstance(value, str):
        value = int(value) if kind == "int" else float(value)
    if kind == "int":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise ValueError
        return value
    if not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError
    return float(value)


def check_params(
    algorithm_id: str, params: Mapping[str, Any], schema: list[dict[str, Any]]
) -> dict[str, Value]:
    """``params`` checked against ``schema`` (:func:`parameter_schema`) and converted to the
    parameters' types: ``"0.8"`` becomes 0.8 for a float. Raises :class:`ParameterError`, one
    line, at the first unknown name or value of the wrong type.

    Examples
    --------
    >>> schema = [{"name": "gain", "type": "float", "optional": False, "choices": None,
    ...            "default": 0.5}]
    >>> check_params("my-mca", {"gain": "0.8"}, schema)
    {'gain': 0.8}
    >>> check_params("my-mca", {"gian": "0.8"}, schema)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    mcabench.parameters.ParameterError: my-mca has no parameter 'gian' (did you mean ...
    """
    by_name = {entry["name"]: entry for entry in schema}
    out: dict[str, Value] = {}
    for name, value in params.items():
        entry = by_name.get(name)
        if entry is None:
            known = ", ".join(by_name) if by_name else "none (it takes no parameters)"
            close = difflib.get_close_matches(name, list(by_name), n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParameterError(
                f"{algorithm_id} has no parameter {name!r}{hint}; its parameters: {known}"
            )
        try:
            out[name] = _coerce(value, entry)
        except (ValueError, TypeError):
            raise ParameterError(
                f"{algorithm_id} parameter {name} takes {_type_text(entry)}, got {value!r} "
                f"(default {entry['default']!r})"
            ) from None
    return out


def build(cls: type, params: Mapping[str, Any]) -> Any:
    """An instance of algorithm class ``cls`` with ``params`` (checked with
    :func:`check_params`) set on its default settings; ``cls()`` when there are none.

    Examples
    --------
    >>> from mcabench.algorithms.washout import ClassicalWashout
    >>> washout = build(ClassicalWashout, {"hp_wn": "2.0"})
    >>> next(p["default"] for p in parameter_schema(washout) if p["name"] == "hp_wn")
    2.0
    """
    if not params:
        return cls()
    default = cls()
    algorithm_id = str(getattr(cls, "id", cls.__name__))
    values = check_params(algorithm_id, params, parameter_schema(default))
    arguments = _config_arguments(cls)
    changes: dict[str, dict[str, Value]] = {}
    for name, value in values.items():
        arg, _, field = name.rpartition(".")
        changes.setdefault(arg or "config", {})[field] = value
    kwargs = {
        arg: dataclasses.replace(_current(default, arg, arguments[arg]), **fields)
        for arg, fields in changes.items()
    }
    return cls(**kwargs)


# -- the text of a variant ----------------------------------------------------------------


def split_top(text: str, sep: str) -> list[str]:
    """``text`` split at ``sep`` outside brackets and double quotes.

    Examples
    --------
    >>> split_top("a[x=1,y=2],b", ",")
    ['a[x=1,y=2]', 'b']
    """
    parts, depth, quoted, escaped, start = [], 0, False, False, 0
    for i, c in enumerate(text):
        if escaped:
            escaped = False
        elif quoted and c == "\\":
            escaped = True
        elif c == '"':
            quoted = not quoted
        elif quoted:
            continue
        elif c == "[":
            depth += 1
        elif c == "]":
            depth -= 1
        elif c == sep and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_spec(text: str) -> tuple[str, dict[str, str]]:
    """``(id, {name: value text})`` of ``ID`` or ``ID[name=value,...]``; a value may be
    quoted (``"a,b"``). ValueError, one line, when the text is not of that form.

    Examples
    --------
    >>> parse_spec("classical-washout[hp_wn=0.8, k_hp=0.5]")
    ('classical-washout', {'hp_wn': '0.8', 'k_hp': '0.5'})
    """
    return _parse(text, unquote=True)


def _parse(text: str, *, unquote: bool) -> tuple[str, dict[str, str]]:
    text = text.strip()
    if "[" not in text:
        if "]" in text or not text:
            raise ValueError(f"{text!r}: a variant reads ID[name=value,...]")
        return text, {}
    name, _, rest = text.partition("[")
    if not rest.endswith("]") or not name.strip():
        raise ValueError(f"{text!r}: a variant reads ID[name=value,...]")
    params: dict[str, str] = {}
    body = rest[:-1]
    for item in split_top(body, ",") if body.strip() else []:
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key:
            raise ValueError(f"{text!r}: {item.strip()!r} is not name=value")
        if key in params:
            raise ValueError(f"{text!r}: {key} is given twice")
        if unquote and len(value) >= 2 and value[0] == value[-1] == '"':
            value = value[1:-1]
        params[key] = value
    return name.strip(), params


def build_text(algorithm_id: str, params: Mapping[str, Value]) -> str:
    """``ID[name=json,...]``: what the board hands to the algorithm's process (checked,
    typed values, in the parameters' order); ``ID`` when there are none.

    Examples
    --------
    >>> from mcabench.algorithms.washout import ClassicalWashout
    >>> build_text("classical-washout", {"hp_wn": 2.0})
    'classical-washout[hp_wn=2.0]'
    >>> build_text("classical-washout", {})
    'classical-washout'
    """
    if not params:
        return algorithm_id
    items = ",".join(f"{k}={json.dumps(v)}" for k, v in params.items())
    return f"{algorithm_id}[{items}]"


def parse_build(text: str) -> tuple[str, dict[str, Value]]:
    """``(id, params)`` of :func:`build_text`'s form (also a plain id).

    Examples
    --------
    >>> parse_build('classical-washout[hp_wn=2.0,name="a,b"]')
    ('classical-washout', {'hp_wn': 2.0, 'name': 'a,b'})
    >>> parse_build("classical-washout")
    ('classical-washout', {})
    """
    algorithm_id, raw = _parse(text, unquote=False)
    try:
        return algorithm_id, {key: json.loads(value) for key, value in raw.items()}
    except ValueError:
        raise ValueError(f"{text!r}: a value is not JSON") from None


__all__ = [
    "ParameterError",
    "build",
    "build_text",
    "check_params",
    "parameter_schema",
    "parse_build",
    "parse_spec",
    "split_top",
]
