"""The one interface every method implements, and the registry of methods by name.

A method is a :class:`MotionMethod` (a LightningModule) built from a typed config dataclass and a
:class:`TaskSpec`. Training: ``compute_loss(batch) -> (loss, logs)``; the base class turns it into
training/validation steps. Generation: ``sample(texts, n, generator) -> (len(texts), n, T, *Q)``.
Text vectors come from a frozen Sentence-BERT encoder attached with :meth:`attach_text_encoder`;
each distinct text is encoded once per call.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, ClassVar, Sequence

import lightning as L
import torch

from mmfp.errors import MMFPError


@dataclass(frozen=True)
class TaskSpec:
    """What a method needs to know about a task: horizon, configuration space, text vector size."""

    name: str
    space: str  # "R2" | "SE3" | "R7"
    T: int
    q_shape: tuple[int, ...]
    text_dim: int

    @classmethod
    def from_task(cls, data, text_dim: int) -> "TaskSpec":
        return cls(data.name, data.space, data.horizon, tuple(data.trajectories.shape[2:]), int(text_dim))


@dataclass
class MethodConfig:
    """Base of every method config: training budget and optimiser. Subclasses add their knobs."""

    steps: int = 3000
    lr: float = 1e-3
    weight_decay: float = 0.0
    steps_per_epoch: int = 100

    def __post_init__(self) -> None:
        if self.steps <= 0 or self.steps_per_epoch <= 0:
            raise MMFPError(f"{type(self).__name__}: steps and steps_per_epoch must be positive")
        if not self.lr > 0:
            raise MMFPError(f"{type(self).__name__}: lr must be > 0, got {self.lr}")

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> "MethodConfig":
        """Build from a params section; unknown keys are an error naming them."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise MMFPError(f"{cls.__name__}: unknown params keys {unknown}; valid keys: {sorted(names)}")
        import typing

        hints = typing.get_type_hints(cls)
        kwargs = {}
        for f in fields(cls):
            if f.name in raw:
                kwargs[f.name] = _coerce(cls.__name__, f.name, raw[f.name], hints.get(f.name))
        return cls(**kwargs)


def _coerce(owner: str, key: str, value: Any, hint: Any) -> Any:
    """Convert a params value to the field's type (YAML reads 1e-4 as a string), or fail naming the key."""
    try:
        if hint is float:
            return float(value)
        if hint is int and not isinstance(value, bool):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        if hint is bool:
            if isinstance(value, bool):
                return value
            raise ValueError
        if hint is str:
            return str(value)
        if isinstance(value, list):
            return tuple(value)
        return value
    except (TypeError, ValueError):
        raise MMFPError(f"{owner}.{key}: {value!r} is not a valid {getattr(hint, '__name__', hint)}") from None


class LossModule(L.LightningModule):
    """A LightningModule defined by ``compute_loss``; also the base of the motion manifold (stage 1)."""

    name: ClassVar[str] = ""
    config_cls: ClassVar[type[MethodConfig]] = MethodConfig

    def __init__(self, config: MethodConfig, spec: TaskSpec) -> None:
        super().__init__()
        self.config = config
        self.spec = spec
        self.meta: dict[str, Any] = {}  # provenance saved with the checkpoint (run id, seed, task)

    def setup_data(self, data: dict[str, Any]) -> None:
        """Called once before training with the full training tensors (fit normalisation here)."""

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raise NotImplementedError

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        loss, logs = self.compute_loss(batch)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{self.name}: non-finite training loss at step {self.global_step}")
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=False, batch_size=1)
        for k, v in logs.items():
            self.log(f"train/{k}", v, on_step=True, on_epoch=False, batch_size=1)
        return loss

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        gen = torch.Generator().manual_seed(1234)
        loss, logs = self.compute_loss({**batch, "generator": gen})
        self.log("val/loss", loss, prog_bar=True, batch_size=1)
        for k, v in logs.items():
            self.log(f"val/{k}", v, batch_size=1)

    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=self.config.lr, weight_decay=self.config.weight_decay, fused=True)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=self.config.steps, eta_min=self.config.lr * 0.05)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ---- checkpoints -------------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        return {
            "method": self.name,
            "config": asdict(self.config),
            "spec": asdict(self.spec),
            "state_dict": self.state_dict(),
            "extra": self.extra_state(),
            "meta": dict(self.meta),
        }

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, extra: dict[str, Any]) -> None:
        pass

    @classmethod
    def from_checkpoint_parts(cls, config: MethodConfig, spec: TaskSpec, blob: dict[str, Any]) -> "LossModule":
        return cls(config, spec)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(self.checkpoint(), tmp)
        tmp.replace(path)
        return path


