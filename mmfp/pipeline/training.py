"""Lightning plumbing: fit a LossModule on in-memory tensors for a fixed number of steps."""

from __future__ import annotations

import logging
import warnings
from typing import Any

import lightning as L
from torch.utils.data import DataLoader, Dataset

from mmfp.methods.base import LossModule


class RepeatedBatch(Dataset):
    """Yields the same dict of full training tensors ``length`` times (the module samples from it)."""

    def __init__(self, data: dict[str, Any], length: int) -> None:
        self.data = data
        self.length = length

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, idx: int) -> dict[str, Any]:
        return self.data


def fit(module: LossModule, data: dict[str, Any], seed: int, logger: Any = None, progress: bool = True,
        callbacks: list | None = None, val_every_epochs: int = 5) -> LossModule:
    """Seed everything, set normalisation from ``data``, train ``config.steps`` steps on the CPU."""
    L.seed_everything(seed, workers=False, verbose=False)
    module.setup_data(data)
    cfg = module.config
    steps_per_epoch = min(cfg.steps_per_epoch, cfg.steps)
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*does not have many workers.*")
        warnings.filterwarnings("ignore", message=".*treespec.*")
        warnings.filterwarnings("ignore", message=".*module\\(s\\) in eval mode.*")
        warnings.filterwarnings("ignore", message=".*GPU available but not used.*")
        warnings.filterwarnings("ignore", message=".*LightningModule.*has parameters that were not.*")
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
            callbacks=callbacks or [],
        )
        trainer.fit(
            module,
            train_dataloaders=DataLoader(RepeatedBatch(data, steps_per_epoch), batch_size=None, num_workers=0),
            val_dataloaders=DataLoader(RepeatedBatch(data, 1), batch_size=None, num_workers=0),
        )
    module.eval()
    return module
