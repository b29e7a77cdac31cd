"""Unfamiliar sentences: ``mmfp sample`` warns about (and records) a text outside the training texts, and never
returns a motion the task rejects: each invalid one is drawn again, else the command fails and writes nothing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from helpers import assert_one_line_error, run_cli, tiny_toy2d_mmfp

TEXT = "Go to the origin."


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny trained toy2d MMFP (2 steps) with a fitted text support, saved."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        yield tiny_toy2d_mmfp(tmp_path_factory.mktemp("ood"))


def argv(world, n, *extra, checkpoint=None):
    return ["sample", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"], "--text", TEXT,
            "--checkpoint", checkpoint or world["checkpoint"], "-n", str(n), *extra]


def test_training_calibrates_a_support_that_holds_the_training_texts(world):
    model = world["model"]
    assert model.support.fitted and model.support.anchors.shape == (5, model.config.text_dim)
    scores = model.text_ood_score([s for s in ("Go to the origin.", "Go to the origin via the left passage.")])
    # a training text is its own anchor (up to float rounding: the net's rows can depend on the batch's size)
    assert torch.all(scores.abs() < 1e-5), scores


def test_far_text_warns_records_its_score_and_is_projected(world, capsys, tmp_path):
    from mmfp.methods.checkpoint import load_checkpoint

    model = load_checkpoint(world["checkpoint"])
    model.support.radius.fill_(1e-3)  # every text but the training ones is now out of distribution
    tight = model.save(tmp_path / "tight.pt")
    out = tmp_path / "s.npz"
    text = "Bake me a chocolate cake."
    rc, stdout, err = run_cli(capsys, "sample", "--task", "toy2d", "--method", "mmfp", "--params", world["params_file"],
                              "--text", text, "--checkpoint", tight, "-n", "8", "--out", out)
    assert rc == 0, err
    assert "mmfp: warning:" in err and "outside the training texts" in err and "moved back inside" in err
    assert "text OOD score" in stdout and "out of the training texts' region" in stdout
    z = np.load(out)
    assert float(z["ood_score"]) > 1.0
    tau = model.flow.h(model.attach_text_encoder(world["model"]._text_encoder).text_vectors([text]))
    assert (model.support.score(model.condition(tau)) <= 1.0 + 1e-2).all()  # what the flow is given (float32)


def test_invalid_motions_are_drawn_again(world, capsys, tmp_path, monkeypatch):
    """The task rejects the first 5 samples it sees once: they are replaced, and the rest kept as drawn."""
    from mmfp.tasks.toy2d import Toy2DTask

    calls = []

    def valid(self, data, x):
        calls.append(len(x))
        ok = np.ones(len(x), dtype=bool)
        if len(calls) == 1:
            ok[:5] = False
        return ok

    monkeypatch.setattr(Toy2DTask, "valid_motions", valid)
    out = tmp_path / "s.npz"
    rc, stdout, err = run_cli(capsys, *argv(world, 16, "--out", out, "--set", "sampling.max_redraws=3",
                                            "--set", "sampling.text_dtype=float32", "--set", "sampling.ode_dtype=float32"))
    assert rc == 0, err
    assert "5 invalid motion(s) were drawn again" in stdout and int(np.load(out)["redrawn"]) == 5
    assert calls == [16, 16]
    ref = tmp_path / "ref.npz"
    rc, _, err = run_cli(capsys, *argv(world, 16, "--out", ref, "--set", "sampling.max_redraws=0",
                                       "--set", "sampling.text_dtype=float32", "--set", "sampling.ode_dtype=float32"))
    a, b = np.load(out)["trajectories"], np.load(ref)["trajectories"]
    assert np.array_equal(a[5:], b[5:]) and not np.array_equal(a[:5], b[:5])


def test_motions_that_stay_invalid_fail_and_write_nothing(world, capsys, tmp_path, monkeypatch):
    from mmfp.tasks.toy2d import Toy2DTask

    monkeypatch.setattr(Toy2DTask, "valid_motions", lambda self, data, x: np.zeros(len(x), dtype=bool))
    out, png = tmp_path / "s.npz", tmp_path / "s.png"
    rc, _, err = run_cli(capsys, *argv(world, 16, "--out", out, "--plot", png, "--set", "sampling.max_redraws=2"))
    assert_one_line_error(rc, err, "16 of 16 motions", "toy2d rejects", "after 2 redraws", "nothing was written")
    assert list(tmp_path.iterdir()) == []


def test_task_validity_checks(world):
    from mmfp import tasks

    toy = tasks.load("toy2d", world["params"])
    assert toy.task.valid_motions(toy, toy.trajectories).all()  # every demo is a valid path
    wrong = toy.trajectories.clone()
    wrong[:, 100] = torch.tensor([0.45, 0.45])  # through an obstacle's centre
    assert not toy.task.valid_motions(toy, wrong).any()
    wave = tasks.load("waving", world["params"])
    assert wave.task.valid_motions(wave, wave.trajectories).all()
    past = wave.trajectories.clone()
    past[:, 10, 3] = 1.0  # joint 4's upper limit is about -0.07 rad
    assert not wave.task.valid_motions(wave, past).any()


def test_an_outlying_sentence_is_sent_to_the_training_text_its_encoder_vector_is_nearest(world):
    """support_anchor: text (the default) picks the anchor in encoder space, in MMFP.text_embedding and in the
    fast sampler alike; support_anchor: tau picks the nearest anchor in tau space."""
    import torch.nn.functional as F

    from mmfp.methods.checkpoint import load_checkpoint
    from mmfp.methods.fast_sampling import FastSampler

    model = load_checkpoint(world["checkpoint"])
    model.attach_text_encoder(world["model"]._text_encoder)
    support = model.support
    assert support.has_text_anchors and support.text_anchors.shape[0] == support.anchors.shape[0]
    support.radius.fill_(1e-3)  # every sentence but the training texts lies outside
    text = "Bake me a chocolate cake."
    c = model.text_vectors([text])
    tau = model.flow.h(c)
    by_tau = int(support.nearest(tau)[1])
    by_text = (by_tau + 1) % support.anchors.shape[0]  # another training text: nearest in encoder space
    support.text_anchors[by_text] = F.normalize(c, dim=-1)[0]
    assert int((F.normalize(c, dim=-1) @ support.text_anchors.T).argmax()) == by_text
    for rule, k in (("text", by_text), ("tau", by_tau)):
        model.config.support_anchor = rule
        cond = model.text_embedding([text])
        assert torch.linalg.norm(cond[0] - support.anchors[k]) <= support.radius * (1 + 1e-4), rule
        model.config.support_target = "anchor"  # the training text's own condition
        assert torch.equal(model.text_embedding([text])[0], support.anchors[k]), rule
        model.config.support_target = "boundary"
    model.config.support_anchor = "text"
    for target in ("boundary", "anchor"):  # the fast sampler follows either target
        model.config.support_target = target
        fast = FastSampler(model, text_dtype="float32", ode_dtype="float32")
        z_fast = fast.sample([text], 4, torch.Generator().manual_seed(0))
        z_ref = model.sample([text], 4, torch.Generator().manual_seed(0))
        assert torch.allclose(z_fast, z_ref, atol=1e-4), target
