"""Baselines of the MMFP paper, each one file behind the one interface (see mmfp.interface).

``load_all()`` imports every module of this package so that their ``@register`` decorators run.
"""

from __future__ import annotations

import importlib
import pkgutil


def load_all() -> None:
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")
