"""Typed configs: a params block becomes a frozen dataclass, checked on construction.

``from_mapping(cls, raw)`` is what every ``MethodConfig.from_dict`` uses: unknown keys are an error naming
them, and each value is converted to its field's type (YAML reads ``1e-4`` as a string; lists become tuples).
"""

from __future__ import annotations

import typing
from dataclasses import fields
from typing import Any, Mapping, TypeVar

from mmfp.errors import MMFPError

T = TypeVar("T")


def from_mapping(cls: type[T], raw: Mapping[str, Any]) -> T:
    """Build dataclass ``cls`` from a params block; unknown keys and bad values are one-line errors."""
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - names)
    if unknown:
        raise MMFPError(f"{cls.__name__}: unknown params keys {unknown}; valid keys: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    kwargs = {f.name: coerce(cls.__name__, f.name, raw[f.name], hints.get(f.name))
              for f in fields(cls) if f.name in raw}  # type: ignore[arg-type]
    return cls(**kwargs)


def coerce(owner: str, key: str, value: Any, hint: Any) -> Any:
    """Convert a params value to the field's type, or fail naming ``owner.key``."""
    try:
        if hint is float:
            return float(value)
        if hint is int and not isinstance(value, bool):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        if hint is bool:
            if isinstance(value, bool):
                return value
            raise ValueError
        if hint is str:
            return str(value)
        if isinstance(value, list):
            return tuple(value)
        return value
    except (TypeError, ValueError):
        raise MMFPError(f"{owner}.{key}: {value!r} is not a valid {getattr(hint, '__name__', hint)}") from None
