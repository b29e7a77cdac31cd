"""SE(3) pouring: the paper's ten real bottle trajectories (5 directions x water/wine).

Read in place from the configured folder (``tasks.pouring.data_dir``), never copied into git.
``import_pouring`` converts the upstream pickles with an unpickler that only rebuilds NumPy arrays.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from mmfp.errors import DataValidationError, MMFPError
from mmfp.tasks.base import Task, TaskData
from mmfp.tasks.builtin import builtin_phrasebook, builtin_task_data, load_builtin_texts

STYLES = ("water", "wine")
DIRECTIONS = ("very left", "left", "middle", "right", "very right")


def load_pouring_arrays(data_dir: Path, T: int, rotation_tolerance: float) -> tuple[np.ndarray, list[dict], list[list[str]]]:
    """Read ``pouring.npz`` and ``texts.json``; validate; return (trajectories (N, T, 4, 4), attributes, texts).

    The upstream loader right-multiplies each pose by a translation of ``offset``; we do the same.
    """
    npz_path, texts_path = data_dir / "pouring.npz", data_dir / "texts.json"
    for p in (npz_path, texts_path):
        if not p.exists():
            raise MMFPError(
                f"pouring data not found: {p}; set tasks.pouring.data_dir in params.yaml to the folder "
                "holding pouring.npz and texts.json (or build them with `mmfp data import-pouring`)"
            )
    fix = "rebuild it with `mmfp data import-pouring` or point tasks.pouring.data_dir (or $MMFP_POURING_DIR) at a good copy"
    arrays = _read_npz(npz_path, ("traj", "label"), ("offset",), fix)
    traj, label = arrays["traj"], arrays["label"]
    if traj.ndim < 1:
        raise DataValidationError(f"pouring: {npz_path}: traj has shape {traj.shape}, expected (N, {T}, 4, 4); {fix}")
    offset = arrays["offset"] if "offset" in arrays else np.zeros((traj.shape[0], 3))
    validate_pouring(traj, label, T, rotation_tolerance)
    if offset.shape != (traj.shape[0], 3) or not np.isfinite(offset).all():
        raise DataValidationError(f"pouring: {npz_path}: offset has shape {offset.shape} or non-finite values, expected "
                                  f"({traj.shape[0]}, 3) finite; {fix}")
    label = label.astype(np.int64)
    entries = _read_texts_json(texts_path, fix)
    if len(entries) != traj.shape[0]:
        raise DataValidationError(f"pouring: texts.json has {len(entries)} entries, pouring.npz {traj.shape[0]} demos; {fix}")
    shift = np.tile(np.eye(4), (traj.shape[0], 1, 1))
    shift[:, :3, 3] = offset
    traj = traj @ shift[:, None]
    attributes = [{"style": STYLES[int(l[0])], "direction": DIRECTIONS[int(l[2]) - 1]} for l in label]
    for i, (e, l) in enumerate(zip(entries, label)):
        if list(e["label"]) != [int(v) for v in l]:
            raise DataValidationError(f"pouring: demo {i}: texts.json label {e['label']} != npz label {list(l)}")
    return traj, attributes, [list(e["texts"]) for e in entries]


def _read_npz(path: Path, required: tuple[str, ...], optional: tuple[str, ...], fix: str) -> dict[str, np.ndarray]:
    """The named numeric arrays of an ``.npz`` (no pickles), as float64; one-line errors naming the file."""
    out: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise DataValidationError(f"pouring: {path} is a bare .npy array, not an .npz archive; {fix}")
            for key in required:
                if key not in z.files:
                    raise DataValidationError(f"pouring: {path} has no {key!r} array (it has: "
                                              f"{', '.join(z.files) or 'none'}); {fix}")
            for key in required + optional:
                if key in z.files:
                    out[key] = z[key]
    except DataValidationError:
        raise
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:
        # empty, truncated, not a zip, object arrays (refused without pickles), a foreign format
        detail = str(exc).splitlines()[0][:120] if str(exc) else ""
        raise DataValidationError(f"pouring: {path} is not a readable .npz of numeric arrays "
                                  f"({type(exc).__name__}: {detail}); {fix}") from None
    for key, a in out.items():
        if a.dtype.kind not in "fiub":
            raise DataValidationError(f"pouring: {path}: {key!r} has dtype {a.dtype}; expected numbers; {fix}")
        out[key] = a.astype(np.float64)
    return out


def _read_texts_json(path: Path, fix: str) -> list[dict[str, Any]]:
    """``texts.json``: a list of {"label": [3 ints], "texts": [strings]}; one-line errors naming the file."""
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, OSError) as exc:
        raise DataValidationError(f"pouring: {path} is not a readable UTF-8 JSON file ({type(exc).__name__}); {fix}") from None
    if not isinstance(entries, list):
        raise DataValidationError(f"pouring: {path}: expected a JSON list with one entry per demo; {fix}")
    for i, e in enumerate(entries):
        ok = (isinstance(e, dict) and isinstance(e.get("label"), list) and len(e["label"]) == 3
              and all(isinstance(v, int) and not isinstance(v, bool) for v in e["label"])
              and isinstance(e.get("texts"), list) and all(isinstance(t, str) for t in e["texts"]))
        if not ok:
            raise DataValidationError(f"pouring: {path}: entry {i} must be {{\"label\": [3 integers], "
                                      f"\"texts\": [strings]}}; {fix}")
    return entries


def validate_pouring(traj: np.ndarray, label: np.ndarray, T: int, tol: float) -> None:
    """Shapes, finite values, homogeneous last row, orthonormal rotations with det +1."""
    if traj.ndim != 4 or traj.shape[1:] != (T, 4, 4):
        raise DataValidationError(f"pouring: traj has shape {traj.shape}, expected (N, {T}, 4, 4)")
    if label.shape != (traj.shape[0], 3):
        raise DataValidationError(f"pouring: label has shape {label.shape}, expected ({traj.shape[0]}, 3)")
    if label.dtype.kind not in "fiu" or not np.isfinite(label).all() or not (label == np.round(label)).all():
        i = int(np.nonzero(~(np.isfinite(label) & (label == np.round(label))).all(axis=1))[0][0]) \
            if label.dtype.kind in "fiu" else 0
        raise DataValidationError(f"pouring: demo {i}: label {label[i].tolist()} must be integers (style 0/1, "
                                  f"direction 1..5)")
    if traj.dtype.kind not in "fiu":
        raise DataValidationError(f"pouring: traj has dtype {traj.dtype}; expected floats")
    for i, x in enumerate(traj):
        if not np.isfinite(x).all():
            t = int(np.nonzero(~np.isfinite(x).reshape(T, -1).all(axis=1))[0][0])
            raise DataValidationError(f"pouring: demo {i} step {t} has non-finite values")
        R = x[:, :3, :3]
        err = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(axis=(1, 2))
        if err.max() > tol:
            t = int(err.argmax())
            raise DataValidationError(
                f"pouring: demo {i} step {t}: rotation not orthonormal (|R^T R - I| = {err[t]:.2e} > {tol:g})"
            )
        det = np.linalg.det(R)
        if (det <= 0).any():
            t = int(np.nonzero(det <= 0)[0][0])
            raise DataValidationError(f"pouring: demo {i} step {t}: rotation has determinant {det[t]:.3f}, expected +1")
        last = np.abs(x[:, 3, :] - np.array([0, 0, 0, 1.0])).max()
        if last > 1e-8:
            raise DataValidationError(f"pouring: demo {i}: last row of a pose is not [0 0 0 1]")
        s, d = int(label[i, 0]), int(label[i, 2])
        if s not in (0, 1) or not 1 <= d <= 5:
            raise DataValidationError(f"pouring: demo {i}: label {label[i].tolist()} out of range (style 0/1, direction 1..5)")


class NumpyOnlyUnpickler(pickle.Unpickler):
    """An unpickler that rebuilds only NumPy arrays, dtypes and plain containers.

    Anything else (os.system, builtins.eval, arbitrary classes) is refused before it is called.
    """

    ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.numeric", "_frombuffer"),
        ("builtins", "slice"),
    }

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise MMFPError(
            f"refusing to unpickle {module}.{name}: only NumPy arrays are allowed in pouring pickles "
            "(the file may be malicious or not a pouring demo)"
        )


def safe_load_pickle(path: Path) -> Any:
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        return NumpyOnlyUnpickler(io.BytesIO(data)).load()
    except MMFPError as exc:
        raise MMFPError(f"{path.name}: {exc}") from None
    except Exception as exc:  # truncated or not a pickle
        raise MMFPError(f"{path.name}: not a readable pickle ({type(exc).__name__}: {exc})") from None


def import_pouring(raw_dir: Path, out_dir: Path, T: int = 480, rotation_tolerance: float = 1e-4) -> Path:
    """Convert upstream ``raw/*.pkl`` files into ``pouring.npz`` + ``texts.json`` in ``out_dir``.

    Files are ordered by direction, then water before wine (as ``<direction>_<style>_*.pkl``).
    Nothing is written unless every file converts and validates.
    """
    files = sorted(Path(raw_dir).glob("*.pkl"), key=_pickle_sort_key)
    if not files:
        raise MMFPError(f"no .pkl files in {raw_dir}; point RAW_DIR at the folder with the upstream pickles")
    keys = ("traj", "offset", "label", "bottle_idx", "mug_idx", "radius", "height")
    cols: dict[str, list] = {k: [] for k in keys}
    entries = []
    for f in files:
        d = safe_load_pickle(f)
        if not isinstance(d, dict) or "traj" not in d or "label" not in d:
            raise MMFPError(f"{f.name}: expected a dict with keys traj and label")
        for k in keys:
            if k in d:
                cols[k].append(np.asarray(d[k]))
            elif k == "offset":
                cols[k].append(np.zeros(3))
            else:
                cols[k].append(np.asarray(np.nan))
        entries.append({"file": f.name, "label": [int(v) for v in np.asarray(d["label"]).tolist()],
                        "texts": [str(t) for t in d.get("text", [])]})
    arrays = {k: np.stack(v) for k, v in cols.items()}
    arrays["traj"] = arrays["traj"].astype(np.float64)
    arrays["label"] = arrays["label"].astype(np.int64)
    validate_pouring(arrays["traj"], arrays["label"], T, rotation_tolerance)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp_npz, tmp_json = out_dir / ".pouring.npz.tmp", out_dir / ".texts.json.tmp"
    with open(tmp_npz, "wb") as fh:
        np.savez(fh, **arrays)
    tmp_json.write_text(json.dumps(entries, indent=1))
    tmp_npz.replace(out_dir / "pouring.npz")
    tmp_json.replace(out_dir / "texts.json")
    return out_dir


def _pickle_sort_key(p: Path) -> tuple:
    parts = p.stem.split("_")
    try:
        return (int(parts[0]), parts[1] if len(parts) > 1 else "", p.name)
    except ValueError:
        return (10**9, "", p.name)


# --------------------------------------------------------------------------------------
# The task: data, the Panda feasibility metric, pictures
# --------------------------------------------------------------------------------------


def check_recorded_texts(specs, attributes: list[dict], demo_texts: list[list[str]]) -> None:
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


def _plot_pouring_demos(data: TaskData, out) -> Path:
    import matplotlib.pyplot as plt

    from mmfp.core.geometry import so3_log_np
    from mmfp.core.plotting import COLORS, draw_se3_positions, save_figure

    x = data.trajectories.numpy().astype(np.float64)
    dirs = data.attribute_values["direction"]
    cols = [COLORS[dirs.index(a["direction"])] for a in data.attributes]
    ls = ["-" if a["style"] == "water" else "--" for a in data.attributes]
    fig = plt.figure(figsize=(14, 4.6))
    fig.subplots_adjust(wspace=0.35)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    draw_se3_positions(ax, x, cols, linestyles=ls)
    _label_metres(ax)
    ax.set_title("bottle paths (solid water, dashed wine)")
    ax2 = fig.add_subplot(1, 3, 2)
    for i in range(len(x)):
        ax2.plot(x[i, :, 0, 3], x[i, :, 1, 3], color=cols[i], ls=ls[i])
        ax2.plot(x[i, -1, 0, 3], x[i, -1, 1, 3], "o", color=cols[i])
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title("top view (dot: end of pour)")
    for k, d in enumerate(dirs):
        ax2.plot([], [], color=COLORS[k], label=d)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    R0 = x[:, :1, :3, :3]
    rel = np.swapaxes(R0, -1, -2) @ x[:, :, :3, :3]
    ang = np.linalg.norm(so3_log_np(rel), axis=-1)
    for i in range(len(x)):
        ax3.plot(np.degrees(ang[i]), color=cols[i], ls=ls[i])
    ax3.set_xlabel("time step")
    ax3.set_ylabel("rotation from start [deg]")
    ax3.set_title("rotation from the start pose")
    fig.suptitle(f"pouring: {data.n_demos} real demonstrations (T = {data.horizon})")
    return save_figure(fig, out)


def _label_metres(ax3d) -> None:
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("z [m]")


class PouringTask(Task):
    """SE(3) bottle trajectories: style (water / wine) and direction (Table II of the paper)."""

    name = "pouring"
    space = "SE3"
    attribute_names = ("style", "direction")
    extra_columns = (("ik_feasible", "IK ok %"),)
    evaluation_sections = ("ik",)

    def data_dir(self) -> Path:
        """``$MMFP_POURING_DIR`` if set (e.g. a clone outside the project folder), else ``tasks.pouring.data_dir``."""
        import os

        from mmfp.config import resolve_path

        env = os.environ.get("MMFP_POURING_DIR")
        return Path(env) if env else resolve_path(self.params, self.config()["data_dir"])

    def text_sets(self):
        return load_builtin_texts(self.name)

    def phrasebook_path(self):
        return builtin_phrasebook(self.name)

    def build(self) -> TaskData:
        cfg = self.config()
        data_dir = self.data_dir()
        x, attributes, demo_texts = load_pouring_arrays(data_dir, int(cfg["T"]), float(cfg["rotation_tolerance"]))
        check_recorded_texts(self.text_sets()[0], attributes, demo_texts)
        return builtin_task_data(self, x, attributes, {"style": list(STYLES), "direction": list(DIRECTIONS)},
                                 int(cfg["T"]), (4, 4), meta={"data_dir": str(data_dir)})

    def extra_metrics(self, data: TaskData, seen) -> dict[str, float | None]:
        """``ik_feasible``: share of level-3 samples a Franka Panda follows within its limits (``ik`` in params);
        ``ik_feasible_demos``: the same for the demonstrations."""
        if "ik" not in self.params:
            return {}
        import torch

        from mmfp.tasks.pouring_ik import IKConfig, PandaIK

        cfg = IKConfig.from_params(self.params["ik"])
        chosen = [x[: cfg.samples_per_text] for spec, x in seen if spec.level == 3]
        if not chosen:
            return {}
        solver = PandaIK(cfg)
        return {"ik_feasible": solver.feasible_fraction(torch.cat(chosen).numpy()),
                "ik_feasible_demos": solver.feasible_fraction(data.trajectories.numpy())}

    def draw(self, ax, x: np.ndarray, color, alpha: float = 0.5, lw: float = 0.8) -> None:
        from mmfp.core.plotting import draw_se3_positions

        draw_se3_positions(ax, x, [color] * len(x), frames_every=10**9, alpha=alpha)
        _label_metres(ax)

    def plot_demonstrations(self, data: TaskData, out) -> Path:
        return _plot_pouring_demos(data, out)

    def figure_texts(self, data: TaskData) -> list[str]:
        levels = sorted({s.level for s in data.texts})
        firsts = [data.texts_of_level(lv)[0].text for lv in levels]
        return firsts + [s.text for s in data.texts_of_level(3)[:5]]
