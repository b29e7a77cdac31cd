"""Checkpoints are untrusted input: a pickle that would run code is refused on every path that loads one (and
the code never runs), an empty, truncated or bit-flipped file is one line (rc 2) with nothing written, and a
checkpoint of another task, space, shape or method is refused naming both."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import assert_one_line_error, run_cli, tiny_toy2d_mmfp

TEXT = "Go to the origin."


class Payload:
    """Unpickling this runs ``os.system(cmd)``: what a malicious checkpoint would carry."""

    def __init__(self, cmd: str) -> None:
        self.cmd = cmd

    def __reduce__(self):
        return (os.system, (self.cmd,))


def write_payload(path: Path, marker: Path) -> Path:
    torch.save({"method": "mmfp", "config": {}, "spec": {}, "state_dict": {}, "extra": {},
                "meta": {}, "hook": Payload(f"touch {marker}")}, path)
    return path




@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny trained toy2d MMFP (2 steps) and its manifold, saved; params of their own tmp folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        w = tiny_toy2d_mmfp(tmp_path_factory.mktemp("ckpt"))
        yield {**w, "model": w["checkpoint"]}


def sample_argv(world, *extra):
    return ["sample", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"], "--text", TEXT, "-n", "5",
            *extra]


def test_payload_is_live(tmp_path):
    """The payload really runs code when unpickled (what a full, non-weights-only load does), so the refusals
    below mean something."""
    import pickle

    marker = tmp_path / "LIVE"
    pickle.loads(pickle.dumps(Payload(f"touch {marker}")))
    assert marker.exists()


def test_every_torch_load_is_weights_only():
    from mmfp.config import REPO_ROOT

    needle = "torch." + "load("  # spelled apart so that this scanner does not find itself
    calls = []
    for folder in ("mmfp", "baselines", "benchmarks", "tests"):
        for f in (REPO_ROOT / folder).rglob("*.py"):
            for i, line in enumerate(f.read_text().splitlines()):
                if needle in line and "``" not in line:
                    calls.append((f, i, line))
    assert calls
    for f, i, line in calls:
        assert "weights_only=True" in line, f"{f}:{i + 1}: {line.strip()}"


def test_payload_refused_by_sample_checkpoint(world, capsys, tmp_path):
    marker = tmp_path / "MARKER"
    bad = write_payload(tmp_path / "bad.pt", marker)
    out = tmp_path / "s.npz"
    rc, _, err = run_cli(capsys, *sample_argv(world, "--checkpoint", bad, "--out", out))
    assert_one_line_error(rc, err, str(bad), "pickled code", "posix.system")
    assert not marker.exists() and not out.exists()
    assert list(tmp_path.iterdir()) == [bad]


def _newest_run_serves(mp, path: Path, run_id: str = "f" * 32) -> str:
    """Make the tracking store's newest finished run (any stage) one whose ``model/model.pt`` is ``path``."""
    from types import SimpleNamespace

    from mmfp.pipeline import tracking

    run = SimpleNamespace(info=SimpleNamespace(run_id=run_id, status="FINISHED"), data=SimpleNamespace(tags={}))
    mp.setattr(tracking, "find_runs", lambda params, task, filters: [run])
    mp.setattr(tracking, "download_checkpoint", lambda params, rid: path)
    return run_id


def _newest_run_paths(world, capsys, tmp_path, marker: Path, rid: str) -> None:
    """``mmfp sample`` and ``mmfp evaluate`` without --run/--checkpoint, and the manifold reuse of training."""
    from mmfp.errors import MMFPError
    from mmfp.pipeline.runner import get_or_train_manifold

    out = tmp_path / "s.npz"
    rc, _, err = run_cli(capsys, *sample_argv(world, "--out", out))  # no --run: the newest finished run
    assert_one_line_error(rc, err, f"model/model.pt of run {rid}", "pickled code")
    rc, _, err = run_cli(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"],
                      "--no-progress", "--no-mlflow", "--out", tmp_path / "e.json")
    assert_one_line_error(rc, err, "pickled code")
    with pytest.raises(MMFPError, match="pickled code"):  # a manifold run found by its params hash and reuse key
        get_or_train_manifold(world["params"], world["data"], 0, progress=False)
    assert not marker.exists() and not out.exists() and not (tmp_path / "e.json").exists()


def test_payload_refused_from_newest_run(world, capsys, tmp_path):
    marker = tmp_path / "MARKER"
    bad = write_payload(tmp_path / "model.pt", marker)
    with pytest.MonkeyPatch.context() as mp:
        rid = _newest_run_serves(mp, bad)
        _newest_run_paths(world, capsys, tmp_path, marker, rid)


