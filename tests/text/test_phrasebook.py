"""The compositional paraphrase generator and the built-in phrasebooks (no model is loaded)."""

from __future__ import annotations

import json
import random
import re
from functools import lru_cache
from pathlib import Path

import pytest

from mmfp.errors import MMFPError
from mmfp.text.phrasebook import Phrasebook, normalise, seed_for, tidy

TEXT_DIR = Path(__file__).resolve().parents[2] / "mmfp" / "tasks" / "textdata"
TASKS = ("toy2d", "pouring", "waving")
N = 120


@lru_cache(maxsize=None)
def book(task: str) -> Phrasebook:
    return Phrasebook.from_file(TEXT_DIR / f"{task}.phrasebook.json")


@lru_cache(maxsize=None)
def entries(task: str) -> list[dict]:
    return json.loads((TEXT_DIR / f"{task}.json").read_text())["texts"]


@lru_cache(maxsize=None)
def taken(task: str) -> tuple[str, ...]:
    """What the task's loader excludes: training texts, hand-written and held-out paraphrases."""
    return tuple(x for e in entries(task) for x in [e["text"], *e["paraphrases_train"], *e["paraphrases_heldout"]])


CASES = [(task, i) for task in TASKS for i in range(len(entries(task)))]


def _id(case):
    return f"{case[0]}-{case[1]}"


@lru_cache(maxsize=None)
def drawn(task: str, i: int, base_seed: int = 0) -> tuple[str, ...]:
    e = entries(task)[i]
    return tuple(book(task).generate(e["attributes"], N, seed_for(task, e["text"], base_seed), exclude=taken(task)))


def words(text: str) -> str:
    return " " + " ".join(re.sub(r"[^0-9a-z]+", " ", text.casefold()).split()) + " "


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_generation_is_deterministic_distinct_and_seeded(case):
    task, i = case
    e = entries(task)[i]
    first = drawn(task, i)
    assert len(first) == N
    assert list(first) == book(task).generate(e["attributes"], N, seed_for(task, e["text"], 0), exclude=taken(task))
    assert len({normalise(s) for s in first}) == N
    assert drawn(task, i, base_seed=1) != first
    assert all(s == tidy(s) and "  " not in s and s.strip() for s in first)


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_no_sentence_is_a_training_text_or_heldout_paraphrase(case):
    task, i = case
    e = entries(task)[i]
    keys = {normalise(s) for s in drawn(task, i)}
    train = {normalise(x) for x in [e["text"], *e["paraphrases_train"]]}
    heldout = {normalise(p) for x in entries(task) for p in x["paraphrases_heldout"]}
    assert len(keys & train) == 0
    n_heldout = len(keys & heldout)  # a count only: the held-out wordings are not shown
    assert n_heldout == 0, f"{n_heldout} generated sentences equal a held-out paraphrase"


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_no_filler_of_another_value(case):
    """A 'left' sentence holds no 'right' or 'very left' phrase, a text naming no style no style phrase... A phrase of
    another value may only appear inside a phrase of the text's own value ('to the left' in 'all the way to the left')."""
    task, i = case
    b, attrs = book(task), entries(task)[i]["attributes"]
    for sentence in drawn(task, i):
        s = words(sentence)
        for attr, values in b.attributes.items():
            own = [words(p) for p in b.phrases(attr, attrs[attr])] if attr in attrs else []
            used = [q for q in own if q in s]
            for other in values:
                if other == attrs.get(attr):
                    continue
                for p in map(words, b.phrases(attr, other)):
                    assert p not in s or any(p in q for q in used), (
                        f"{task}: {sentence!r} for {attrs} holds {p.strip()!r} of {attr}={other!r}")


@pytest.mark.parametrize("task", TASKS)
def test_every_key_present_with_enough_variety(task):
    b = book(task)
    for e in entries(task):
        assert b.key_for(e["attributes"]) in b.templates
        assert b.count_combinations(e["attributes"]) >= 2000, (task, e["attributes"])
    used = {b.key_for(e["attributes"]) for e in entries(task)}
    assert used == set(b.templates), "a template key no training text uses"


def test_repeated_filler_weights_the_draw_but_counts_once():
    b = Phrasebook({"v": ["go", "go", "go", "head"]}, {}, {"": ["{v} home"]})
    assert b.count_combinations({}) == 2 and sorted(b.expand("{v}")) == ["go", "head"]
    rng = random.Random(0)
    assert sum(b.render("{v} home", {}, rng) == "Go home" for _ in range(400)) > 250


