"""Loading checkpoints written by :meth:`mmfp.methods.base.LossModule.save`.

Checkpoints are untrusted input: they are read with ``torch.load(weights_only=True)`` (tensors and plain
containers only, no pickled code), and anything else is refused with a one-line error.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from mmfp.errors import MMFPError
from mmfp.methods.base import LossModule, MethodConfig, TaskSpec
from mmfp.methods.registry import get_module_class


def _config_from_dict(cls: type[MethodConfig], raw: dict[str, Any]) -> MethodConfig:
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            v = raw[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
    return cls(**kwargs)


def read_blob(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict, read safely (weights only)."""
    path = Path(path)
    if not path.is_file():
        raise MMFPError(f"checkpoint not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise MMFPError(f"{path} is not a readable MMFP checkpoint (weights-only load refused it: {first})") from None
    if not isinstance(blob, dict) or not {"method", "config", "spec", "state_dict"} <= set(blob):
        raise MMFPError(f"{path} is not an MMFP checkpoint (expected keys method, config, spec, state_dict)")
    return blob


def load_checkpoint(path: str | Path) -> LossModule:
    """Rebuild a method (or stage module) from its checkpoint file, in eval mode."""
    blob = read_blob(path)
    cls = get_module_class(str(blob["method"]))
    spec_raw = dict(blob["spec"])
    spec_raw["q_shape"] = tuple(spec_raw["q_shape"])
    spec = TaskSpec(**spec_raw)
    model = cls.from_checkpoint_parts(_config_from_dict(cls.config_cls, blob["config"]), spec, blob)
    model.load_state_dict(blob["state_dict"])
    model.load_extra_state(blob.get("extra", {}))
    model.meta = dict(blob.get("meta", {}))
    model.eval()
    return model
