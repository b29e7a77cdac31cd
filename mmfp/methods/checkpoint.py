"""Loading checkpoints written by :meth:`mmfp.methods.base.LossModule.save`, and checking them.

Checkpoints are untrusted input:

- they are read with ``torch.load(weights_only=True)`` (tensors and plain containers only, no pickled code):
  a file whose pickle names anything else (e.g. ``os.system``) is refused before any of it runs;
- an empty, truncated or foreign file is refused with a one-line error naming it;
- a checkpoint carries a SHA-256 of its tensors' bytes and its metadata (:func:`checkpoint_digest`); a mismatch
  (bit rot, a partial copy, an edited file) is refused. A checkpoint written before checksums existed loads
  with a one-line warning on stderr (see docs/security.md);
- :func:`check_matches` refuses a checkpoint of another task, space, horizon, shape or method than requested.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import sys
from pathlib import Path
from typing import Any

import torch

from mmfp.errors import MMFPError
from mmfp.methods.base import LossModule, MethodConfig, TaskSpec
from mmfp.methods.registry import get_module_class

CHECKSUM_KEY = "checksum"
CHECKSUM_PREFIX = "sha256:"
METADATA_KEYS = ("method", "config", "spec", "extra", "meta")  # hashed with the tensors


def _tensor_bytes(t: torch.Tensor) -> bytes:
    return t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes()


def _canonical(obj: Any) -> Any:
    """A JSON-able, order-independent form of checkpoint metadata (tensors become their SHA-256)."""
    if isinstance(obj, torch.Tensor):
        return {"tensor": str(obj.dtype), "shape": list(obj.shape), "sha256": hashlib.sha256(_tensor_bytes(obj)).hexdigest()}
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return repr(obj)


def checkpoint_digest(blob: dict[str, Any], metadata_keys: tuple[str, ...] = METADATA_KEYS) -> str:
    """``sha256:<hex>`` of a checkpoint dict: every state_dict tensor (sorted by name: name, dtype, shape,
    bytes), then the canonical JSON of its metadata (``metadata_keys``; methods: method, config, spec, extra,
    meta)."""
    h = hashlib.sha256()
    state = blob.get("state_dict", {})
    for key in sorted(state):
        t = state[key]
        h.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(_tensor_bytes(t))
    meta = {k: _canonical(blob.get(k)) for k in metadata_keys}
    h.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    return CHECKSUM_PREFIX + h.hexdigest()


def _config_from_dict(cls: type[MethodConfig], raw: dict[str, Any]) -> MethodConfig:
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            v = raw[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
    return cls(**kwargs)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:160] if text else type(exc).__name__


def _refusal(path: str, exc: BaseException) -> str:
    """Why ``torch.load(weights_only=True)`` refused ``path``, in words."""
    fix = "retrain it or restore it from a copy"
    if isinstance(exc, EOFError):
        return f"checkpoint {path} is truncated (it ends early); {fix}"
    found = re.search(r"GLOBAL ([\w.]+)", str(exc))
    if found or "global" in str(exc).lower():
        what = f" ({found.group(1)})" if found else ""
        return (f"checkpoint {path} holds pickled code or objects other than tensors{what}; refused without "
                "running any of it (only load checkpoints written by mmfp, from a source you trust)")
    if "Weights only load failed" in str(exc) or type(exc).__name__ == "UnpicklingError":
        return f"checkpoint {path} is not a torch checkpoint (its pickle is not readable weights-only); {fix}"
    if "zip archive" in str(exc) or "central directory" in str(exc):
        return f"checkpoint {path} is truncated or corrupt (not a complete torch zip archive); {fix}"
    return f"{path} is not a readable MMFP checkpoint ({_first_line(exc)}); {fix}"


def read_blob(path: str | Path, verify: bool = True, label: str | None = None) -> dict[str, Any]:
    """The raw checkpoint dict, read safely (weights only), with its checksum verified (``label``: what error
    messages call the file, default its path)."""
    path = Path(path)
    name = label or str(path)
    if not path.is_file():
        raise MMFPError(f"checkpoint not found: {name}")
    if path.stat().st_size == 0:
        raise MMFPError(f"checkpoint {name} is empty (0 bytes); retrain it or restore it from a copy")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise MMFPError(_refusal(name, exc)) from None
    if not isinstance(blob, dict) or not {"method", "config", "spec", "state_dict"} <= set(blob):
        raise MMFPError(f"{name} is not an MMFP checkpoint (expected keys method, config, spec, state_dict)")
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise MMFPError(f"checkpoint {name} is corrupt: its state_dict is not a dict of tensors; retrain or restore it")
    if verify:
        verify_checksum(name, blob)
    return blob


def verify_checksum(path: str | Path, blob: dict[str, Any]) -> None:
    """Refuse a checksum mismatch; warn (one line on stderr) about a checkpoint without a checksum."""
    stored = blob.get(CHECKSUM_KEY)
    if stored is None:
        print(f"warning: checkpoint {path} has no checksum (written before checksums were added); loading it "
              f"unverified. Retrain it, or add one to the file: mmfp.methods.checkpoint.add_checksum(FILE)",
              file=sys.stderr)
        return
    if not isinstance(stored, str) or stored != checkpoint_digest(blob):
        raise MMFPError(f"checkpoint {path} is corrupt: checksum mismatch; retrain or restore it")


def add_checksum(path: str | Path) -> Path:
    """Re-save a checkpoint written before checksums with one (after checking it loads); atomic."""
    path = Path(path)
    blob = read_blob(path, verify=False)
    if blob.get(CHECKSUM_KEY) is not None:
        verify_checksum(path, blob)
        return path
    load_checkpoint_blob(path, blob)  # it must rebuild
    blob[CHECKSUM_KEY] = checkpoint_digest(blob)
    from mmfp.core.files import save_torch

    return save_torch(blob, path)


def load_checkpoint_blob(path: str | Path, blob: dict[str, Any]) -> LossModule:
    """Rebuild a module from a read (and verified) checkpoint dict; a malformed one is a one-line error."""
    try:
        cls = get_module_class(str(blob["method"]))
        spec_raw = dict(blob["spec"])
        spec_raw["q_shape"] = tuple(spec_raw["q_shape"])
        spec = TaskSpec(**spec_raw)
        model = cls.from_checkpoint_parts(_config_from_dict(cls.config_cls, dict(blob["config"])), spec, blob)
        model.load_state_dict(blob["state_dict"])
        model.load_extra_state(dict(blob.get("extra") or {}))
        model.meta = dict(blob.get("meta") or {})
    except MMFPError as exc:
        raise MMFPError(f"checkpoint {path} does not rebuild: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - wrong keys or shapes: a bad file, not a bug
        raise MMFPError(f"checkpoint {path} does not rebuild as a {blob['method']} model ({_first_line(exc)}); "
                        "retrain it or restore it") from None
    model.eval()
    return model


def load_checkpoint(path: str | Path, label: str | None = None, expect: dict[str, Any] | None = None) -> LossModule:
    """Rebuild a method (or stage module) from its checkpoint file, in eval mode (``label``: what error messages
    call the file, default its path). ``expect`` (see :func:`expectation`): the task (and method) it must be of,
    checked on its own spec and meta before anything is rebuilt."""
    name = label or str(path)
    blob = read_blob(path, label=label)
    if expect is not None:
        check_matches(blob, name, **expect)
    return load_checkpoint_blob(name, blob)


def expectation(data: Any, method: str | None = None) -> dict[str, Any]:
    """What a checkpoint for ``data``'s task (and ``method``) must hold: :func:`check_matches`'s arguments."""
    return {"task": data.name, "space": data.space, "T": int(data.horizon),
            "q_shape": tuple(int(q) for q in data.trajectories.shape[2:]), "method": method}


def _describe(space: Any, T: Any, q_shape: tuple, with_q: bool) -> str:
    return f"{space}, T={T}" + (f", q_shape={tuple(q_shape)}" if with_q else "")


def check_matches(blob: dict[str, Any], path: str | Path, task: str, space: str, T: int, q_shape: tuple[int, ...],
                  method: str | None = None) -> None:
    """Refuse a checkpoint whose own spec (task name, space, T, q_shape) or meta (task, method) is not the
    requested task's and method's, with one line naming both."""
    spec = blob.get("spec") if isinstance(blob.get("spec"), dict) else {}
    meta = blob.get("meta") if isinstance(blob.get("meta"), dict) else {}
    kind = str(blob.get("method", "")) or "unknown"
    try:
        got = (spec.get("name"), spec.get("space"), int(spec.get("T")), tuple(int(q) for q in spec.get("q_shape")))
    except (TypeError, ValueError):
        raise MMFPError(f"checkpoint {path} is corrupt: its spec {spec!r} lacks a task name, space, T or q_shape; "
                        "retrain it") from None
    want_q = tuple(int(q) for q in q_shape)
    with_q = got[3] != want_q and got[1] == space and got[2] == int(T)
    if got != (task, space, int(T), want_q):
        raise MMFPError(f"checkpoint {path} is a {got[0]} {kind} model ({_describe(got[1], got[2], got[3], with_q)}); "
                        f"--task {task} needs {_describe(space, T, want_q, with_q)}: pass a checkpoint trained on "
                        f"{task} (mmfp train --task {task} ...)")
    if meta.get("task") not in (None, "", task):
        raise MMFPError(f"checkpoint {path} was trained on task {meta['task']} (its metadata says so), not {task}; "
                        f"pass a checkpoint trained on {task}")
    if method is not None:
        if kind != method:
            raise MMFPError(f"checkpoint {path} is a {kind} model, not {method}: pass --method {kind} or a {method} "
                            "checkpoint")
        if meta.get("method") not in (None, "", method):
            raise MMFPError(f"checkpoint {path} was trained as method {meta['method']} (its metadata says so), "
                            f"not {method}; pass --method {meta['method']} or a {method} checkpoint")