def test_count_and_expand_on_a_small_book():
    b = Phrasebook({"verb": ["go to", "head to"], "goal": ["the origin", "{where} centre"], "where": ["the", "the map"]},
                   {"side": {"left": ["left", "west"], "right": ["right"]}},
                   {"": ["{verb} {goal}."], "side": ["{verb} {goal} via the {side} gap.", "~{side} gap"]})
    assert b.count_combinations({}) == 2 * 3
    assert b.count_combinations({"side": "left"}) == 2 * 3 * 2 + 2
    assert sorted(b.expand("{goal}")) == ["the centre", "the map centre", "the origin"]
    assert b.phrases("side", "left") == ["left", "west"]
    out = b.generate({"side": "left"}, 100, seed=3)
    assert len(out) == 14  # the whole space, then it stops
    assert "west gap" in out and "Go to the map centre via the west gap." in out


def test_exclusion_and_normalisation():
    b = Phrasebook({"verb": ["go", "head", "move"]}, {}, {"": ["{verb} to the origin , please ."]})
    assert sorted(b.generate({}, 10, seed=0)) == ["Go to the origin, please.", "Head to the origin, please.",
                                                  "Move to the origin, please."]
    assert sorted(b.generate({}, 10, seed=0, exclude=["HEAD to the origin please", "go to the Origin, please!"])) == [
        "Move to the origin, please."]
    assert b.generate({}, 2, seed=5) == b.generate({}, 2, seed=5)


def test_tidy_and_case():
    assert tidy("  hello ,  world , .") == "hello, world."
    assert tidy(", go now ,") == "go now"
    b = Phrasebook({"x": ["", "ok,"], "y": ["water"]}, {}, {"": ["{x} Give me {y}. {x} thanks", "~Give Me {y} {x}"]})
    got = set(b.generate({}, 10, seed=1))
    assert got == {"Give me water. Thanks", "Give me water. Ok, thanks", "Ok, Give me water. Thanks",
                   "Ok, Give me water. Ok, thanks", "give me water", "give me water ok"}


def test_seed_for_is_stable():
    assert seed_for("toy2d", "Go to the origin.", 0) == 18065317155842721668
    assert seed_for("toy2d", "Go to the origin.", 1) != seed_for("toy2d", "Go to the origin.", 0)
    assert seed_for("pouring", "Go to the origin.", 0) != seed_for("toy2d", "Go to the origin.", 0)
    random.seed(0)  # the global generator plays no part
    assert book("toy2d").generate({}, 5, 9) == book("toy2d").generate({}, 5, 9)


GOOD = {"slots": {"verb": ["go to"]}, "attributes": {"side": {"left": ["left"], "right": ["right"]}},
        "templates": {"": ["{verb} the origin."], "side": ["{verb} the origin via the {side} gap."]}}


def _with(**changes):
    raw = json.loads(json.dumps(GOOD))
    for path, value in changes.items():
        *head, last = path.split("__")
        d = raw
        for k in head:
            d = d[k]
        if value is None:
            del d[last]
        else:
            d[last] = value
    return raw


@pytest.mark.parametrize("raw, message", [
    (_with(templates=None), "missing or non-object key 'templates'"),
    (_with(templates__side=["{verb} via the {sides} gap."]), "unknown slot 'sides'"),
    (_with(attributes__side__left=[]), "attribute 'side' value 'left' has no fillers"),
    (_with(slots__verb=["go to", 3]), "slot 'verb' has a non-string filler 3"),
    (_with(attributes__side__right=[None]), "attribute 'side' value 'right' has a non-string filler None"),
    (_with(templates__side=["{verb} the origin."]), "must name exactly the attributes"),
    (_with(templates__colour=["{verb} it."]), "template key 'colour'"),
    (_with(slots__verb=["go {verb}"]), "cycle"),
    (_with(slots__where=["the {side}"]), "not a generic slot"),
    (_with(attributes={"side name": {"left": ["left"]}}), "not an identifier"),
    ([], "top level must be an object"),
    ({**GOOD, "template": {}}, "unknown top-level key 'template'"),
], ids=lambda x: x if isinstance(x, str) else "")
def test_bad_files(tmp_path, raw, message):
    path = tmp_path / "bad.phrasebook.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(MMFPError, match=re.escape(message)) as err:
        Phrasebook.from_file(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_unreadable_file_and_unknown_value(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(MMFPError, match="cannot read phrasebook"):
        Phrasebook.from_file(path)
    with pytest.raises(MMFPError, match="no value 'up'"):
        book("toy2d").generate({"passage": "up"}, 3, 0)
    with pytest.raises(MMFPError, match="unknown attribute 'colour'"):
        book("toy2d").generate({"colour": "red"}, 3, 0)
