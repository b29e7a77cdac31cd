"""Typed configs: a params block becomes a frozen dataclass, checked on construction.

``from_mapping(cls, raw)`` is what every ``MethodConfig.from_dict`` uses: unknown keys are an error naming
them, and each value is converted to its field's type (YAML reads ``1e-4`` as a string; lists become tuples).
"""

from __future__ import annotations

import math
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
    """Convert a params value to the field's type, or fail naming ``owner.key``: numbers must be finite
    (``.inf``, ``.nan`` and ``1e400`` are refused), a ``tuple[X, ...]`` field takes a list of X."""
    try:
        if hint is float:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise TypeError
            out = float(value)
            if not math.isfinite(out):
                raise MMFPError(f"{owner}.{key}: {value!r} is not a finite number; give a finite value")
            return out
        if hint is int:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise TypeError
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        if hint is bool:
            if isinstance(value, bool):
                return value
            raise ValueError
        if hint is str:
            if isinstance(value, (list, tuple, dict)):
                raise TypeError
            return str(value)
        if typing.get_origin(hint) is tuple:
            args = typing.get_args(hint)
            if not isinstance(value, (list, tuple)):
                raise TypeError
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(coerce(owner, key, v, args[0]) for v in value)
            if len(args) != len(value):
                raise ValueError
            return tuple(coerce(owner, key, v, a) for v, a in zip(value, args))
        if isinstance(value, list):
            return tuple(value)
        return value
    except (TypeError, ValueError, OverflowError):
        what = getattr(hint, "__name__", None) if typing.get_origin(hint) is None else None
        raise MMFPError(f"{owner}.{key}: {_short(value)} is not a valid {what or hint}") from None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