class MotionMethod(LossModule):
    """Base class of MMFP and every baseline: a text-conditioned trajectory generator."""

    tasks: ClassVar[tuple[str, ...]] = ("toy2d", "pouring", "waving")
    needs_manifold: ClassVar[bool] = False  # two-stage methods reuse a trained motion manifold
    params_section: ClassVar[str | None] = None  # methods.<section> in params.yaml; default: name

    def __init__(self, config: MethodConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self._text_encoder = None

    def attach_text_encoder(self, encoder) -> "MotionMethod":
        self._text_encoder = encoder
        return self

    def text_vectors(self, texts: Sequence[str]) -> torch.Tensor:
        """Sentence-BERT vectors (len(texts), text_dim); each distinct text encoded once."""
        if self._text_encoder is None:
            raise MMFPError("no text encoder attached: call attach_text_encoder(TextEncoder(...)) first")
        return self._text_encoder.encode(list(texts)).to(self.device)

    def sample(self, texts: Sequence[str], n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(len(texts), n, T, *Q) trajectories in data units, without gradients."""
        raise NotImplementedError

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError(f"{self.name} has no encoder")

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError(f"{self.name} has no decoder")


_REGISTRY: dict[str, type[MotionMethod]] = {}
_MODULES: dict[str, type[LossModule]] = {}  # stage modules (e.g. the motion manifold), not methods


def register_module(cls: type[LossModule]) -> type[LossModule]:
    """Make a non-method stage module loadable from checkpoints by ``cls.name``."""
    _MODULES[cls.name] = cls
    return cls


def register(cls: type[MotionMethod]) -> type[MotionMethod]:
    """Class decorator: make a method available by ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    _REGISTRY[cls.name] = cls
    return cls


def _import_all() -> None:
    import mmfp.methods.mmfp  # noqa: F401  (mmfp, mmfp_noreg)

    try:
        import baselines  # noqa: F401
        from baselines import load_all

        load_all()
    except ImportError:
        pass


def method_names() -> list[str]:
    _import_all()
    return sorted(_REGISTRY)


def get_method(name: str) -> type[MotionMethod]:
    _import_all()
    if name not in _REGISTRY:
        raise MMFPError(f"unknown method {name!r}; choose one of: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def _config_from_dict(cls: type[MethodConfig], raw: dict[str, Any]) -> MethodConfig:
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            v = raw[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
    return cls(**kwargs)


def load_checkpoint(path: str | Path) -> LossModule:
    """Rebuild a method from a file written by :meth:`MotionMethod.save`."""
    path = Path(path)
    if not path.exists():
        raise MMFPError(f"checkpoint not found: {path}")
    _import_all()
    blob = torch.load(path, map_location="cpu", weights_only=False)
    cls = _MODULES.get(blob["method"]) or get_method(blob["method"])
    spec_raw = dict(blob["spec"])
    spec_raw["q_shape"] = tuple(spec_raw["q_shape"])
    spec = TaskSpec(**spec_raw)
    model = cls.from_checkpoint_parts(_config_from_dict(cls.config_cls, blob["config"]), spec, blob)
    model.load_state_dict(blob["state_dict"])
    model.load_extra_state(blob.get("extra", {}))
    model.meta = dict(blob.get("meta", {}))
    model.eval()
    return model
