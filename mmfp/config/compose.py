"""Composing the params tree from its layers, lowest first:

1. ``params.yaml``: the hand-written defaults (a ``default`` block per group and method, task blocks);
2. ``configs/tuned/<study>.yaml``: one file per applied study (``mmfp study best NAME --apply``), in sorted
   order; each is the study's best-trial record, of which the ``overrides`` (dotted keys) are applied;
3. ``configs/profiles/<name>.yaml``: the profile named by the top-level ``profile`` key of params.yaml
   (``none``: no profile), by ``$MMFP_PROFILE``, or by ``--set profile=NAME`` (that order of precedence,
   highest last); a plain params tree, ``"*"`` wildcards allowed;
4. ``--set key=value`` overrides.

Every layer is applied by :mod:`mmfp.config.overrides`, so keys are checked the same way everywhere. The
``configs/`` folder is looked up beside the params file: a params file elsewhere brings its own.
"""

from __future__ import annotations

import copy
import os
import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from mmfp.config import overrides as ov
from mmfp.config.sections import check_tree
from mmfp.errors import MMFPError

REPO_ROOT = Path(__file__).resolve().parent.parent.parent
TUNED_DIR = Path("configs") / "tuned"
PROFILES_DIR = Path("configs") / "profiles"
PROFILE_KEY = "profile"
PROFILE_ENV = "MMFP_PROFILE"
NO_PROFILE = "none"
_UNSET = object()
_PROFILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class Params(dict):
    """The composed params tree: a plain dict of sections (no injected keys), plus

    * ``root``: the folder of the params file (relative paths in params resolve against it);
    * ``layers``: the files applied, lowest first (params.yaml, tuned files, the profile).
    """

    root: Path
    layers: tuple[Path, ...]

    def __init__(self, tree: Mapping[str, Any] | None = None, root: str | Path = ".",
                 layers: Iterable[Path] = ()) -> None:
        super().__init__(tree or {})
        self.root = Path(root)
        self.layers = tuple(Path(p) for p in layers)

    def overlay(self, items: Mapping[str, Any] | Iterable[str] | None, source: str) -> "Params":
        """A copy with one more layer on top (a study budget, trial values, ``--set`` strings)."""
        out = copy.deepcopy(self)
        ov.apply(out, items, source)
        return out

    def to_dict(self) -> dict[str, Any]:
        """A deep copy as a plain dict (for YAML dumps)."""
        return copy.deepcopy(dict(self))

    def __repr__(self) -> str:
        return f"Params(root={str(self.root)!r}, layers={[str(p) for p in self.layers]!r}, {dict.__repr__(self)})"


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


def load_params(path: str | Path | None = None, overrides: Iterable[str] | None = None) -> Params:
    """The composed params: ``path`` (default :func:`default_params_path`) <- tuned layers <- profile <-
    ``overrides`` (``key.sub=value`` strings, values read as YAML)."""
    p = Path(path) if path is not None else default_params_path()
    if not p.exists():
        raise MMFPError(f"params file not found: {p}; pass --params or run from the repository root")
    root = p.resolve().parent
    tree = read_mapping(p, p.name)
    check_tree(tree, p.name)
    sets = [ov.parse_assignment(item, "--set") for item in overrides or []]
    profile_sets = [a for a in sets if a.key == (PROFILE_KEY,)]
    sets = [a for a in sets if a.key != (PROFILE_KEY,)]
    layers = [p.resolve()]
    for f in tuned_files(root):
        _apply_layer(tree, tuned_overrides(f, root), display(f, root))
        layers.append(f)
    name = profile_name(tree, profile_sets[-1].value if profile_sets else _UNSET)
    if name != NO_PROFILE:
        f = profile_file(root, name, source=f"{p.name} profile" if not profile_sets else "--set profile")
        _apply_layer(tree, read_mapping(f, display(f, root)), display(f, root))
        layers.append(f)
    if PROFILE_KEY in tree or name != NO_PROFILE:
        tree[PROFILE_KEY] = name
    ov.apply(tree, sets, "--set")
    check_tree(tree, "the composed params")
    return Params(tree, root=root, layers=layers)


def tuned_files(root: Path) -> list[Path]:
    """The applied studies' files, in the order they are applied."""
    folder = root / TUNED_DIR
    return sorted(folder.glob("*.yaml")) if folder.is_dir() else []


