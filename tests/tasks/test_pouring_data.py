"""Pouring data: validation messages, and the importer's restricted unpickler."""

from __future__ import annotations

import json
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from mmfp.config import resolve_path
from mmfp.errors import DataValidationError, MMFPError
from mmfp.tasks.pouring import import_pouring, load_pouring_arrays, safe_load_pickle


@pytest.fixture()
def data_dir(params) -> Path:
    d = Path(os.environ.get("MMFP_POURING_DIR") or resolve_path(params, params["tasks"]["pouring"]["data_dir"]))
    if not (d / "pouring.npz").exists():
        pytest.skip(f"pouring data not at {d}")
    return d


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /tmp/mmfp_pwned",))


def test_importer_refuses_crafted_pickle(tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "1_water_200.pkl").write_bytes(pickle.dumps({"traj": _Evil(), "label": [0, 1, 1]}))
    out = tmp_path / "out"
    with pytest.raises(MMFPError, match="refusing to unpickle posix.system|refusing to unpickle os.system"):
        import_pouring(raw, out)
    assert not Path("/tmp/mmfp_pwned").exists() or Path("/tmp/mmfp_pwned").stat().st_mtime < 0
    assert not out.exists() or not any(out.iterdir())


def test_restricted_unpickler_refuses_builtins(tmp_path):
    f = tmp_path / "x.pkl"
    f.write_bytes(pickle.dumps({"a": print}))
    with pytest.raises(MMFPError, match="builtins.print"):
        safe_load_pickle(f)


def test_importer_reproduces_shared_npz(data_dir, tmp_path):
    raw = data_dir / "raw"
    if not raw.is_dir():
        pytest.skip("no raw pickles")
    out = import_pouring(raw, tmp_path / "conv")
    a = np.load(out / "pouring.npz")
    b = np.load(data_dir / "pouring.npz")
    np.testing.assert_allclose(a["traj"], b["traj"])
    np.testing.assert_array_equal(a["label"], b["label"])
    assert json.loads((out / "texts.json").read_text())[0]["texts"] == json.loads((data_dir / "texts.json").read_text())[0]["texts"]


def _copy(data_dir: Path, tmp_path: Path) -> Path:
    d = tmp_path / "pouring"
    d.mkdir()
    shutil.copy(data_dir / "texts.json", d / "texts.json")
    return d


def test_validation_names_demo_with_bad_rotation(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    z = dict(np.load(data_dir / "pouring.npz"))
    z["traj"] = z["traj"].copy()
    z["traj"][3, 17, :3, :3] *= 1.01
    np.savez(d / "pouring.npz", **z)
    with pytest.raises(DataValidationError, match="demo 3 step 17: rotation not orthonormal"):
        load_pouring_arrays(d, 480, 1e-4)


def test_validation_names_demo_with_nan(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    z = dict(np.load(data_dir / "pouring.npz"))
    z["traj"] = z["traj"].copy()
    z["traj"][5, 40, 0, 3] = np.nan
    np.savez(d / "pouring.npz", **z)
    with pytest.raises(DataValidationError, match="demo 5 step 40 has non-finite"):
        load_pouring_arrays(d, 480, 1e-4)


def test_validation_wrong_length(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    z = dict(np.load(data_dir / "pouring.npz"))
    z["traj"] = z["traj"][:, :400]
    np.savez(d / "pouring.npz", **z)
    with pytest.raises(DataValidationError, match=r"expected \(N, 480, 4, 4\)"):
        load_pouring_arrays(d, 480, 1e-4)


def test_missing_folder_says_which_param(tmp_path):
    with pytest.raises(MMFPError, match="tasks.pouring.data_dir"):
        load_pouring_arrays(tmp_path / "nowhere", 480, 1e-4)
