"""Writing a task's data set to a folder (a DVC output): arrays, texts and a picture."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from mmfp.tasks.base import TaskData


def write_task_folder(data: TaskData, out_dir: Path) -> Path:
    """Write ``demos.npz`` (trajectories), ``texts.json`` (annotations, attributes, paraphrases) and
    ``demos.png`` into ``out_dir``, atomically (a temporary folder renamed at the end)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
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
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