def tuned_overrides(path: Path, root: Path) -> dict[str, Any]:
    """The ``overrides`` of a best-trial record (``studies/best/NAME.yaml`` copied by ``--apply``), less the keys its
    optional ``not_applied:`` mapping lists (key -> the reason, kept in the record so the trial stays on file)."""
    name = display(path, root)
    record = read_mapping(path, name)
    values = record.get("overrides")
    if not isinstance(values, dict):
        raise MMFPError(f"{name}: a tuned file is a study's best-trial record with an `overrides:` mapping of "
                        f"dotted params keys (as `mmfp study best NAME` writes); it has none")
    skipped = record.get("not_applied") or {}
    if not isinstance(skipped, dict) or not all(isinstance(v, str) and v.strip() for v in skipped.values()):
        raise MMFPError(f"{name}: `not_applied:` must map override keys to the reason each is not applied "
                        "(e.g. `not_applied: {methods.mmfp.waving.velocity_hidden: \"...\"}`)")
    unknown = sorted(set(skipped) - set(values))
    if unknown:
        raise MMFPError(f"{name}: `not_applied:` lists {', '.join(unknown)}, which `overrides:` does not have; "
                        "name keys of `overrides:` only")
    return {key: value for key, value in values.items() if key not in skipped}


def profile_name(tree: Mapping[str, Any], from_set: Any = _UNSET) -> str:
    """``--set profile=`` if given, else ``$MMFP_PROFILE``, else params' ``profile`` key; ``none`` if unset."""
    env = os.environ.get(PROFILE_ENV)
    raw = from_set if from_set is not _UNSET else env if env else tree.get(PROFILE_KEY, NO_PROFILE)
    name = NO_PROFILE if raw in (None, "", False) else str(raw)
    return NO_PROFILE if name.lower() == NO_PROFILE else name


def profile_names(root: Path) -> list[str]:
    folder = root / PROFILES_DIR
    return sorted(f.stem for f in folder.glob("*.yaml")) if folder.is_dir() else []


def profile_file(root: Path, name: str, source: str = "profile") -> Path:
    """``configs/profiles/<name>.yaml`` beside the params file, or a one-line error listing the profiles."""
    f = root / PROFILES_DIR / f"{name}.yaml"
    if not _PROFILE_NAME.match(name) or not f.is_file():
        known = ", ".join(profile_names(root)) or "none found"
        raise MMFPError(f"unknown profile {name!r} ({source}): no {PROFILES_DIR / (name + '.yaml')} beside the "
                        f"params file; profiles: {known}, or none")
    return f


def read_mapping(path: Path, name: str) -> dict[str, Any]:
    """A YAML file that must hold a mapping (an empty file is ``{}``); one-line errors."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or ov._first_line(exc)
        raise MMFPError(f"{name}: not valid YAML{where}: {problem}; fix the file or restore it from git") from None
    except UnicodeDecodeError as exc:
        raise MMFPError(f"{name}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
                        f"a params file is YAML text: fix the file or restore it from git") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:  # !!float abc, too deep a nesting
        raise MMFPError(f"{name}: not valid YAML ({type(exc).__name__}: {ov._first_line(exc)[:120]}); "
                        f"fix the file or restore it from git") from None
    except OSError as exc:
        raise MMFPError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise MMFPError(f"{name}: expected a mapping of params sections, got a {type(data).__name__}; "
                        f"a params file is a YAML mapping such as `tasks: {{...}}`")
    if not ov.acyclic(data):
        raise MMFPError(f"{name}: a value refers to itself (a YAML alias inside its own anchor); write it out")
    return data


def display(path: Path, root: Path) -> str:
    """``path`` relative to the params folder when it is inside it (for messages)."""
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)


def _apply_layer(tree: dict[str, Any], layer: Mapping[str, Any], name: str) -> None:
    assignments = ov.flatten(layer, name)
    if any(a.key[0] == PROFILE_KEY for a in assignments):
        raise MMFPError(f"{name}: a layer cannot choose the profile; set `profile` in params.yaml, "
                        f"${PROFILE_ENV} or --set profile=NAME")
    ov.apply(tree, assignments, name)


def profile_flags(params: Params, name: str) -> list[str]:
    """``key=value`` flags for ``dvc exp run -S``: ``profile=NAME``, plus the profile's top-level values
    (``seeds``): dvc.yaml's templating (``vars: [params.yaml]``) reads params.yaml itself, not the layers."""
    f = profile_file(params.root, name)
    flags = [f"{PROFILE_KEY}={name}"]
    for key, value in read_mapping(f, display(f, params.root)).items():
        if not isinstance(value, dict):
            text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
            flags.append(f"{key}={text.removesuffix('...').strip()}")
    return flags
