"""Generated training paraphrases: drawn from each built-in task's phrasebook per config, used in training beside
the hand-written ones, never held back as tuning validation texts, never equal to a held-out paraphrase."""

from __future__ import annotations

import pytest

from mmfp import tasks
from mmfp.config import Params
from mmfp.text.phrasebook import normalise


@pytest.fixture(scope="module", params=["toy2d", "pouring", "waving"])
def data(request, params):
    return tasks.load(request.param, params.overlay({f"tasks.{request.param}.generated_paraphrases": 30}, "test"))


def test_each_text_gets_the_configured_number_deterministically(data, params):
    assert set(data.paraphrases_generated) == {s.text for s in data.texts}
    assert all(len(ps) == 30 for ps in data.paraphrases_generated.values())
    again = tasks.load(data.name, params.overlay({f"tasks.{data.name}.generated_paraphrases": 30}, "test"))
    assert again.paraphrases_generated == data.paraphrases_generated
    other = tasks.load(data.name, params.overlay({f"tasks.{data.name}.generated_paraphrases": 30,
                                                 f"tasks.{data.name}.phrasebook_seed": 1}, "test"))
    assert other.paraphrases_generated != data.paraphrases_generated


def test_no_generated_sentence_is_a_training_text_or_held_out_paraphrase(data):
    taken = {normalise(s.text) for s in data.texts}
    taken |= {normalise(p) for ps in data.paraphrases_heldout.values() for p in ps}
    taken |= {normalise(p) for ps in data.paraphrases_train.values() for p in ps}
    generated = [normalise(p) for ps in data.paraphrases_generated.values() for p in ps]
    assert not taken & set(generated)


def test_training_uses_both_and_validation_splits_only_hand_written(data):
    from mmfp.tuning.objective import validation_split

    text = data.texts[0].text
    assert data.training_paraphrases(text) == data.paraphrases_train[text] + data.paraphrases_generated[text]
    train, val = validation_split(data, 0.34)
    assert train.paraphrases_generated == data.paraphrases_generated
    hand = {p for ps in data.paraphrases_train.values() for p in ps}
    assert {v.text for v in val} <= hand


def test_zero_turns_generation_off(params):
    off = tasks.load("toy2d", params.overlay({"tasks.toy2d.generated_paraphrases": 0}, "test"))
    assert off.paraphrases_generated == {}
    assert off.training_paraphrases(off.texts[0].text) == off.paraphrases_train[off.texts[0].text]


def test_text_batch_holds_every_training_paraphrase(params):
    from mmfp.pipeline.runner import text_batch

    data = tasks.load("toy2d", params.overlay({"tasks.toy2d.generated_paraphrases": 7}, "test"))

    class Encoder:
        dim = 4

        def encode(self, texts):
            import torch

            return torch.zeros(len(texts), 4)

    batch = text_batch(data, Encoder())
    n = sum(len(data.training_paraphrases(s.text)) for s in data.texts)
    assert batch["para_vecs"].shape == (n, 4) and int(batch["para_count"].sum()) == n
    assert isinstance(params, Params)
