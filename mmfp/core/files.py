"""Writing outputs so that an interrupted or failed write never leaves a half-written file or folder."""

from __future__ import annotations

import shutil
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


@contextmanager
def atomic_folder(out_dir: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder to fill; on success it replaces ``out_dir``, on any error it is removed."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        yield tmp
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def canonical_tree(obj: Any) -> Any:
    """``obj`` with every ``str`` interned and every plain dict, list and tuple rebuilt (other objects, tensors
    among them, as they are). Pickle writes an object it has seen before as a reference to it, so the bytes of two
    equal trees depended on which of their strings were one object: a checkpoint loaded and saved again (its
    strings unpickled) gave other bytes than the one trained (its strings literals of the code), with the same
    content. Interned, equal strings are one object in every tree, and rebuilt containers are never shared."""
    if isinstance(obj, str):
        return sys.intern(str(obj))
    if type(obj) is dict:
        return {canonical_tree(k): canonical_tree(v) for k, v in obj.items()}
    if type(obj) is list:
        return [canonical_tree(v) for v in obj]
    if type(obj) is tuple:
        return tuple(canonical_tree(v) for v in obj)
    return obj


def save_torch(obj, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path`` atomically, with the same bytes for equal ``obj`` whatever the file is
    called and wherever its strings came from (:func:`canonical_tree`): ``torch.save`` to a file names the zip
    archive inside after the file (here a temporary, process-unique name), so it is written to memory first
    (archive name ``archive``), then to a sibling file that replaces ``path``. DVC compares outputs by their
    bytes."""
    import io
    import os

    import torch

    path = Path(path)
    buf = io.BytesIO()
    torch.save(canonical_tree(obj), buf)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # same folder: the rename is atomic
    try:
        tmp.write_bytes(buf.getvalue())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
