"""Typed, immutable option structs and their validated construction from YAML data.

Every subsystem declares its options as a frozen dataclass whose fields are made with
:func:`option` (default, allowed range, unit, one-line doc). :func:`parse_options` builds such a
struct from a plain mapping and fails with a :class:`ConfigError` that names the file and the dotted
key for an unknown key, a missing key, a wrong type or an out-of-range value.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or mapping that does not match the option schema."""

    def __init__(self, source: str, key: str, message: str) -> None:
        super().__init__(f"{source}: {key}: {message}")
        self.source = source
        self.key = key


def option(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    doc: str = "",
) -> Any:
    """A dataclass field with a default and validation metadata.

    ``lo``/``hi`` are inclusive bounds applied to numbers and to every element of numeric tuples.
    """
    meta = {"lo": lo, "hi": hi, "unit": unit, "doc": doc}
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults (options are immutable)")
    return dataclasses.field(default=default, metadata=meta)


def _check_range(value: float, meta: Mapping[str, Any], source: str, key: str) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not math.isfinite(value):
        raise ConfigError(source, key, f"must be finite, got {value!r}")
    if lo is not None and value < lo:
        raise ConfigError(source, key, f"must be >= {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ConfigError(source, key, f"must be <= {hi}, got {value!r}")


def _coerce(value: Any, tp: Any, meta: Mapping[str, Any], source: str, key: str) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"must be a mapping, got {type(value).__name__}")
        return parse_options(tp, value, source=source, prefix=key)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(source, key, f"must be one of {list(choices)}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], meta, source, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"must be a list, got {type(value).__name__}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise ConfigError(source, key, f"must have {len(args)} elements, got {len(value)}")
            elem_types = list(args)
        return tuple(
            _coerce(v, t, meta, source, f"{key}[{i}]") for i, (v, t) in enumerate(zip(value, elem_types, strict=True))
        )
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"must be an integer, got {value!r}")
        _check_range(float(value), meta, source, key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"must be a number, got {value!r}")
        _check_range(float(value), meta, source, key)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported option type {tp!r} for {key}")


def parse_options(cls: type[T], data: Mapping[str, Any], *, source: str, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``; every field must be present.

    Raises:
        ConfigError: unknown, missing, mistyped or out-of-range key (named with its dotted path).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix or "<root>", "must be a mapping")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for name in data:
        if name not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(source, _join(prefix, str(name)), f"unknown key (known keys: {known})")
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(prefix, name)
        if name not in data:
            raise ConfigError(source, key, "missing key")
        values[name] = _coerce(data[name], hints[name], f.metadata, source, key)
    return cls(**values)


def merge_overrides(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (mappings merge, everything else replaces)."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = v
    return out


def defaults_of(cls: type[Any]) -> dict[str, Any]:
    """The defaults of an options dataclass as plain data (nested structs become dicts)."""
    out: dict[str, Any] = {}
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out[f.name] = defaults_of(hints[f.name])
        else:
            out[f.name] = list(f.default) if isinstance(f.default, tuple) else f.default
    return out


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name
