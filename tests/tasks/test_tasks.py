"""Shapes, determinism, level rules and paraphrase sets of the three tasks."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mmfp import tasks
from mmfp.errors import MMFPError

EXPECTED = {"toy2d": (20, 201, 2), "pouring": (10, 480, 4, 4), "waving": (30, 720, 7)}
ATTR_VALUES = {
    "toy2d": {"passage": {"upper", "lower", "left", "right"}},
    "pouring": {"style": {"water", "wine"}, "direction": {"very left", "left", "middle", "right", "very right"}},
    "waving": {"direction": {"very left", "left", "front", "right", "very right"}, "style": {"very big", "big", "small"}},
}


@pytest.fixture(scope="module", params=list(EXPECTED))
def task(request, params):
    return tasks.load(request.param, params)


def test_shapes_and_dtypes(task):
    assert tuple(task.trajectories.shape) == EXPECTED[task.name]
    assert task.trajectories.dtype == torch.float32
    assert torch.isfinite(task.trajectories).all()
    assert len(task.attributes) == EXPECTED[task.name][0]


def test_attributes_use_the_documented_values(task):
    for a in task.attributes:
        assert set(a) == set(ATTR_VALUES[task.name])
        for k, v in a.items():
            assert v in ATTR_VALUES[task.name][k]


def test_level_rule_and_annotation_coverage(task):
    n_attr = len(ATTR_VALUES[task.name])
    for i, text, level in task.annotations:
        spec = task.text_spec(text)
        assert level == 1 + len(spec.attributes)
        assert all(task.attributes[i][k] == v for k, v in spec.attributes.items())
    levels = {lvl for _, _, lvl in task.annotations}
    assert levels == set(range(1, n_attr + 2))
    # level 1 texts annotate every demo; every demo has a text of every level
    for i in range(task.n_demos):
        assert {lvl for j, _, lvl in task.annotations if j == i} == levels


def test_paraphrases_disjoint_and_sufficient(task):
    train_texts = {s.text for s in task.texts}
    train_para = {p for ps in task.paraphrases_train.values() for p in ps}
    for s in task.texts:
        assert len(task.paraphrases_train[s.text]) >= 5
        assert len(task.paraphrases_heldout[s.text]) >= 3
    held = [p for ps in task.paraphrases_heldout.values() for p in ps]
    assert not (set(held) & (train_texts | train_para))
    assert len(held) == len(set(held))


@pytest.mark.parametrize("name", ["toy2d", "waving"])
def test_generated_tasks_deterministic_given_seed(params, name):
    a = tasks.load(name, params).trajectories
    b = tasks.load(name, params).trajectories
    assert torch.equal(a, b)
    other = copy.deepcopy(params)
    other["tasks"][name]["seed"] = 7
    c = tasks.load(name, other).trajectories
    assert not torch.allclose(a, c)


def test_unknown_task_is_a_clear_error(params):
    with pytest.raises(MMFPError, match="unknown task 'nope'"):
        tasks.load("nope", params)


def test_toy2d_demos_valid_and_take_their_passage(toy2d):
    geo = toy2d.meta["geometry"]
    x = toy2d.trajectories.numpy()
    assert geo.is_valid_path(x).all()
    assert list(geo.passage_of(x)) == [a["passage"] for a in toy2d.attributes]
    assert (geo.obstacle_distance(x) > 0).all()
    # natural variety: demos of one passage are not copies
    same = x[[a["passage"] == "upper" for a in toy2d.attributes]]
    assert np.abs(same[0] - same[1]).max() > 0.02
    # smooth: no step longer than a few times the mean step
    steps = np.linalg.norm(np.diff(x, axis=1), axis=-1)
    assert steps.max() < 5 * steps.mean()


def test_toy2d_geometric_checks_reject_bad_paths(toy2d):
    geo = toy2d.meta["geometry"]
    good = toy2d.trajectories.numpy()[0]
    through_obstacle = good.copy()
    through_obstacle[100] = geo.centers[0]
    assert not geo.is_valid_path(through_obstacle)
    wrong_goal = good + np.array([0.0, 0.0])
    wrong_goal[-1] = [0.5, 0.0]
    assert not geo.is_valid_path(wrong_goal)
    # a straight line along the x-axis from the far right enters through the right passage
    line = np.stack([np.linspace(0.95, 0, 50), np.zeros(50)], -1)
    assert geo.passage_of(line) == "right"
    line_up = np.stack([np.zeros(50), np.linspace(0.95, 0, 50)], -1)
    assert geo.passage_of(line_up) == "upper"


def test_pouring_rotations_and_levels(pouring):
    R = pouring.trajectories[..., :3, :3].double()
    err = (R.transpose(-1, -2) @ R - torch.eye(3, dtype=torch.float64)).abs().amax()
    assert err < 1e-4
    level3 = pouring.texts_of_level(3)
    assert len(level3) == 20
    assert len(pouring.texts_of_level(1)) == 2
    for s in level3:
        assert len(pouring.demos_matching(s.attributes)) == 1


def test_task_objects_answer_what_evaluation_and_reports_ask(params):
    expected = {"toy2d": (["path", "passage"], [1, 2], False, ()),
                "pouring": (["style", "direction", "both"], [1, 2, 3], True, ("ik_feasible",)),
                "waving": (["direction", "style", "both"], [1, 2, 3], True, ())}
    for name, (columns, levels, classifier, extra) in expected.items():
        task = tasks.get_task(name, params)
        assert task.name == name and task.accuracy_columns() == columns and task.levels() == levels
        assert task.uses_classifier is classifier
        assert tuple(k for k, _ in task.extra_columns) == extra
    assert tasks.task_names(params)[:3] == ["toy2d", "pouring", "waving"]


def test_loaded_data_knows_its_task_and_scorer(toy2d):
    scorer = toy2d.task.scorer(toy2d)
    hits = scorer.correct(toy2d.trajectories[:5], {"passage": toy2d.attributes[0]["passage"]})
    assert hits["path"].all() and hits["passage"].all()


def test_unknown_task_names_the_import_command(params):
    with pytest.raises(MMFPError, match="mmfp task import"):
        tasks.check_task_name("kitchen", params)
