"""The layout's rules, checked on the source: no task names outside the tasks package, no import cycles,
nothing imports the CLI, the methods do not reach up into the pipeline."""

from __future__ import annotations

import ast
from pathlib import Path

from mmfp.config import REPO_ROOT
from mmfp.tasks.registry import BUILTIN_TASKS

PACKAGES = ("mmfp", "baselines", "studies")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (REPO_ROOT / pkg).rglob("*.py"):
            rel = f.relative_to(REPO_ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(tree: ast.AST, module: str, top_level_only: bool) -> set[str]:
    """Modules of our packages imported by ``tree`` (resolved to modules that exist)."""
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found: set[str] = set()
    for node in nodes:
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULES]
            # `from pkg import submodule` needs the submodule; `from pkg import name` needs pkg/__init__
            names = subs + ([node.module] if len(subs) < len(node.names) else [])
        for name in names:
            if name.split(".")[0] in PACKAGES:
                while name and name not in MODULES:
                    name = name.rpartition(".")[0]
                if name and name != module:
                    found.add(name)
    return found


def _tree(module: str) -> ast.AST:
    return ast.parse(MODULES[module].read_text())


def test_no_task_name_is_compared_outside_the_tasks_package():
    names = set(BUILTIN_TASKS)
    offenders = []
    for module, path in MODULES.items():
        if module.startswith("mmfp.tasks") or module.startswith("studies"):
            continue
        for node in ast.walk(_tree(module)):
            if not isinstance(node, ast.Compare):
                continue
            for operand in [node.left, *node.comparators]:
                consts = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [operand]
                if any(isinstance(c, ast.Constant) and c.value in names for c in consts):
                    offenders.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno}")
    assert not offenders, f"task names compared outside mmfp/tasks: {offenders}"


def test_module_level_imports_have_no_cycle():
    graph = {m: _imports(_tree(m), m, top_level_only=True) for m in MODULES}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_nothing_imports_the_cli_and_layers_point_down():
    """Lower layers never import higher ones, not even lazily inside functions."""
    forbidden = {
        "mmfp.core": ("mmfp.methods", "mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli", "mmfp.evaluation", "baselines"),
        "mmfp.config": ("mmfp.methods", "mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli", "mmfp.evaluation", "baselines"),
        "mmfp.methods": ("mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli", "mmfp.evaluation"),
        "baselines": ("mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli", "mmfp.evaluation"),
        "mmfp.text": ("mmfp.methods", "mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli", "baselines"),
        "mmfp.evaluation": ("mmfp.pipeline", "mmfp.tuning", "mmfp.reporting", "mmfp.cli"),
        "mmfp.pipeline": ("mmfp.cli",),
        "mmfp.tuning": ("mmfp.cli",),
        "mmfp.reporting": ("mmfp.cli", "mmfp.tuning"),
        "mmfp.tasks": ("mmfp.cli", "mmfp.tuning", "mmfp.pipeline", "mmfp.reporting", "mmfp.methods", "baselines"),
        "studies": ("mmfp.cli",),
    }
    bad = []
    for module in MODULES:
        layer = next((k for k in forbidden if module == k or module.startswith(k + ".")), None)
        if layer is None:
            continue
        for dep in _imports(_tree(module), module, top_level_only=False):
            if any(dep == f or dep.startswith(f + ".") for f in forbidden[layer]):
                bad.append(f"{module} -> {dep}")
    assert not bad, bad


def test_every_registered_method_and_task_module_imports():
    from mmfp.methods.registry import get_method, method_names
    from mmfp.tasks.registry import get_task

    for name in method_names():
        assert get_method(name).name == name
    for name in BUILTIN_TASKS:
        assert get_task(name).name == name
