"""A user's own task, from the two import files to evaluated samples, through the CLI alone."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mmfp.cli import main
from mmfp.config import REPO_ROOT

_spec = importlib.util.spec_from_file_location("make_reaching_task", REPO_ROOT / "examples" / "make_reaching_task.py")
example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example)


@pytest.fixture()
def files(tmp_path):
    out = tmp_path / "mine"
    example.main(["--out", str(out)])
    return out / "demos.npz", out / "texts.json"


def _import(params, demos, texts, *extra) -> int:
    return main(["task", "import", "reaching", "--demos", str(demos), "--texts", str(texts), "--params", str(params),
                 *extra])


def test_import_train_sample_evaluate_from_the_cli(tiny_params, files, tmp_path, capsys):
    demos, texts = files
    assert _import(tiny_params, demos, texts) == 0
    assert (tiny_params.parent / "user_tasks" / "reaching" / "task.json").is_file()
    assert main(["task", "list", "--params", str(tiny_params)]) == 0
    listing = capsys.readouterr().out
    assert "reaching" in listing and "R3" in listing
    for method in ("mmfp", "ddpm"):
        assert main(["train", "--task", "reaching", "--method", method, "--params", str(tiny_params), "--no-progress",
                     "--out", str(tmp_path / f"{method}.pt")]) == 0
    out = tmp_path / "s.npz"
    assert main(["sample", "--task", "reaching", "--method", "mmfp", "--text", "Reach to the left, please.", "-n", "5",
                 "--checkpoint", str(tmp_path / "mmfp.pt"), "--out", str(out), "--params", str(tiny_params)]) == 0
    with np.load(out) as z:
        assert z["trajectories"].shape == (5, 60, 3) and np.isfinite(z["trajectories"]).all()
    ev = tmp_path / "eval.json"
    assert main(["evaluate", "--task", "reaching", "--method", "ddpm", "--checkpoint", str(tmp_path / "ddpm.pt"),
                 "--out", str(ev), "--no-progress", "--no-mlflow", "--params", str(tiny_params)]) == 0
    blob = json.loads(ev.read_text())
    assert list(blob["accuracy"]) == ["side", "arc", "both"]
    assert set(blob["mmd"]) == {"level 1", "level 2", "level 3"} and set(blob["robust_mmd"]) == set(blob["mmd"])
    assert all(0.0 <= v <= 1.0 for v in blob["accuracy"].values())
    assert set(blob["classifier_accuracy"]) == {"side", "arc"}


def test_imported_se3_task_is_validated_and_loaded(tiny_params, tmp_path):
    from mmfp import tasks
    from mmfp.config import load_params

    x, demos = example.make_demos(n_per=2, T=20)
    poses = np.tile(np.eye(4), (*x.shape[:2], 1, 1))
    poses[..., :3, 3] = x
    angle = np.linspace(0, 1.0, 20)
    poses[:, :, 0, 0], poses[:, :, 0, 1] = np.cos(angle), -np.sin(angle)
    poses[:, :, 1, 0], poses[:, :, 1, 1] = np.sin(angle), np.cos(angle)
    np.savez(tmp_path / "poses.npz", trajectories=poses)
    spec = {"attributes": {"side": ["left", "right"], "arc": ["up", "down"]}, "demos": demos, "texts": example.texts()}
    (tmp_path / "t.json").write_text(json.dumps(spec))
    assert main(["task", "import", "pour2", "--demos", str(tmp_path / "poses.npz"), "--texts", str(tmp_path / "t.json"),
                 "--space", "SE3", "--params", str(tiny_params)]) == 0
    params = load_params(tiny_params)
    data = tasks.load("pour2", params)
    assert data.space == "SE3" and tuple(data.trajectories.shape) == (8, 20, 4, 4)
    from mmfp.pipeline.runner import check_supported
    from mmfp.errors import MMFPError

    check_supported("rfm", "pour2", params)
    with pytest.raises(MMFPError, match="does not support"):
        check_supported("fm", "pour2", params)


def _edit(texts: Path, fn) -> Path:
    spec = json.loads(texts.read_text())
    fn(spec)
    texts.write_text(json.dumps(spec))
    return texts


@pytest.mark.parametrize("case, message", [
    ("unknown_attribute", "names unknown attribute 'colour'"),
    ("bad_value", "has side='middle'"),
    ("no_demo", "matches no demonstration"),
    ("heldout_leak", "also appears in training texts"),
    ("demo_count", "one attribute object per demonstration"),
    ("unannotated", "is annotated by no text"),
])
def test_import_rejects_bad_texts_with_one_line(tiny_params, files, capsys, case, message):
    demos, texts = files

    def mutate(spec):
        if case == "unknown_attribute":
            spec["texts"][1]["colour"] = "red"
        elif case == "bad_value":
            spec["texts"][1]["side"] = "middle"
        elif case == "no_demo":
            spec["demos"] = [dict(d, arc="up") for d in spec["demos"]]
        elif case == "heldout_leak":
            spec["texts"][2]["paraphrases_heldout"].append(spec["texts"][1]["paraphrases_train"][0])
        elif case == "demo_count":
            spec["demos"] = spec["demos"][:-1]
        elif case == "unannotated":
            spec["texts"] = [t for t in spec["texts"] if "side" in t and "arc" in t and t["side"] == "left"]

    _edit(texts, mutate)
    assert _import(tiny_params, demos, texts) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tiny_params.parent / "user_tasks" / "reaching").exists()


@pytest.mark.parametrize("case, message", [
    ("nan", "demo 3 step 7 has non-finite values"),
    ("rotation", "demo 1 step 4: rotation not orthonormal"),
    ("shape", "expected (N, T, D) for R^D or (N, T, 4, 4)"),
    ("key", "has no 'trajectories' array"),
    ("space", "--space SE3 needs trajectories of shape (N, T, 4, 4)"),
])
def test_import_rejects_bad_arrays_with_one_line(tiny_params, files, tmp_path, capsys, case, message):
    demos, texts = files
    with np.load(demos) as z:
        x = z["trajectories"].copy()
    extra: list[str] = []
    bad = tmp_path / "bad.npz"
    if case == "nan":
        x[3, 7, 1] = np.nan
        np.savez(bad, trajectories=x)
    elif case == "rotation":
        poses = np.tile(np.eye(4), (*x.shape[:2], 1, 1))
        poses[1, 4, 0, 0] = 1.5
        np.savez(bad, trajectories=poses)
    elif case == "shape":
        np.savez(bad, trajectories=x[..., 0])
    elif case == "key":
        np.savez(bad, traj=x)
    else:
        np.savez(bad, trajectories=x)
        extra = ["--space", "SE3"]
    assert _import(tiny_params, bad, texts, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_import_refuses_builtin_names_and_overwrites(tiny_params, files, capsys):
    demos, texts = files
    assert main(["task", "import", "pouring", "--demos", str(demos), "--texts", str(texts),
                 "--params", str(tiny_params)]) == 2
    assert "built-in task" in capsys.readouterr().err
    assert _import(tiny_params, demos, texts) == 0
    assert _import(tiny_params, demos, texts) == 2
    assert "--force" in capsys.readouterr().err
    assert _import(tiny_params, demos, texts, "--force") == 0
