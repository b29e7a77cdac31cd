"""Helpers shared by the built-in tasks: their hand-written text files and assembling a TaskData."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mmfp.tasks.base import Task, TaskData, TextSpec, annotate, check_trajectories

TEXT_DIR = Path(__file__).parent / "textdata"


def load_builtin_texts(name: str) -> tuple[list[TextSpec], dict[str, list[str]], dict[str, list[str]]]:
    """A built-in task's training texts and their training / held-out paraphrases
    (``mmfp/tasks/textdata/<name>.json``)."""
    with open(TEXT_DIR / f"{name}.json") as fh:
        raw = json.load(fh)
    specs, para_train, para_held = [], {}, {}
    for entry in raw["texts"]:
        spec = TextSpec(text=entry["text"], attributes=dict(entry["attributes"]))
        specs.append(spec)
        para_train[spec.text] = list(entry["paraphrases_train"])
        para_held[spec.text] = list(entry["paraphrases_heldout"])
    return specs, para_train, para_held


def builtin_phrasebook(name: str) -> Path:
    """A built-in task's phrasebook (``mmfp/tasks/textdata/<name>.phrasebook.json``)."""
    return TEXT_DIR / f"{name}.phrasebook.json"


def builtin_task_data(task: Task, x: np.ndarray, attributes: list[dict[str, str]], values: dict[str, list[str]],
                      T: int, q_shape: tuple[int, ...], meta: dict[str, Any] | None = None) -> TaskData:
    """Assemble (and shape-check) a built-in task's data from its demos x (N, T, *Q) and their attributes."""
    specs, para_train, para_held = task.text_sets()
    trajectories = torch.as_tensor(x, dtype=torch.float32)
    check_trajectories(task.name, trajectories, (len(attributes), int(T), *q_shape))
    return TaskData(name=task.name, trajectories=trajectories, annotations=annotate(attributes, specs),
                    attributes=attributes, attribute_values=values, texts=specs, paraphrases_train=para_train,
                    paraphrases_heldout=para_held, space=task.space, meta=meta or {})
