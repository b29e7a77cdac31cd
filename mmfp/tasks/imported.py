"""A user's own task, imported from two files without writing code (``mmfp task import``).

``DEMOS.npz`` holds ``trajectories``: (N, T, D) floats for R^D, or (N, T, 4, 4) homogeneous poses for SE(3).
``TEXTS.json`` is::

    {"attributes": {"<name>": ["<value>", ...], ...},
     "demos": [{"<name>": "<value>", ...}, ...],              # one per demonstration, in order
     "texts": [{"text": "...", "<name>": "<value>", ...,     # a text names the attributes it fixes
                "paraphrases_train": ["..."], "paraphrases_heldout": ["..."]}, ...]}

Importing validates everything (shapes, finite values, orthonormal rotations, attribute values, every text
matching a demo and every demo annotated, held-out paraphrases disjoint from training texts) with one-line
errors naming the demo or text, then writes ``<imported_tasks_dir>/<NAME>/{demos.npz, task.json}`` atomically.
The task is then found by name like a built-in one: ``mmfp train/sample/evaluate --task NAME``.
"""

from __future__ import annotations

import hashlib
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mmfp.core.files import atomic_folder
from mmfp.errors import DataValidationError, MMFPError
from mmfp.tasks.base import Task, TaskData, TextSpec, annotate, check_texts, check_trajectories

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
TASK_FILE, DEMOS_FILE = "task.json", "demos.npz"
ROTATION_TOLERANCE = 1e-4
RESERVED_TEXT_KEYS = ("text", "paraphrases_train", "paraphrases_heldout")


def parse_space(flag: str | None, shape: tuple[int, ...]) -> str:
    """``"SE3"`` or ``"R<D>"`` from the array shape, checked against ``--space`` (R^n, R^3, Rn, SE3, SE(3))."""
    inferred = "SE3" if len(shape) == 4 and shape[2:] == (4, 4) else (f"R{shape[2]}" if len(shape) == 3 else None)
    if inferred is None:
        raise DataValidationError(f"trajectories have shape {shape}; expected (N, T, D) for R^D or (N, T, 4, 4) for SE(3)")
    if flag is None:
        return inferred
    norm = flag.replace("^", "").replace("(", "").replace(")", "").upper()
    if norm == "SE3":
        if inferred != "SE3":
            raise DataValidationError(f"--space SE3 needs trajectories of shape (N, T, 4, 4), got {shape}")
        return "SE3"
    if norm in ("RN", f"R{shape[-1]}") and inferred.startswith("R") and len(shape) == 3:
        return inferred
    raise DataValidationError(f"--space {flag!r} does not match trajectories of shape {shape} "
                              f"(use R^n for (N, T, D) arrays or SE3 for (N, T, 4, 4))")