@pytest.mark.slow
def test_payload_refused_from_newest_mlflow_run(world, capsys, tmp_path):
    """The same through a real MLflow store (its sqlite set-up takes ~10 s)."""
    import mlflow

    from mmfp.pipeline import tracking
    from mmfp.pipeline.runner import manifold_hash, manifold_reuse_key

    marker = tmp_path / "MARKER"
    bad = write_payload(tmp_path / "model.pt", marker)
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        params = world["params"]
        with tracking.run(params, "toy2d", "mmfp", 0, "model", "payload") as active:
            mlflow.log_artifact(str(bad), artifact_path="model")
        key = manifold_reuse_key(params, world["data"], 0)  # what reuse looks a manifold run up by
        with tracking.run(params, "toy2d", "manifold", 0, "manifold", manifold_hash(params, "toy2d", 0),
                          extra_tags={"reuse_key": key}):
            mlflow.log_artifact(str(bad), artifact_path="model")
        _newest_run_paths(world, capsys, tmp_path, marker, active.info.run_id)


def manifold_file_error(world, path: Path) -> str:
    """What ``mmfp train --manifold FILE`` says about FILE (its ``load_manifold_file``; the CLI itself is in
    the slow test below: its pre-flight checks create an MLflow store, ~10 s)."""
    from mmfp.errors import MMFPError
    from mmfp.pipeline.runner import load_manifold_file

    with pytest.raises(MMFPError) as info:
        load_manifold_file(world["params"], world["data"], 0, path)
    return str(info.value)


def test_payload_refused_as_manifold_file(world, capsys, tmp_path):
    marker = tmp_path / "MARKER"
    bad = write_payload(tmp_path / "manifold.pt", marker)
    assert "pickled code" in manifold_file_error(world, bad)
    rc, _, err = run_cli(capsys, "train-manifold", "--task", "toy2d", "--params", world["params_file"], "--no-progress",
                      "--out", bad)
    assert_one_line_error(rc, err, str(bad), "pickled code")
    assert not marker.exists()


@pytest.mark.slow
def test_payload_refused_by_train_manifold_flag(world, capsys, tmp_path):
    marker = tmp_path / "MARKER"
    bad = write_payload(tmp_path / "manifold.pt", marker)
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        rc, _, err = run_cli(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"],
                          "--no-progress", "--manifold", bad, "--out", tmp_path / "m.pt")
        assert_one_line_error(rc, err, str(bad), "pickled code")
        flip_bits(Path(world["manifold"]), tmp_path / "flipped.pt")
        rc, _, err = run_cli(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"],
                          "--no-progress", "--manifold", tmp_path / "flipped.pt")
        assert_one_line_error(rc, err, "checksum mismatch")
    assert not marker.exists() and not (tmp_path / "m.pt").exists()


def test_payload_classifier_cache_is_retrained_over(world, tmp_path):
    from mmfp.evaluation.classifiers import ClassifierConfig, load_or_train

    marker = tmp_path / "MARKER"
    path = write_payload(tmp_path / "scorer.pt", marker)
    cfg = ClassifierConfig(steps=5, n_test=20, hidden=(8,))
    clf, acc = load_or_train(world["data"], cfg, path)
    assert not marker.exists()
    assert set(acc) == set(world["data"].attribute_values)
    blob = torch.load(path, weights_only=True)  # a valid classifier file now
    assert blob["kind"] == "classifier"
    path.write_bytes(b"")  # empty, then truncated: retrained over too
    load_or_train(world["data"], cfg, path)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    load_or_train(world["data"], cfg, path)
    assert torch.load(path, weights_only=True)["kind"] == "classifier"


