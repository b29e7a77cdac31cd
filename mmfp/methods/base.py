"""The one interface every method implements, and the registry of methods by name.

A method is a :class:`MotionMethod` (a LightningModule) built from a typed config dataclass and a
:class:`TaskSpec`. Training: ``compute_loss(batch) -> (loss, logs)``; the base class turns it into
training/validation steps. Generation: ``sample(texts, n, generator) -> (len(texts), n, T, *Q)``; ``generator``
is one ``torch.Generator`` or a :class:`mmfp.core.noise.TextStreams` (one per text), and every draw goes
through :mod:`mmfp.core.noise`.
Text vectors come from a frozen Sentence-BERT encoder attached with :meth:`attach_text_encoder`;
each distinct text is encoded once per call.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar, Sequence

import lightning as L
import torch

from mmfp.core import noise
from mmfp.config.typed import from_mapping
from mmfp.errors import MMFPError
from mmfp.methods.text_conditioning import encode_distinct


def space_kind(space: str) -> str:
    """``"SE3"`` for SE(3) trajectories, ``"euclidean"`` for every R^n space (``"R2"``, ``"R7"``...)."""
    return "SE3" if space == "SE3" else "euclidean"


@dataclass(frozen=True)
class TaskSpec:
    """What a method needs to know about a task: horizon, configuration space, text vector size."""

    name: str
    space: str  # "R<n>" (e.g. "R2", "R7") or "SE3"
    T: int
    q_shape: tuple[int, ...]
    text_dim: int

    @property
    def space_kind(self) -> str:
        """``"SE3"`` or ``"euclidean"`` (every R^n space)."""
        return space_kind(self.space)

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
    # the settings read only when sampling: `--set methods.<method>.<task>.<field>=...` on `mmfp sample` and
    # `mmfp evaluate` changes them on a trained model (mmfp.pipeline.runner.sampling_changes); every other setting
    # is the checkpoint's own
    sampling_fields: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        if self.steps <= 0 or self.steps_per_epoch <= 0:
            raise MMFPError(f"{type(self).__name__}: steps and steps_per_epoch must be positive")
        for key in ("lr", "weight_decay"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise MMFPError(f"{type(self).__name__}.{key}: {value!r} is not a finite number; give a finite value")
        if not self.lr > 0:
            raise MMFPError(f"{type(self).__name__}.lr must be > 0, got {self.lr}")
        if self.weight_decay < 0:
            raise MMFPError(f"{type(self).__name__}.weight_decay must be >= 0, got {self.weight_decay}")

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> "MethodConfig":
        """Build from a params section; unknown keys are an error naming them (see mmfp.config.typed)."""
        return from_mapping(cls, raw)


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

    def after_fit(self, data: dict[str, Any]) -> None:
        """Called once after training with the same tensors (calibrate what depends on the trained weights)."""

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raise NotImplementedError

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        loss, logs = self.compute_loss(batch)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{self.name}: non-finite training loss at step {self.global_step}")
        if self._logger_writes_this_step():
            self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=False, batch_size=1)
            for k, v in logs.items():
                self.log(f"train/{k}", v, on_step=True, on_epoch=False, batch_size=1)
        return loss

    def _logger_writes_this_step(self) -> bool:
        """Whether Lightning's logger connector writes the step's metrics (every ``log_every_n_steps`` steps).

        ``self.log`` costs 1-2 ms a call on the CPU whether or not the value is written, up to a third of a
        small net's step, so per-step values are logged only on the steps the logger writes; the logged curves
        are the same. Outside a trainer (a direct call): always."""
        trainer = self._trainer
        if trainer is None:
            return True
        try:
            return bool(trainer._logger_connector.should_update_logs)
        except AttributeError:  # another Lightning version's internals: log every step, as before
            return True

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
        """What :meth:`save` writes: tensors and plain values only, with a SHA-256 ``checksum`` of the tensors'
        bytes and the metadata (verified on load, see :mod:`mmfp.methods.checkpoint`)."""
        from mmfp.methods.checkpoint import CHECKSUM_KEY, checkpoint_digest

        blob = {
            "method": self.name,
            "config": asdict(self.config),
            "spec": asdict(self.spec),
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
            "extra": self.extra_state(),
            "meta": dict(self.meta),
        }
        blob[CHECKSUM_KEY] = checkpoint_digest(blob)
        return blob

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, extra: dict[str, Any]) -> None:
        pass

    @classmethod
    def from_checkpoint_parts(cls, config: MethodConfig, spec: TaskSpec, blob: dict[str, Any]) -> "LossModule":
        return cls(config, spec)

    def save(self, path: str | Path) -> Path:
        """The checkpoint at ``path``, atomically; the same model gives the same bytes (:func:`save_torch`)."""
        from mmfp.core.files import save_torch

        return save_torch(self.checkpoint(), path)


class MotionMethod(LossModule):
    """Base class of MMFP and every baseline: a text-conditioned trajectory generator."""

    # configuration spaces the method can model: "euclidean" (R^n) and/or "SE3"
    spaces: ClassVar[tuple[str, ...]] = ("euclidean", "SE3")
    needs_manifold: ClassVar[bool] = False  # two-stage methods reuse a trained motion manifold
    params_section: ClassVar[str | None] = None  # methods.<section> in params.yaml; default: name
    # True when every random draw of ``sample`` goes through mmfp.core.noise, so that it accepts a
    # TextStreams (one generator per text) and the evaluation can sample many texts in one call
    per_text_streams: ClassVar[bool] = False
    # the most samples one ``sample`` call should draw when many texts are sampled together (None: no limit)
    sample_batch_limit: ClassVar[int | None] = None

    def __init__(self, config: MethodConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self._text_encoder = None

    def attach_text_encoder(self, encoder) -> "MotionMethod":
        self._text_encoder = encoder
        return self

    def text_vectors(self, texts: Sequence[str], embed: torch.nn.Module | None = None) -> torch.Tensor:
        """Sentence-BERT vectors c (len(texts), text_dim), or embed(c) (len(texts), p) for a text network
        ``embed``; each distinct text is encoded (and embedded) once."""
        if self._text_encoder is None:
            raise MMFPError("no text encoder attached: call attach_text_encoder(TextEncoder(...)) first")

        def encode(distinct: list[str]) -> torch.Tensor:
            c = self._text_encoder.encode(distinct).to(self.device)
            return c if embed is None else embed(c)

        return encode_distinct(encode, texts)

    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        """(len(texts), n, T, *Q) trajectories in data units, without gradients."""
        raise NotImplementedError

    def text_ood_score(self, texts: Sequence[str]) -> torch.Tensor | None:
        """(len(texts),) how far each text lies outside the texts the model was trained on (> 1: out of
        distribution; :mod:`mmfp.methods.text_support`), or None for a method that does not measure it."""
        return None

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError(f"{self.name} has no encoder")

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError(f"{self.name} has no decoder")
