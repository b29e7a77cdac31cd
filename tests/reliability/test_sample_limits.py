"""``mmfp sample -n`` is bounded: a request that would not fit in memory (or on disk) is refused at once with one
line and no file; otherwise samples are drawn in chunks streamed to the ``.npz``, giving MMFP's one-call samples
exactly; non-finite samples are never written."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import assert_one_line_error, run_cli, tiny_toy2d_mmfp

TEXT = "Go to the origin."




@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny trained toy2d MMFP (2 steps), saved; params of their own tmp folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        w = tiny_toy2d_mmfp(tmp_path_factory.mktemp("limits"))
        yield {**w, "model": w["checkpoint"]}


def sample_argv(world, n, *extra, checkpoint=None):
    return ["sample", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"], "--text", TEXT,
            "--checkpoint", checkpoint or world["model"], "-n", str(n), *extra]


def test_huge_n_is_refused_at_once(world, capsys, tmp_path):
    out = tmp_path / "s.npz"
    t0 = time.perf_counter()
    rc, _, err = run_cli(capsys, *sample_argv(world, 10**12, "--out", out))
    line = assert_one_line_error(rc, err, "-n 1000000000000:", "of trajectories", "lower -n")
    assert time.perf_counter() - t0 < 20, "refused only after sampling started"
    assert "TB" in line or "GB" in line
    assert list(tmp_path.iterdir()) == []


def test_n_that_does_not_fit_this_machine(world, capsys, tmp_path, monkeypatch):
    """-n 10000000 of toy2d is 16 GB of trajectories: refused on a machine with 8 GB available."""
    from mmfp.pipeline import inference

    monkeypatch.setattr(inference, "available_memory", lambda: 8 * 10**9)
    out = tmp_path / "s.npz"
    line = assert_one_line_error(*run_cli(capsys, *sample_argv(world, 10**7, "--out", out))[::2], "-n 10000000:")
    assert "16.1 GB of trajectories" in line and "50% of 8.0 GB available" in line
    assert not out.exists()
    # and the machine's own answer: psutil or /proc/meminfo
    assert inference.available_memory() == 8 * 10**9
    monkeypatch.undo()
    assert inference.available_memory() > 0


def test_full_disk_is_refused(world, capsys, tmp_path, monkeypatch):
    from collections import namedtuple

    from mmfp.pipeline import inference

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(inference.shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 10**5, 10**5))
    out = tmp_path / "s.npz"
    assert_one_line_error(*run_cli(capsys, *sample_argv(world, 1000, "--out", out))[::2], f"--out {out}:", "free")
    assert not out.exists()


def test_chunk_sizes():
    from mmfp.pipeline.inference import chunk_sizes, sampling_settings

    assert chunk_sizes(5, 32) == [5]
    assert chunk_sizes(100, 32) == [32, 32, 36]  # a remainder under 16 joins the chunk before
    assert chunk_sizes(120, 32) == [32, 32, 32, 24]
    assert sum(chunk_sizes(10**6 + 3, 4096)) == 10**6 + 3
    assert sampling_settings({"sampling": {"chunk_size": 20}}) == (32, 0.5)  # multiples of 16


@pytest.mark.parametrize("bad", ["0", "-3", "1.5", "abc"])
def test_bad_chunk_size_is_one_line(world, capsys, tmp_path, bad):
    out = tmp_path / "s.npz"
    rc, _, err = run_cli(capsys, *sample_argv(world, 10, "--out", out, "--set", f"sampling.chunk_size={bad}"))
    assert_one_line_error(rc, err, "sampling.chunk_size")
    assert not out.exists()


def test_chunked_equals_one_call(world, capsys, tmp_path):
    from mmfp.methods.checkpoint import load_checkpoint
    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.pipeline.inference import sample_text

    n, seed = 100, 3
    one = tmp_path / "one.npz"
    rc, out, err = run_cli(capsys, *sample_argv(world, n, "--seed", seed, "--out", one, "--set", "sampling.text_dtype=float32",
                                                "--set", "sampling.ode_dtype=float32"))
    assert rc == 0, err
    assert f"wrote {one} (({n}, 201, 2))" in out
    for chunk in (16, 32, 48):
        part = tmp_path / f"chunk{chunk}.npz"
        rc, out, err = run_cli(capsys, *sample_argv(world, n, "--seed", seed, "--out", part, "--set",
                                                 f"sampling.chunk_size={chunk}", "--set", "sampling.text_dtype=float32",
                                                 "--set", "sampling.ode_dtype=float32"))
        assert rc == 0, err
        assert np.array_equal(np.load(part)["trajectories"], np.load(one)["trajectories"]), chunk
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chunk16.npz", "chunk32.npz", "chunk48.npz", "one.npz"]
    # one call of the sampler itself, and of MMFP.sample (float tolerance: the fast path's fewer ops)
    from mmfp.text.encoder import TextEncoder

    model = load_checkpoint(world["model"]).attach_text_encoder(TextEncoder.from_params(world["params"]))  # as the CLI
    x = FastSampler(model, "float32").sample([TEXT], n, torch.Generator().manual_seed(seed))[0]
    assert np.array_equal(np.load(one)["trajectories"], x.numpy())
    ref = model.sample([TEXT], n, torch.Generator().manual_seed(seed))[0]
    torch.testing.assert_close(x, ref, rtol=1e-4, atol=1e-5)
    # in-memory (no --out): every sample is held, in chunks too
    params = dict(world["params"])
    params["sampling"] = {**params["sampling"], "chunk_size": 32, "text_dtype": "float32", "ode_dtype": "float32"}
    s = sample_text(params, "toy2d", "mmfp", TEXT, n, seed, checkpoint=Path(world["model"]))
    assert s.shape == (n, 201, 2) and torch.equal(s.trajectories, x)
    z = np.load(one)
    assert str(z["text"]) == TEXT and str(z["task"]) == "toy2d" and str(z["method"]) == "mmfp"


def _nan_checkpoint(world, path: Path) -> Path:
    from mmfp.methods.checkpoint import load_checkpoint

    model = load_checkpoint(world["model"])
    with torch.no_grad():
        last = [m for m in model.manifold.decoder.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.bias[0] = float("nan")
    return model.save(path)  # a valid checksum: the weights are as saved, they are just broken


def test_non_finite_samples_are_never_written(world, capsys, tmp_path):
    bad = _nan_checkpoint(world, world["tmp"] / "nan.pt")
    out, png = tmp_path / "s.npz", tmp_path / "s.png"
    rc, _, err = run_cli(capsys, *sample_argv(world, 40, "--out", out, "--plot", png, "--set", "sampling.chunk_size=16",
                                           checkpoint=bad))
    assert_one_line_error(rc, err, "non-finite samples", "first: sample 0", "nothing was written", "retrain it")
    assert list(tmp_path.iterdir()) == []
    res = tmp_path / "e.json"
    rc, _, err = run_cli(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"],
                      "--checkpoint", bad, "--no-progress", "--no-mlflow", "--out", res)
    assert_one_line_error(rc, err, "non-finite samples")
    assert not res.exists()
