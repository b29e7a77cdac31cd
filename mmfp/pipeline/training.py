"""Lightning plumbing: fit a LossModule on in-memory tensors for a fixed number of steps, optionally resumable.

Resumable training (:class:`Resume`): every ``every`` steps a checkpoint of the whole training state (Lightning's
own: weights, optimiser, scheduler, loop counters; plus the RNG states of torch, numpy and ``random``) is written
atomically to ``path``; a later :func:`fit` with the same ``path`` continues from it, so that the final weights are
bitwise those of an uninterrupted run with the same seed. The file is loaded with ``torch.load(weights_only=True)``
(plain tensors and containers; no pickled code runs) and removed when the training finishes.

Where the RNG states are taken matters: the training step draws its randomness from the global torch generator,
and so does a DataLoader each time it creates an iterator (once per epoch, and per validation). The checkpoint is
therefore dumped at the end of step ``k`` (Lightning's usual mid-epoch checkpoint, whose loop state Lightning knows
how to resume) but written, with the RNG states of that moment, at the start of step ``k + 1``, and the resumed
run puts those states back at the start of its first step: whatever Lightning draws while it restarts (new
iterators, a validation pass it replays or skips) is overwritten, and every later draw happens at the same step as
in the uninterrupted run.
"""

from __future__ import annotations

import logging
import os
import random
import signal
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mmfp.methods.base import LossModule

log = logging.getLogger(__name__)

RESUME_FORMAT = 1  # bumped when the resume file's layout changes (older files are ignored)


class RepeatedBatch(Dataset):
    """Yields the same dict of full training tensors ``length`` times (the module samples from it)."""

    def __init__(self, data: dict[str, Any], length: int) -> None:
        self.data = data
        self.length = length

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, idx: int) -> dict[str, Any]:
        return self.data


@dataclass(frozen=True)
class Resume:
    """Where a training keeps its periodic checkpoint (``path``), every ``every`` optimiser steps (0: never)."""

    path: Path
    every: int
    meta: dict[str, str] | None = None  # saved in the file (e.g. the MLflow run that wrote it)

    @property
    def enabled(self) -> bool:
        return self.every > 0


def rng_state() -> dict[str, Any]:
    """The torch CPU, numpy and ``random`` generator states as tensors and plain lists (weights_only-loadable)."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"key": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)), "name": str(np_state[0]),
                  "pos": int(np_state[2]), "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python": {"version": int(py_state[0]), "state": list(py_state[1]), "gauss_next": py_state[2]},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["name"], n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))


class ResumeCheckpoint(L.Callback):
    """Writes the resume file every ``every`` steps; in a resumed run, restores the RNG states at its first step."""

    def __init__(self, path: Path, every: int, restore_rng: dict[str, Any] | None = None,
                 meta: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.every = int(every)
        self.meta = {str(k): str(v) for k, v in (meta or {}).items()}
        self._pending: dict[str, Any] | None = None
        self._restore_rng = restore_rng

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self.every > 0 and step > 0 and step % self.every == 0 and step < trainer.max_steps:
            # the state after step k; written with the RNG states at the start of step k + 1 (see module doc)
            self._pending = trainer._checkpoint_connector.dump_checkpoint(weights_only=False)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._restore_rng is not None:
            set_rng_state(self._restore_rng)
            self._restore_rng = None
        if self._pending is not None:
            blob, self._pending = self._pending, None
            blob["mmfp"] = {"format": RESUME_FORMAT, "rng": rng_state(), "global_step": int(trainer.global_step),
                           "meta": self.meta}
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(self.path.name + f".{os.getpid()}.tmp")
            torch.save(blob, tmp)
            tmp.replace(self.path)


def read_resume(path: Path) -> dict[str, Any] | None:
    """The resume file's contents (``torch.load(weights_only=True)``), or ``None`` when absent or unreadable."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: start over rather than fail
        log.warning("ignoring unreadable resume file %s (%s)", path, exc)
        return None
    if not isinstance(blob, dict) or blob.get("mmfp", {}).get("format") != RESUME_FORMAT:
        return None
    return blob


def resume_info(path: Path) -> tuple[int, dict[str, str]] | None:
    """(the global step a resume file continues from, its meta), or ``None``: no usable file."""
    blob = read_resume(path)
    if blob is None:
        return None
    return int(blob["mmfp"]["global_step"]), dict(blob["mmfp"].get("meta") or {})


def fit(module: LossModule, data: dict[str, Any], seed: int, logger: Any = None, progress: bool = True,
        callbacks: list | None = None, val_every_epochs: int = 5, resume: Resume | None = None) -> LossModule:
    """Seed everything, set normalisation from ``data``, train ``config.steps`` steps on the CPU.

    With ``resume`` enabled, continue from its file when there is one (``module.resumed_from_step`` says from which
    step; ``None`` for a fresh start), write it every ``resume.every`` steps, and delete it once training ends.
    A SIGTERM that Lightning turned into its ``SIGTERMException`` (a bare ``SystemExit``) is raised as
    :class:`mmfp.pipeline.tracking.Terminated` instead, so that the command does not exit 0."""
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    from mmfp.pipeline.tracking import Terminated

    L.seed_everything(seed, workers=False, verbose=False)
    module.setup_data(data)
    cfg = module.config
    steps_per_epoch = min(cfg.steps_per_epoch, cfg.steps)
    callbacks = list(callbacks or [])
    ckpt_path = None
    module.resumed_from_step = None
    if resume is not None and resume.enabled:
        blob = read_resume(resume.path)
        restore = None
        if blob is not None:
            ckpt_path = str(resume.path)
            restore = blob["mmfp"]["rng"]
            module.resumed_from_step = int(blob["mmfp"]["global_step"])
            del blob
        callbacks.append(ResumeCheckpoint(resume.path, resume.every, restore_rng=restore, meta=resume.meta))
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*does not have many workers.*")
        warnings.filterwarnings("ignore", message=".*treespec.*")
        warnings.filterwarnings("ignore", message=".*module\\(s\\) in eval mode.*")
        warnings.filterwarnings("ignore", message=".*GPU available but not used.*")
        warnings.filterwarnings("ignore", message=".*LightningModule.*has parameters that were not.*")
        warnings.filterwarnings("ignore", message=".*resuming from a checkpoint that ended before the epoch ended.*")
        trainer = L.Trainer(
            max_steps=cfg.steps,
            accelerator="cpu",
            devices=1,
            logger=logger if logger is not None else False,
            enable_checkpointing=False,
            enable_progress_bar=progress,
            enable_model_summary=False,
            num_sanity_val_steps=0,
            check_val_every_n_epoch=val_every_epochs,
            log_every_n_steps=min(50, steps_per_epoch),
            deterministic=True,
            callbacks=callbacks,
        )
        try:
            trainer.fit(
                module,
                train_dataloaders=DataLoader(RepeatedBatch(data, steps_per_epoch), batch_size=None, num_workers=0),
                val_dataloaders=DataLoader(RepeatedBatch(data, 1), batch_size=None, num_workers=0),
                ckpt_path=ckpt_path,
                weights_only=True if ckpt_path else None,
            )
        except SIGTERMException:
            raise Terminated(signal.SIGTERM) from None
        except SystemExit as exc:
            # Lightning answers a KeyboardInterrupt with sys.exit(1); keep it an interruption
            if isinstance(exc.__context__, KeyboardInterrupt):
                raise Terminated(signal.SIGINT) from None
            raise
    if resume is not None and resume.enabled:
        resume.path.unlink(missing_ok=True)
    module.eval()
    module.after_fit(data)
    return module
