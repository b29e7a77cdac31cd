"""Which source files a pipeline stage runs: the import closure of its entry modules, and its fingerprint.

The closure is read from the source (``ast``), not from ``sys.modules``: every ``import`` and ``from ... import``
anywhere in a module (inside functions too, where this project imports lazily), restricted to the project's
packages (``mmfp``, ``baselines``, ``studies``). A package resolves to its ``__init__.py``; ``from pkg import
name`` adds ``pkg/name.py`` when ``name`` is a submodule, else ``pkg/__init__.py``. Modules are looked up under
a source ``root`` (default: the repository), so a copy of the repository can be fingerprinted without
importing it. Imports made by string (``importlib.import_module``, e.g. the method registry) are not seen:
callers add those modules as entries themselves.
"""

from __future__ import annotations

import ast
import hashlib
from functools import lru_cache
from pathlib import Path
from typing import Iterable

from mmfp.config import REPO_ROOT

PACKAGES: tuple[str, ...] = ("mmfp", "baselines", "studies")


def module_file(module: str, root: Path = REPO_ROOT) -> Path | None:
    """The source file of a project module under ``root`` (``a.b`` -> ``a/b.py`` or ``a/b/__init__.py``);
    ``None`` for modules outside :data:`PACKAGES` or not found."""
    if module.split(".")[0] not in PACKAGES:
        return None
    base = Path(root, *module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(module: str | None, level: int, current: str, is_package: bool) -> str:
    """The absolute name of a (possibly relative) ``from`` import inside module ``current``."""
    if level == 0:
        return module or ""
    base = current.split(".") if is_package else current.split(".")[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([module] if module else []))


@lru_cache(maxsize=4096)
def _imports_cached(path: str, mtime_ns: int, size: int, root: str) -> tuple[tuple[str, bool], ...]:
    file = Path(path)
    tree = ast.parse(file.read_bytes(), filename=path)
    current = _module_name(file, Path(root))
    is_package = file.name == "__init__.py"
    found: dict[str, bool] = {}

    def add(target: str, follow: bool) -> None:
        parts = target.split(".")
        for i in range(1, len(parts)):  # the packages above the target run too: included, not followed
            found.setdefault(".".join(parts[:i]), False)
        found[target] = found.get(target, False) or follow

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, True)
        elif isinstance(node, ast.ImportFrom):
            target = _absolute(node.module, node.level, current, is_package)
            if not target:
                continue
            add(target, True)
            for alias in node.names:
                if alias.name != "*":
                    add(f"{target}.{alias.name}", True)  # kept only where it is a module
    return tuple(found.items())


def imported_modules(path: Path, root: Path = REPO_ROOT) -> list[tuple[str, bool]]:
    """``(module name, followed)`` for every module a source file imports (any depth, any place in the file),
    unfiltered: ``from a.b import c`` yields ``a.b`` and ``a.b.c`` (followed; the caller keeps the names that
    are modules) and ``a`` (not followed: a package above the target is included as a file only, so that a
    command module's closure does not take in every sibling its package's ``__init__`` imports)."""
    stat = path.stat()
    return list(_imports_cached(str(path), stat.st_mtime_ns, stat.st_size, str(root)))


def closure(entries: Iterable[str], root: Path = REPO_ROOT) -> list[Path]:
    """Source files of ``entries`` and of every project module they import, transitively; sorted.

    Packages above an entry or an imported module (``mmfp/cli/__init__.py`` for ``mmfp.cli.train``) are included
    as files but not followed; a package imported itself (``from mmfp import tasks``, ``from mmfp.tasks import
    load``) is followed. Unknown entry modules are skipped (a task or method that does not exist fails
    elsewhere, by name)."""
    root = Path(root)
    entries = list(entries)
    followed: set[Path] = set()
    shallow = {f for m in entries for i in range(1, len(m.split(".")))
               if (f := module_file(".".join(m.split(".")[:i]), root)) is not None}
    stack = [f for f in (module_file(m, root) for m in entries) if f is not None]
    while stack:
        file = stack.pop()
        if file in followed:
            continue
        followed.add(file)
        for name, follow in imported_modules(file, root):
            dep = module_file(name, root)
            if dep is None:
                continue
            if follow:
                stack.append(dep)
            else:
                shallow.add(dep)
    return sorted(followed | shallow)


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def fingerprint(files: Iterable[Path], root: Path = REPO_ROOT) -> dict[str, object]:
    """``{"sha256": <over every (relative path, content) pair>, "files": {relative path: sha256}}``.

    Deterministic across clones: paths are relative to ``root`` and POSIX-style, sorted."""
    root = Path(root)
    per_file = {Path(f).resolve().relative_to(root.resolve()).as_posix(): file_sha256(f) for f in files}
    total = hashlib.sha256()
    for rel in sorted(per_file):
        total.update(f"{rel}\0{per_file[rel]}\n".encode())
    return {"sha256": total.hexdigest(), "files": dict(sorted(per_file.items()))}


def code_fingerprint(entries: Iterable[str], root: Path = REPO_ROOT, extra_files: Iterable[Path] = ()) -> dict[str, object]:
    """:func:`fingerprint` of the closure of ``entries`` plus ``extra_files`` (e.g. a module read as one file)."""
    files = set(closure(entries, root)) | {Path(f) for f in extra_files if Path(f).is_file()}
    return fingerprint(sorted(files), root)
