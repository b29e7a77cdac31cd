"""Load a script of ``benchmarks/`` (not a package) as a module, once per test session."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

from mmfp.config import REPO_ROOT

BENCHMARKS = REPO_ROOT / "benchmarks"


def load_script(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` as the module ``_benchmark_<name>`` (registered in ``sys.modules`` before it runs:
    dataclasses look their module up while the class is made); ``benchmarks/`` goes on ``sys.path`` for the
    scripts' own ``_common`` import."""
    key = f"_benchmark_{name}"
    if key in sys.modules:
        return sys.modules[key]
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(key, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module
