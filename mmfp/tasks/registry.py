"""The three tasks behind one loader: ``load(name, params=None) -> TaskData``."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from mmfp.config import load_params, resolve_path, section
from mmfp.errors import DataValidationError, MMFPError
from mmfp.tasks.base import TaskData, TextSpec, check_texts, check_trajectories

TASKS = ("toy2d", "pouring", "waving")
TEXT_DIR = Path(__file__).parent / "textdata"


def task_names() -> tuple[str, ...]:
    return TASKS


def check_task_name(name: str) -> str:
    if name not in TASKS:
        raise MMFPError(f"unknown task {name!r}; choose one of: {', '.join(TASKS)}")
    return name


def load_text_sets(name: str) -> tuple[list[TextSpec], dict[str, list[str]], dict[str, list[str]]]:
    """Read the hand-written texts of a task: training texts, training and held-out paraphrases."""
    path = TEXT_DIR / f"{name}.json"
    with open(path) as fh:
        raw = json.load(fh)
    specs, para_train, para_held = [], {}, {}
    for entry in raw["texts"]:
        spec = TextSpec(text=entry["text"], attributes=dict(entry["attributes"]))
        specs.append(spec)
        para_train[spec.text] = list(entry["paraphrases_train"])
        para_held[spec.text] = list(entry["paraphrases_heldout"])
    return specs, para_train, para_held


def load(name: str, params: dict[str, Any] | None = None) -> TaskData:
    """Build or read a task's demonstrations and texts, validated."""
    check_task_name(name)
    params = params if params is not None else load_params()
    cfg = section(params, "tasks", name)
    specs, para_train, para_held = load_text_sets(name)
    meta: dict[str, Any] = {}
    if name == "toy2d":
        from mmfp.tasks.toy2d import PASSAGES, generate_toy2d

        x, attributes, geometry = generate_toy2d(cfg)
        values = {"passage": list(PASSAGES)}
        space, q_shape = "R2", (2,)
        meta["geometry"] = geometry
    elif name == "waving":
        from mmfp.tasks.waving import DIRECTIONS, STYLES, generate_waving

        x, attributes = generate_waving(cfg)
        values = {"direction": list(DIRECTIONS), "style": list(STYLES)}
        space, q_shape = "R7", (7,)
    else:
        from mmfp.tasks.pouring import DIRECTIONS, STYLES, load_pouring_arrays

        # $MMFP_POURING_DIR overrides the params path (e.g. CI clones outside the project folder)
        data_dir = Path(os.environ["MMFP_POURING_DIR"]) if os.environ.get("MMFP_POURING_DIR") else resolve_path(params, cfg["data_dir"])
        x, attributes, demo_texts = load_pouring_arrays(data_dir, int(cfg["T"]), float(cfg["rotation_tolerance"]))
        values = {"style": list(STYLES), "direction": list(DIRECTIONS)}
        space, q_shape = "SE3", (4, 4)
        _check_pouring_texts(specs, attributes, demo_texts)
        meta["data_dir"] = str(data_dir)
    trajectories = torch.as_tensor(x, dtype=torch.float32)
    check_trajectories(name, trajectories, (len(attributes), int(cfg["T"]), *q_shape))
    annotations = []
    for i, a in enumerate(attributes):
        for spec in specs:
            if all(a.get(k) == v for k, v in spec.attributes.items()):
                annotations.append((i, spec.text, spec.level))
    data = TaskData(
        name=name,
        trajectories=trajectories,
        annotations=annotations,
        attributes=attributes,
        attribute_values=values,
        texts=specs,
        paraphrases_train=para_train,
        paraphrases_heldout=para_held,
        space=space,
        meta=meta,
    )
    check_texts(data)
    return data


def _check_pouring_texts(specs: list[TextSpec], attributes: list[dict], demo_texts: list[list[str]]) -> None:
    """The recorded annotations of each demo must be exactly the repo's texts that match it."""
    known = {s.text: s for s in specs}
    for i, (a, texts) in enumerate(zip(attributes, demo_texts)):
        for t in texts:
            if t not in known:
                raise DataValidationError(f"pouring: demo {i} text {t!r} is not in mmfp/tasks/textdata/pouring.json")
            named = known[t].attributes
            if any(a.get(k) != v for k, v in named.items()):
                raise DataValidationError(f"pouring: demo {i} ({a}) is annotated with {t!r}, which names {named}")
        expected = {s.text for s in specs if all(a.get(k) == v for k, v in s.attributes.items())}
        if expected != set(texts):
            raise DataValidationError(f"pouring: demo {i}: recorded texts differ from the texts matching {a}")
