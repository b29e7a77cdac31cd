"""Loading ``params.yaml``: every number that matters lives there.

The repository's ``params.yaml`` is the default; ``MMFP_PARAMS`` or an explicit path overrides it.
Values can be overridden with dotted ``key=value`` strings (``--set`` on the CLI).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from pathlib import Path
from typing import Any

import yaml

from mmfp.errors import MMFPError

REPO_ROOT = Path(__file__).resolve().parent.parent.parent


def default_params_path() -> Path:
    """The params file in use: ``$MMFP_PARAMS`` if set, else ``./params.yaml`` if present,
    else the repository's own ``params.yaml``."""
    env = os.environ.get("MMFP_PARAMS")
    if env:
        return Path(env)
    cwd = Path.cwd() / "params.yaml"
    if cwd.exists():
        return cwd
    return REPO_ROOT / "params.yaml"


def load_params(path: str | Path | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    """Read the params file and apply ``key.sub=value`` overrides (values parsed as YAML)."""
    p = Path(path) if path is not None else default_params_path()
    if not p.exists():
        raise MMFPError(f"params file not found: {p}; pass --params or run from the repository root")
    with open(p) as fh:
        params = yaml.safe_load(fh) or {}
    params["_params_dir"] = str(p.resolve().parent)
    for item in overrides or []:
        apply_override(params, item)
    return params


def apply_override(params: dict[str, Any], item: str) -> None:
    """Apply one ``a.b.c=value`` override in place. The key must exist, or be a key of a sibling
    ``default`` block: ``manifold.waving.latent_dim`` is valid because ``manifold.default.latent_dim``
    exists, and creates the ``waving`` block or key."""
    if "=" not in item:
        raise MMFPError(f"bad override {item!r}: expected key=value, e.g. tasks.toy2d.seed=3")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    if not _known_key(params, parts):
        raise MMFPError(f"unknown params key {key!r}; see params.yaml for the valid keys")
    node: Any = params
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise MMFPError(f"params key {key!r}: {part!r} is a value, not a section")
    node[parts[-1]] = yaml.safe_load(raw)


def _known_key(params: dict[str, Any], parts: list[str]) -> bool:
    """Whether ``parts`` exists in ``params``, or under a ``default`` block beside one of its sections."""

    def exists(node: Any, rest: list[str]) -> bool:
        for part in rest:
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return True

    node: Any = params
    for depth, part in enumerate(parts):
        if not isinstance(node, dict):
            return False
        if isinstance(node.get("default"), dict) and part != "default" and exists(node["default"], parts[depth + 1:]):
            return True
        if part not in node:
            return False
        node = node[part]
    return True


def section(params: dict[str, Any], *keys: str) -> dict[str, Any]:
    """A deep copy of ``params[k1][k2]...``, with a clear error when a key is missing."""
    node: Any = params
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            raise MMFPError(f"params.yaml lacks {'.'.join(keys)}; add it (see the repository's params.yaml)")
        node = node[k]
    return copy.deepcopy(node)


def resolve_path(params: dict[str, Any], value: str) -> Path:
    """Resolve a path from params relative to the params file's folder."""
    p = Path(value).expanduser()
    if p.is_absolute():
        return p
    return Path(params.get("_params_dir", ".")) / p


def params_hash(obj: Any) -> str:
    """A short, stable hash of a params subtree (for run lookup and MLflow tags)."""
    blob = json.dumps(obj, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]