@pytest.mark.parametrize("kind", ["empty", "truncated", "text"])
def test_empty_or_truncated_checkpoint(world, capsys, tmp_path, kind):
    path = tmp_path / "m.pt"
    good = Path(world["model"]).read_bytes()
    path.write_bytes({"empty": b"", "truncated": good[: len(good) // 2], "text": b"not a checkpoint"}[kind])
    out = tmp_path / "s.npz"
    line = assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", path, "--out", out))[::2], str(path))
    assert {"empty": "is empty", "truncated": "truncated", "text": "not"}[kind] in line
    assert not out.exists()


def flip_bits(src: Path, dst: Path, n_bits: int = 20, seed: int = 0) -> None:
    """Flip ``n_bits`` random bits of the float32 weights and save the dict back, checksum untouched."""
    blob = torch.load(src, weights_only=True)
    gen = np.random.default_rng(seed)
    keys = [k for k, v in blob["state_dict"].items() if v.dtype == torch.float32 and v.numel() > 0]
    for _ in range(n_bits):
        key = keys[gen.integers(len(keys))]
        t = blob["state_dict"][key].clone()
        bits = t.reshape(-1).view(torch.int32)
        i, b = int(gen.integers(bits.numel())), int(gen.integers(31))
        bits[i] ^= 1 << b
        blob["state_dict"][key] = t
    torch.save(blob, dst)


def test_bit_flips_are_a_checksum_mismatch(world, capsys, tmp_path):
    bad = tmp_path / "flipped.pt"
    flip_bits(Path(world["model"]), bad)
    out = tmp_path / "s.npz"
    line = assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", bad, "--out", out))[::2])
    assert line == f"mmfp: error: checkpoint {bad} is corrupt: checksum mismatch; retrain or restore it"
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["flipped.pt"]
    # the metadata is covered too
    blob = torch.load(world["model"], weights_only=True)
    blob["meta"]["seed"] = 7
    torch.save(blob, bad)
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", bad))[::2], "checksum mismatch")
    flip_bits(Path(world["manifold"]), tmp_path / "manifold.pt")
    assert "checksum mismatch" in manifold_file_error(world, tmp_path / "manifold.pt")


def test_checkpoint_without_checksum_loads_with_a_warning(world, capsys, tmp_path):
    from mmfp.methods.checkpoint import add_checksum, read_blob

    old = tmp_path / "old.pt"
    blob = torch.load(world["model"], weights_only=True)
    del blob["checksum"]
    torch.save(blob, old)
    out = tmp_path / "s.npz"
    rc, _, err = run_cli(capsys, *sample_argv(world, "--checkpoint", old, "--out", out))
    assert rc == 0, err
    assert f"warning: checkpoint {old} has no checksum" in err and np.load(out)["trajectories"].shape == (5, 201, 2)
    add_checksum(old)
    assert read_blob(old)["checksum"].startswith("sha256:")
    rc, _, err = run_cli(capsys, *sample_argv(world, "--checkpoint", old))
    assert rc == 0 and "warning" not in err, err


def test_save_writes_a_checksum_that_verifies(world):
    from mmfp.methods.checkpoint import checkpoint_digest, load_checkpoint, read_blob

    blob = read_blob(world["model"])
    assert blob["checksum"] == checkpoint_digest(blob)
    again = load_checkpoint(world["model"])
    assert again.save(world["tmp"] / "again.pt") and read_blob(world["tmp"] / "again.pt")["checksum"] == blob["checksum"]


def _resave(src: Path, dst: Path, edit) -> Path:
    """A checkpoint edited by ``edit(blob)`` with a valid checksum (what another task's model would be)."""
    from mmfp.methods.checkpoint import checkpoint_digest

    blob = torch.load(src, weights_only=True)
    edit(blob)
    blob["checksum"] = checkpoint_digest(blob)
    torch.save(blob, dst)
    return dst


def test_checkpoint_of_another_task_is_refused(world, capsys, tmp_path):
    model = world["model"]
    rc, _, err = run_cli(capsys, "sample", "--task", "waving", "--method", "mmfp", "--params", world["params_file"],
                      "--text", TEXT, "--checkpoint", model, "--out", tmp_path / "s.npz")
    line = assert_one_line_error(rc, err)
    assert line == (f"mmfp: error: checkpoint {model} is a toy2d mmfp model (R2, T=201); --task waving needs R7, "
                    "T=720: pass a checkpoint trained on waving (mmfp train --task waving ...)")
    rc, _, err = run_cli(capsys, "sample", "--task", "toy2d", "--method", "ddpm", "--params", world["params_file"],
                      "--text", TEXT, "--checkpoint", model)
    assert_one_line_error(rc, err, "is a mmfp model, not ddpm", "--method mmfp")
    rc, _, err = run_cli(capsys, "evaluate", "--task", "pouring", "--method", "mmfp", "--params", world["params_file"],
                      "--checkpoint", model, "--no-mlflow", "--no-progress")
    assert_one_line_error(rc, err, "toy2d mmfp model (R2, T=201)", "--task pouring needs SE3, T=480")
    # same space and horizon, other configuration shape
    shape = _resave(model, tmp_path / "shape.pt", lambda b: b["spec"].update(q_shape=(3,)))
    rc, _, err = run_cli(capsys, *sample_argv(world, "--checkpoint", shape))
    assert_one_line_error(rc, err, "(R2, T=201, q_shape=(3,))", "needs R2, T=201, q_shape=(2,)")
    # a renamed task's model, and metadata that says another task or method
    other = _resave(model, tmp_path / "other.pt", lambda b: b["spec"].update(name="mytoy"))
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", other))[::2], "is a mytoy mmfp model")
    meta = _resave(model, tmp_path / "meta.pt", lambda b: b["meta"].update(task="waving"))
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", meta))[::2], "trained on task waving")
    meth = _resave(model, tmp_path / "meth.pt", lambda b: b["meta"].update(method="mmfp_noreg"))
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", meth))[::2], "trained as method mmfp_noreg")
    # a manifold of another task passed to train --manifold
    man = _resave(world["manifold"], tmp_path / "man.pt", lambda b: b["spec"].update(name="waving", space="R7", T=720,
                                                                                    q_shape=(7,)))
    assert "is a waving manifold model (R7, T=720); --task toy2d needs R2, T=201" in manifold_file_error(world, man)
    assert "is a mmfp checkpoint, not a motion manifold" in manifold_file_error(world, Path(model))
    assert not (tmp_path / "s.npz").exists()


def test_malformed_checkpoint_is_one_line(world, capsys, tmp_path):
    bad = _resave(world["model"], tmp_path / "bad.pt", lambda b: b["state_dict"].pop(next(iter(b["state_dict"]))))
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, "--checkpoint", bad))[::2], "does not rebuild")
    from mmfp.errors import MMFPError
    from mmfp.methods.checkpoint import load_checkpoint

    bad = _resave(world["model"], tmp_path / "bad2.pt", lambda b: b.update(method="nope"))
    with pytest.raises(MMFPError, match="does not rebuild: unknown method 'nope'"):
        load_checkpoint(bad)
