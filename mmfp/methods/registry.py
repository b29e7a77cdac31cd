"""The explicit registry of methods: name -> ``module:Class``, imported on first use.

Adding a method is one line here (see the README's "Adding a method"). Nothing is discovered by scanning,
and a method module that fails to import raises its own error instead of silently vanishing.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from mmfp.errors import MMFPError

if TYPE_CHECKING:  # pragma: no cover
    from mmfp.methods.base import LossModule, MotionMethod

# text-conditioned trajectory generators: the rows of the result tables
METHODS: dict[str, str] = {
    "mmfp": "mmfp.methods.mmfp:MMFP",
    "mmfp_noreg": "mmfp.methods.mmfp:MMFPNoReg",
    "ddpm": "baselines.ddpm:DDPM",
    "fm": "baselines.fm:FlowMatching",
    "rfm": "baselines.rfm:RiemannianFlowMatching",
    "tcvae": "baselines.tcvae:TCVAE",
    "mmp": "baselines.mmp:MMP",
    "mmp_diffusion_ve": "baselines.latent_diffusion:LatentDiffusionVE",
    "mmp_diffusion_vp1": "baselines.latent_diffusion:LatentDiffusionVP1",
    "mmp_diffusion_vp2": "baselines.latent_diffusion:LatentDiffusionVP2",
}

# trained stages that are not methods themselves (loadable from checkpoints)
STAGE_MODULES: dict[str, str] = {
    "manifold": "mmfp.methods.manifold:MotionManifold",
}


def _import(target: str) -> type:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def method_names() -> list[str]:
    return sorted(METHODS)


def method_module(name: str) -> str:
    """The module that defines method ``name`` (for code-dependency tracking)."""
    return (METHODS.get(name) or STAGE_MODULES[name]).partition(":")[0]


def get_method(name: str) -> type["MotionMethod"]:
    if name not in METHODS:
        raise MMFPError(f"unknown method {name!r}; choose one of: {', '.join(sorted(METHODS))}")
    cls = _import(METHODS[name])
    if cls.name != name:
        raise MMFPError(f"registry entry {name!r} points at {METHODS[name]}, whose name is {cls.name!r}")
    return cls


def get_module_class(name: str) -> type["LossModule"]:
    """The class of a checkpoint's ``method`` field: a method or a stage module such as the manifold."""
    if name in STAGE_MODULES:
        return _import(STAGE_MODULES[name])
    return get_method(name)
