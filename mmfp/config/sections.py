"""Reading the composed params: sections, a method's merged block, paths and hashes."""

from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Mapping

from mmfp.config.overrides import DEFAULT_BLOCK
from mmfp.errors import MMFPError


def section(params: Mapping[str, Any], *keys: str) -> Any:
    """A deep copy of ``params[k1][k2]...``, with a clear error when a key is missing."""
    node: Any = params
    for k in keys:
        if not isinstance(node, Mapping) or k not in node:
            raise MMFPError(f"params.yaml lacks {'.'.join(keys)}; add it (see the repository's params.yaml)")
        node = node[k]
    return copy.deepcopy(node)


def merged_section(params: Mapping[str, Any], group: str, name: str | None, task: str) -> dict[str, Any]:
    """``params[group][name].default`` updated with ``params[group][name][task]`` (``name=None``: the
    ``params[group]`` level, as for ``manifold``). Wildcard layers (``methods.*.*.steps``) were written into
    both blocks when the params were composed, so they win over the task blocks of earlier layers."""
    keys = (group, name) if name else (group,)
    node = section(params, *keys)
    out = dict(node.get(DEFAULT_BLOCK) or {})
    out.update(node.get(task) or {})
    return out


def params_root(params: Mapping[str, Any]) -> Path:
    """The folder relative params paths resolve against: that of the params file (``Params.root``)."""
    return Path(getattr(params, "root", None) or ".")


def resolve_path(params: Mapping[str, Any], value: str | Path) -> Path:
    """Resolve a path from params relative to the params file's folder."""
    p = Path(value).expanduser()
    if p.is_absolute():
        return p
    return params_root(params) / p


def params_hash(obj: Any) -> str:
    """A short, stable hash of a params subtree (for run lookup and MLflow tags)."""
    blob = json.dumps(obj, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


# The sections that hold sections (``*``: every key at that level); each must be a mapping.
MAPPING_SECTIONS: tuple[tuple[str, ...], ...] = (
    ("pipeline",), ("text",), ("tasks",), ("tasks", "*"), ("mlflow",), ("manifold",), ("manifold", "*"),
    ("methods",), ("methods", "*"), ("methods", "*", "*"), ("sampling",), ("evaluation",),
    ("evaluation", "classifier"), ("ik",), ("study",),
)


def check_tree(tree: Mapping[str, Any], source: str) -> None:
    """The composed params' shape, with one-line errors naming the key: every section of
    :data:`MAPPING_SECTIONS` present is a mapping (an empty block below the top level may be left empty), and
    every number is finite (``.inf`` and ``.nan`` are refused wherever they are)."""
    for pattern in MAPPING_SECTIONS:
        for key, value in _matches(tree, pattern):
            if isinstance(value, Mapping) or (value is None and len(key) > 1):
                continue
            shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
            raise MMFPError(f"{source}: params key {'.'.join(key)!r} must be a mapping of keys, got "
                            f"{type(value).__name__} {shown}; write it as a block of keys as in the repository's "
                            f"params.yaml")
    _check_finite(tree, (), source)


def _matches(node: Any, pattern: tuple[str, ...], prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    if not pattern:
        return [(prefix, node)]
    if not isinstance(node, Mapping):
        return []
    head, rest = pattern[0], pattern[1:]
    keys = [k for k in node if k != "*"] if head == "*" else [head] if head in node else []
    out: list[tuple[tuple[str, ...], Any]] = []
    for k in keys:
        out += _matches(node[k], rest, (*prefix, str(k)))
    return out


def _check_finite(node: Any, key: tuple[str, ...], source: str) -> None:
    if isinstance(node, Mapping):
        for k, v in node.items():
            _check_finite(v, (*key, str(k)), source)
    elif isinstance(node, (list, tuple)):
        for i, v in enumerate(node):
            _check_finite(v, (*key, f"[{i}]") if key else (f"[{i}]",), source)
    elif isinstance(node, float) and not math.isfinite(node):
        dotted = ".".join(key).replace(".[", "[")
        raise MMFPError(f"{source}: params key {dotted!r} is {node}; give a finite number")
