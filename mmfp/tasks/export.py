"""Writing a task's data set to a folder (a DVC output): arrays, texts and a picture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mmfp.core.files import atomic_folder
from mmfp.tasks.base import TaskData


def write_task_folder(data: TaskData, out_dir: Path) -> Path:
    """Write ``demos.npz`` (trajectories), ``texts.json`` (annotations, attributes, paraphrases) and
    ``demos.png`` into ``out_dir``, atomically (a temporary folder renamed at the end)."""
    out_dir = Path(out_dir)
    with atomic_folder(out_dir) as tmp:
        np.savez_compressed(tmp / "demos.npz", trajectories=data.trajectories.numpy())
        meta = {
            "task": data.name,
            "space": data.space,
            "n_demos": data.n_demos,
            "T": data.horizon,
            "attributes": data.attributes,
            "texts": [{"text": s.text, "attributes": s.attributes, "level": s.level} for s in data.texts],
            "annotations": [list(a) for a in data.annotations],
            "paraphrases_train": data.paraphrases_train,
            "paraphrases_heldout": data.paraphrases_heldout,
        }
        (tmp / "texts.json").write_text(json.dumps(meta, indent=1))
        data.task.plot_demonstrations(data, tmp / "demos.png")
    return out_dir