def read_trajectories(path: Path) -> np.ndarray:
    """The ``trajectories`` array of a .npz (no pickles), as float64."""
    if not path.is_file():
        raise MMFPError(f"demos file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "trajectories" not in z:
                raise DataValidationError(f"{path} has no 'trajectories' array (it has: {', '.join(z.files) or 'none'})")
            raw = z["trajectories"]
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise DataValidationError(f"{path} is not a readable .npz of numeric arrays ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    if raw.dtype.kind not in "fiu":
        raise DataValidationError(f"{path}: 'trajectories' has dtype {raw.dtype}; expected floats")
    return np.asarray(raw, dtype=np.float64)


def check_poses(x: np.ndarray, name: str) -> None:
    """Every pose of (N, T, 4, 4) has an orthonormal rotation with det +1 and last row [0 0 0 1]."""
    R = x[..., :3, :3]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))  # (N, T)
    det = np.linalg.det(R)
    last = np.abs(x[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
    for bad, what in ((err > ROTATION_TOLERANCE, f"rotation not orthonormal (|R^T R - I| > {ROTATION_TOLERANCE:g})"),
                      (det <= 0, "rotation has determinant <= 0, expected +1"),
                      (last > 1e-6, "last row of the pose is not [0 0 0 1]")):
        if bad.any():
            i, t = (int(v) for v in np.argwhere(bad)[0])
            raise DataValidationError(f"{name}: demo {i} step {t}: {what}")


def _string_list(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise DataValidationError(f"{where} must be a list of non-empty strings")
    return list(value)


def parse_texts(raw: Any, n_demos: int, name: str) -> tuple[dict[str, list[str]], list[dict[str, str]], list[dict[str, Any]]]:
    """Validate the texts JSON structure -> (attribute values, per-demo attributes, text entries)."""
    if not isinstance(raw, dict) or not {"attributes", "demos", "texts"} <= set(raw):
        raise DataValidationError(f"{name}: the texts file must be an object with keys attributes, demos, texts")
    attrs = raw["attributes"]
    if not isinstance(attrs, dict) or not attrs:
        raise DataValidationError(f"{name}: 'attributes' must map each attribute name to its list of values")
    values: dict[str, list[str]] = {}
    for key, vals in attrs.items():
        if key in RESERVED_TEXT_KEYS:
            raise DataValidationError(f"{name}: attribute name {key!r} is reserved; rename it")
        vals = _string_list(vals, f"{name}: attributes.{key}")
        if len(set(vals)) != len(vals) or len(vals) < 2:
            raise DataValidationError(f"{name}: attributes.{key} needs at least two distinct values")
        values[key] = vals
    demos = raw["demos"]
    if not isinstance(demos, list) or len(demos) != n_demos:
        raise DataValidationError(f"{name}: 'demos' must list one attribute object per demonstration "
                                  f"({n_demos} in the demos file, {len(demos) if isinstance(demos, list) else 'none'} given)")
    demo_attrs = []
    for i, d in enumerate(demos):
        if not isinstance(d, dict) or set(d) != set(values):
            raise DataValidationError(f"{name}: demo {i} must give exactly the attributes {sorted(values)}")
        for k, v in d.items():
            if v not in values[k]:
                raise DataValidationError(f"{name}: demo {i} has {k}={v!r}; choose one of {values[k]}")
        demo_attrs.append({k: str(d[k]) for k in values})
    texts = raw["texts"]
    if not isinstance(texts, list) or not texts:
        raise DataValidationError(f"{name}: 'texts' must be a non-empty list of objects")
    seen: set[str] = set()
    for k, t in enumerate(texts):
        if not isinstance(t, dict) or not isinstance(t.get("text"), str) or not t["text"].strip():
            raise DataValidationError(f"{name}: texts[{k}] needs a non-empty string 'text'")
        if t["text"] in seen:
            raise DataValidationError(f"{name}: text {t['text']!r} appears twice")
        seen.add(t["text"])
        for key in ("paraphrases_train", "paraphrases_heldout"):
            _string_list(t.get(key), f"{name}: text {t['text']!r}: {key}")
        for key, v in t.items():
            if key in RESERVED_TEXT_KEYS:
                continue
            if key not in values:
                raise DataValidationError(f"{name}: text {t['text']!r} names unknown attribute {key!r}; "
                                          f"the attributes are {sorted(values)}")
            if v not in values[key]:
                raise DataValidationError(f"{name}: text {t['text']!r} has {key}={v!r}; choose one of {values[key]}")
    return values, demo_attrs, texts


def build_task_data(name: str, space: str, x: np.ndarray, values, demo_attrs, texts) -> TaskData:
    """TaskData from validated parts (shape and finiteness checked here; text rules by Task.load)."""
    import torch

    specs = [TextSpec(t["text"], {k: v for k, v in t.items() if k not in RESERVED_TEXT_KEYS}) for t in texts]
    trajectories = torch.as_tensor(x, dtype=torch.float32)
    check_trajectories(name, trajectories, tuple(x.shape))
    return TaskData(name=name, trajectories=trajectories, annotations=annotate(demo_attrs, specs),
                    attributes=demo_attrs, attribute_values=values, texts=specs,
                    paraphrases_train={t["text"]: list(t["paraphrases_train"]) for t in texts},
                    paraphrases_heldout={t["text"]: list(t["paraphrases_heldout"]) for t in texts}, space=space)


class ImportedTask(Task):
    """A task read from ``<imported_tasks_dir>/<name>/`` (written by :func:`import_task`)."""

    min_paraphrases = (1, 1)

    def __init__(self, params: Any, name: str, folder: Path) -> None:
        super().__init__(params)
        self.name = name
        self.folder = folder
        try:
            self.spec = json.loads((folder / TASK_FILE).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise MMFPError(f"imported task {name}: cannot read {folder / TASK_FILE} ({type(exc).__name__}); "
                            f"re-import it with `mmfp task import {name} ...`") from None
        self.space = str(self.spec["space"])
        self.attribute_names = tuple(self.spec["attributes"])

    def config(self) -> dict[str, Any]:
        return {"imported": self.name, "space": self.space, "source": self.spec.get("source", {})}

    def text_sets(self):
        texts = self.spec["texts"]
        specs = [TextSpec(t["text"], {k: v for k, v in t.items() if k not in RESERVED_TEXT_KEYS}) for t in texts]
        return (specs, {t["text"]: list(t["paraphrases_train"]) for t in texts},
                {t["text"]: list(t["paraphrases_heldout"]) for t in texts})

    def build(self) -> TaskData:
        x = read_trajectories(self.folder / DEMOS_FILE)
        if self.space == "SE3":
            check_poses(x, self.name)
        return build_task_data(self.name, self.space, x, self.spec["attributes"], self.spec["demos"], self.spec["texts"])


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def import_task(params: Any, name: str, demos: Path, texts: Path, space: str | None = None,
                force: bool = False) -> Path:
    """Validate a user's demonstrations and texts and register them as task ``name``; returns its folder."""
    from mmfp.tasks.registry import BUILTIN_TASKS, imported_tasks_dir

    if not NAME_PATTERN.match(name):
        raise MMFPError(f"task name {name!r}: use lower-case letters, digits and _ (starting with a letter)")
    if name in BUILTIN_TASKS:
        raise MMFPError(f"task name {name!r} is a built-in task; choose another name")
    root = imported_tasks_dir(params)
    folder = root / name
    if folder.exists() and not force:
        raise MMFPError(f"task {name!r} already exists in {folder}; pass --force to replace it")
    x = read_trajectories(Path(demos))
    space = parse_space(space, tuple(x.shape))
    if x.shape[0] < 2 or x.shape[1] < 3:
        raise DataValidationError(f"{name}: need at least 2 demonstrations of at least 3 steps, got shape {x.shape}")
    bad = ~np.isfinite(x.reshape(x.shape[0], x.shape[1], -1)).all(axis=-1)
    if bad.any():
        i, t = (int(v) for v in np.argwhere(bad)[0])
        raise DataValidationError(f"{name}: demo {i} step {t} has non-finite values (NaN or inf)")
    if space == "SE3":
        check_poses(x, name)
    try:
        raw = json.loads(Path(texts).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MMFPError(f"texts file not found: {texts}") from None
    except (UnicodeDecodeError, IsADirectoryError) as exc:
        raise MMFPError(f"texts file {texts} is not a UTF-8 JSON file ({type(exc).__name__})") from None
    except json.JSONDecodeError as exc:
        raise DataValidationError(f"texts file {texts} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    values, demo_attrs, entries = parse_texts(raw, int(x.shape[0]), name)
    spec = {"name": name, "space": space, "T": int(x.shape[1]), "n_demos": int(x.shape[0]), "attributes": values,
            "demos": demo_attrs, "texts": entries,
            "source": {"demos_sha256": _sha256(Path(demos)), "texts_sha256": _sha256(Path(texts))}}
    check_texts(build_task_data(name, space, x, values, demo_attrs, entries), *ImportedTask.min_paraphrases)
    with atomic_folder(folder) as tmp:
        np.savez_compressed(tmp / DEMOS_FILE, trajectories=x.astype(np.float32))
        (tmp / TASK_FILE).write_text(json.dumps(spec, indent=1, ensure_ascii=False), encoding="utf-8")
    return folder
