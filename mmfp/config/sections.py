"""Reading the composed params: sections, a method's merged block, paths and hashes."""

from __future__ import annotations

import copy
import hashlib
import json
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
