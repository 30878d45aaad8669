"""Config dataclasses ↔ JSON and command-line text: one ``from_dict`` and one typed value parser.

Every config of the project (layers, learners, trainers) is a frozen dataclass with ``to_dict()``; it
rebuilds with :func:`config_from_dict` (unknown keys are an error, JSON lists become the tuples the
fields declare) and a ``--set key=value`` text becomes a field's value with :func:`parse_field_value`
(its declared type decides; text that does not parse is rejected, ``"ture"`` is not a bool).

A leaf module: it imports nothing of the project, so every layer may use it.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

C = TypeVar("C")

TRUE_WORDS = ("1", "true", "yes", "on")
FALSE_WORDS = ("0", "false", "no", "off")


@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """``{field name: resolved type}`` of a dataclass (string annotations evaluated)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_tuple(tp: Any) -> bool:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return any(_is_tuple(a) for a in typing.get_args(tp) if a is not type(None))
    return tp is tuple or origin is tuple


def _tuples(value: Any) -> Any:
    """JSON lists (nested) → tuples."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def config_from_dict(cls: type[C], data: Mapping[str, Any]) -> C:
    """Rebuild the dataclass ``cls`` from its ``to_dict()`` JSON: unknown keys raise ``ValueError``
    naming them (they would be silently dropped), lists become tuples where the field is a tuple, and
    a bad value raises ``ValueError`` naming the config."""
    hints = field_types(cls)
    unknown = sorted(set(data) - set(hints))
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown keys {unknown}")
    values = {k: _tuples(v) if _is_tuple(hints[k]) else v for k, v in data.items()}
    try:
        return cls(**values)
    except TypeError as exc:
        raise ValueError(f"{cls.__name__}: {exc}") from exc


def check_overrides(name: str, overrides: Mapping[str, Any], cls: type, set_here: tuple[str, ...] = ()) -> None:
    """``overrides`` (a config's ``{field: value}`` for another config ``cls``, e.g. a trainer's learner knobs)
    may name fields of ``cls`` except ``set_here`` (those the owner sets itself); ``ValueError`` otherwise."""
    known = set(field_types(cls)) - set(set_here)
    bad = sorted(set(overrides) - known)
    if bad:
        raise ValueError(f"{name}: {bad} cannot be set here; settable fields of {cls.__name__}: "
                         f"{', '.join(sorted(known))}")


def parse_value(tp: Any, raw: str) -> Any:
    """Command-line text → a value of type ``tp`` (bool, int, float, str, Literal, tuples, ``X | None``);
    ``ValueError`` when it does not parse."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    text = raw.strip()
    if origin in (Union, types.UnionType):
        if type(None) in args and text.lower() in ("none", "null", ""):
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return parse_value(arg, raw)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError("; ".join(errors))
    if origin is Literal:
        if text not in [str(a) for a in args]:
            raise ValueError(f"{raw!r} is not one of {', '.join(map(str, args))}")
        return next(a for a in args if str(a) == text)
    if tp is bool:
        if text.lower() in TRUE_WORDS:
            return True
        if text.lower() in FALSE_WORDS:
            return False
        raise ValueError(f"{raw!r} is not a bool (use one of {', '.join(TRUE_WORDS + FALSE_WORDS)})")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{raw!r} is not an integer") from None
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{raw!r} is not a number") from None
    if tp is str:
        return raw
    if origin is tuple:
        items = [t for t in text.split(",") if t.strip()] if text else []
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(parse_value(args[0], t) for t in items)
        if len(items) != len(args):
            raise ValueError(f"{raw!r}: expected {len(args)} comma-separated values")
        return tuple(parse_value(a, t) for a, t in zip(args, items, strict=True))
    raise ValueError(f"values of type {tp} cannot be given on the command line")


def parse_field_value(cls: type, name: str, raw: str) -> Any:
    """The text ``raw`` parsed as the value of field ``name`` of the dataclass ``cls``."""
    hints = field_types(cls)
    if name not in hints:
        raise ValueError(f"{cls.__name__} has no field {name!r}; fields: {', '.join(sorted(hints))}")
    return parse_value(hints[name], raw)
