"""Dotted keys: the one way to read and set a value in the params tree.

Every layer goes through here: the tuned files, a profile, a study's budget and its trial values, and
``--set key=value`` on the command line. A key is a path of section names, ``methods.mmfp.waving.steps``.

Rules
-----
* A key must exist in the tree, or name a key of the ``default`` block beside a task block:
  ``manifold.waving.latent_dim`` is valid because ``manifold.default.latent_dim`` is (it creates the
  ``waving`` block or key). Anything else is an :class:`~mmfp.errors.MMFPError` naming the source and key.
* ``*`` stands for every section at that level in which the rest of the key is valid:
  ``methods.*.*.steps`` sets ``steps`` in every method's ``default`` block and in each of its task blocks,
  so it wins over what earlier layers put in those task blocks. A wildcard must match something.
* Within one layer, keys with more wildcards are applied first, so ``methods.*.*.steps: 300`` and
  ``methods.mmfp.waving.steps: 600`` in one file give waving 600 whatever their order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import yaml

from mmfp.errors import MMFPError

WILDCARD = "*"
DEFAULT_BLOCK = "default"
Tree = dict[str, Any]


@dataclass(frozen=True)
class Assignment:
    """One ``key = value``, with where it came from (a file, ``--set``, a study) for error messages."""

    key: tuple[str, ...]
    value: Any
    source: str

    @property
    def dotted(self) -> str:
        return ".".join(self.key)

    @property
    def n_wildcards(self) -> int:
        return sum(part == WILDCARD for part in self.key)


def split_key(dotted: str, source: str) -> tuple[str, ...]:
    """``"a.b.c"`` -> ``("a", "b", "c")``; an empty part is an error."""
    parts = tuple(p.strip() for p in str(dotted).split("."))
    if not parts or any(not p for p in parts):
        raise MMFPError(f"{source}: bad params key {dotted!r}: expected dotted names, e.g. tasks.toy2d.seed")
    return parts


def parse_assignment(item: str, source: str = "--set") -> Assignment:
    """``"a.b.c=value"`` (the value read as YAML: ``3``, ``1e-3``, ``[64, 64]``, ``none``)."""
    if "=" not in item:
        raise MMFPError(f"bad override {_short(item)} ({source}): expected key=value, e.g. tasks.toy2d.seed=3")
    key, raw = item.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as exc:  # !!float abc: ValueError
        raise MMFPError(f"bad override {_short(item)} ({source}): the value is not valid YAML ({_first_line(exc)[:120]})") from None
    if not acyclic(value):
        raise MMFPError(f"bad override {_short(item)} ({source}): the value refers to itself (a YAML alias inside "
                        f"its own anchor); write the value out")
    return Assignment(split_key(key, source), value, source)


def acyclic(value: Any, _path: tuple[int, ...] = ()) -> bool:
    """Whether a YAML value is a tree (``&a [*a]`` makes a list that contains itself)."""
    if not isinstance(value, (list, dict)):
        return True
    if id(value) in _path:
        return False
    children = value.values() if isinstance(value, dict) else value
    return all(acyclic(v, (*_path, id(value))) for v in children)


def flatten(mapping: Mapping[str, Any], source: str, prefix: tuple[str, ...] = ()) -> list[Assignment]:
    """A nested layer (``{methods: {"*": {"*": {steps: 300}}}}``, dotted keys allowed at any depth) as a list
    of assignments to its leaves. An empty mapping assigns nothing."""
    out: list[Assignment] = []
    for key, value in mapping.items():
        path = prefix + split_key(key, source)
        if isinstance(value, Mapping):
            out += flatten(value, source, path)
        else:
            out.append(Assignment(path, value, source))
    return out


def apply(tree: Tree, items: Mapping[str, Any] | Iterable[str] | Iterable[Assignment] | None,
          source: str = "--set") -> None:
    """Apply one layer to ``tree`` in place (see the module's rules for order and wildcards)."""
    if items is None:
        return
    if isinstance(items, Mapping):
        assignments = flatten(items, source)
    else:
        listed = list(items)
        assignments = []
        for item in listed:
            a = item if isinstance(item, Assignment) else parse_assignment(item, source)
            # a mapping value (``--set 'manifold.default={latent_dim: 4}'``) sets the keys it names
            assignments += flatten(a.value, a.source, a.key) if isinstance(a.value, Mapping) else [a]
    for a in sorted(assignments, key=lambda a: -a.n_wildcards):  # stable: file order among equals
        assign(tree, a)


def assign(tree: Tree, a: Assignment) -> None:
    """Set one (possibly wildcard) key in ``tree``, or fail naming its source."""
    targets = expand(tree, a.key)
    if not targets:
        what = "matches no section" if a.n_wildcards else "see params.yaml for the valid keys"
        raise MMFPError(f"unknown params key {a.dotted!r} ({a.source}); {what}")
    _check_finite(a.value, a)
    for parts in targets:
        _check_kind(tree, parts, a)
        _set(tree, parts, a.value, a)


def expand(tree: Tree, key: Sequence[str]) -> list[tuple[str, ...]]:
    """The concrete keys a (possibly wildcard) key stands for: every valid one, in tree order."""
    if WILDCARD not in key:
        return [tuple(key)] if is_known(tree, key) else []
    i = list(key).index(WILDCARD)
    found, node = _walk(tree, key[:i])
    if not found or not isinstance(node, dict):
        return []
    out: list[tuple[str, ...]] = []
    for child, value in node.items():
        if child != WILDCARD and (isinstance(value, dict) or value is None):
            out += expand(tree, (*key[:i], child, *key[i + 1:]))
    return out


def is_known(tree: Tree, key: Sequence[str]) -> bool:
    """Whether ``key`` exists in ``tree``, or under the ``default`` block beside one of its sections."""
    node: Any = tree
    for depth, part in enumerate(key):
        if not isinstance(node, dict):
            return False
        default = node.get(DEFAULT_BLOCK)
        if isinstance(default, dict) and part != DEFAULT_BLOCK and _exists(default, key[depth + 1:]):
            return True
        if part not in node:
            return False
        node = node[part]
    return True


def get(tree: Mapping[str, Any], key: str | Sequence[str], fallback: bool = True) -> Any:
    """The value at ``key``. With ``fallback``, a task block that lacks the last part (or is absent) reads its
    ``default`` block, as :func:`~mmfp.config.sections.merged_section` does: ``manifold.pouring.latent_dim``
    -> ``manifold.default.latent_dim``."""
    parts = split_key(key, "params") if isinstance(key, str) else tuple(key)
    found, value = _walk(tree, parts)
    if not found and fallback and len(parts) >= 2 and parts[-2] != DEFAULT_BLOCK:
        found, value = _walk(tree, (*parts[:-2], DEFAULT_BLOCK, parts[-1]))
    if not found:
        raise MMFPError(f"params have no key {'.'.join(parts)!r}; see params.yaml for the valid keys")
    return value


def _walk(node: Any, parts: Sequence[str]) -> tuple[bool, Any]:
    for part in parts:
        if not isinstance(node, Mapping) or part not in node:
            return False, None
        node = node[part]
    return True, node


def _exists(node: Any, rest: Sequence[str]) -> bool:
    return _walk(node, rest)[0]


def _set(tree: Tree, parts: Sequence[str], value: Any, a: Assignment) -> None:
    node: Any = tree
    for part in parts[:-1]:
        if node.get(part) is None:
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            raise MMFPError(f"params key {a.dotted!r} ({a.source}): {part!r} is a value, not a section")
    node[parts[-1]] = value


def _check_finite(value: Any, a: Assignment) -> None:
    """``.inf`` and ``.nan`` are no params value (they would surface as a non-finite loss at step 1)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise MMFPError(f"params key {a.dotted!r} ({a.source}): {value} is not a finite number; give a finite value")
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_finite(v, a)


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean (true/false)"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a section"
    return "a string" if isinstance(value, str) else f"a {type(value).__name__}"


def _is_number_text(value: Any) -> bool:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; :func:`~mmfp.config.typed.coerce` converts it."""
    try:
        return isinstance(value, str) and math.isfinite(float(value))
    except ValueError:
        return False


def _check_kind(tree: Tree, parts: Sequence[str], a: Assignment) -> None:
    """A value must keep the kind of the one it replaces (or of the ``default`` block's value for a new task key):
    a section stays a section, a number a number, a boolean a boolean, a list a list. ``null`` replaces anything."""
    found, old = _walk(tree, parts)
    if not found and len(parts) >= 2:
        found, old = _walk(tree, (*parts[:-2], DEFAULT_BLOCK, parts[-1]))
    new = a.value
    if not found or old is None or new is None:
        return
    where = f"params key {'.'.join(parts)!r} ({a.source})"
    if isinstance(old, Mapping):
        if not isinstance(new, Mapping):
            keys = ", ".join(str(k) for k in list(old)[:3]) or "KEY"
            raise MMFPError(f"{where} is a section (keys {keys}...), not a value; set one of its keys instead, "
                            f"e.g. {'.'.join(parts)}.{next(iter(old), 'KEY')}=VALUE")
        return
    if isinstance(old, bool):
        ok = isinstance(new, bool)
    elif isinstance(old, (int, float)):
        ok = (isinstance(new, (int, float)) and not isinstance(new, bool)) or _is_number_text(new)
    elif isinstance(old, (list, tuple)):
        ok = isinstance(new, (list, tuple))
    else:  # a string: any single value
        ok = not isinstance(new, (list, tuple, Mapping))
    if not ok:
        raise MMFPError(f"{where}: {_short(new)} is {_kind(new)}, but the key holds {_kind(old)} ({_short(old)}); "
                        f"give {_kind(old)}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
