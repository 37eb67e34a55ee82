"""Declarative, validated fields for the frozen configuration records.

Every field is declared with its default, a check and the reason for its default (`doc`), so that
validation, the scenario reference (docs/configuration.md) and `swarmctl scenario show` come from one
place. A check takes (name, value) and returns the normalised value (ints become floats for float
fields, strings become enum members, lists become tuples) or raises ConfigError naming the field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from enum import Enum
from typing import Any, TypeVar

E = TypeVar("E", bound=Enum)
Check = Callable[[str, Any], Any]


class ConfigError(ValueError):
    """Our user's mistake (bad scenario or robot file, bad CLI value): reported in one line, never a traceback."""


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def real(lo: float | None = None, *, strict: bool = False) -> Check:
    """A finite float, optionally >= lo (> lo when strict)."""

    def check(name: str, value: Any) -> float:
        v = _number(name, value)
        if lo is not None and (v <= lo if strict else v < lo):
            raise ConfigError(f"{name} must be {'>' if strict else '>='} {lo:g}, got {v:g}")
        return v

    return check


def bounded(lo: float, hi: float) -> Check:
    """A finite float in [lo, hi] (a latitude, a longitude)."""

    def check(name: str, value: Any) -> float:
        v = _number(name, value)
        if not lo <= v <= hi:
            raise ConfigError(f"{name} must be in {lo:g} .. {hi:g}, got {v:g}")
        return v

    return check


def integer(lo: int | None = None, hi: int | None = None) -> Check:
    def check(name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        if lo is not None and value < lo:
            raise ConfigError(f"{name} must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise ConfigError(f"{name} must be <= {hi}, got {value}")
        return value

    return check


def boolean() -> Check:
    def check(name: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value

    return check


def choice(enum: type[E]) -> Check:
    def check(name: str, value: Any) -> E:
        try:
            return enum(value)
        except ValueError:
            names = ", ".join(str(m.value) for m in enum)
            raise ConfigError(f"{name} must be one of {names}, got {value!r}") from None

    return check


def points() -> Check:
    """A list of [x_m, y_m] pairs -> tuple of (x, y) float tuples."""

    def check(name: str, value: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name} must be a list of [x_m, y_m] pairs")
        out = []
        for i, p in enumerate(value):
            ok = isinstance(p, list | tuple) and len(p) == 2
            ok = ok and all(not isinstance(c, bool) and isinstance(c, int | float) and math.isfinite(c) for c in p)
            if not ok:
                raise ConfigError(f"{name}[{i}] must be [x_m, y_m], got {p!r}")
            out.append((float(p[0]), float(p[1])))
        return tuple(out)

    return check


def spec(default: Any, check: Check, doc: str) -> Any:
    """A dataclass field with its check and the reason for its default."""
    return dataclasses.field(default=default, metadata={"check": check, "doc": doc})


def validate(obj: Any) -> None:
    """Run every field's check on a frozen dataclass instance, storing the normalised values."""
    for f in dataclasses.fields(obj):
        check = f.metadata.get("check")
        if check is not None:
            object.__setattr__(obj, f.name, check(f.name, getattr(obj, f.name)))


def field_names(cls: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def field_docs(cls: Any) -> list[tuple[str, Any, str]]:
    """(name, default, doc) of every field, in declaration order."""
    return [(f.name, f.default, str(f.metadata.get("doc", ""))) for f in dataclasses.fields(cls)]


def from_mapping(cls: Any, section: str, data: Any) -> Any:
    """Build a record from one TOML table; an unknown key is an error naming the section."""
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] must be a table")
    known = set(field_names(cls))
    for key in data:
        if key not in known:
            raise ConfigError(f"unknown key {key!r} in [{section}]")
    return cls(**data)


def to_mapping(obj: Any) -> dict[str, Any]:
    """Plain TOML-ready values (enums as their values, point tuples as lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, Enum):
            v = v.value
        elif isinstance(v, tuple):
            v = [list(p) if isinstance(p, tuple) else p for p in v]
        out[f.name] = v
    return out
