"""benchmarks/sample_spread.py: each sample's distance to the nearest matching demonstration, in gaps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mmfp.config import REPO_ROOT
from mmfp.config.compose import load_params
from mmfp.evaluation.protocol import protocol_texts
from mmfp.tasks.registry import load

from _scripts import load_script


@pytest.fixture(scope="module")
def spread():
    return load_script("sample_spread")


@pytest.fixture(scope="module")
def toy2d():
    return load("toy2d", load_params(REPO_ROOT / "params.yaml"))


class Replay:
    """A 'model' whose samples for a text are given trajectories (cycled), ignoring the noise."""

    def __init__(self, by_text: dict[str, torch.Tensor]) -> None:
        self.by_text = by_text

    def sample(self, texts, n, generator):
        x = self.by_text[texts[0]]
        return x[torch.arange(n) % len(x)][None]


def seen(data):
    return [it for it in protocol_texts(data) if it.group == "seen"]


def test_nearest_distance_is_the_protocol_distance_to_the_closest_demo(spread, toy2d):
    demos = toy2d.trajectories[:3]
    x = demos[[2, 0]] + 0.01
    d = spread.nearest_distance(x, demos, toy2d.space)
    expected = torch.cdist(x.flatten(1), demos.flatten(1)).min(1).values / toy2d.horizon ** 0.5
    assert torch.allclose(d, expected, atol=1e-6)
    assert torch.equal(spread.nearest_distance(demos, demos, toy2d.space), torch.zeros(3))


def test_the_demonstrations_themselves_are_never_astray(spread, toy2d):
    items = seen(toy2d)
    model = Replay({it.text: toy2d.trajectories[toy2d.demos_matching(it.attributes)] for it in items})
    got = spread.spread(model, toy2d, items, 10, base_seed=0, unit=spread.gap(toy2d))
    assert set(got) == {it.level for it in items}
    for d in got.values():
        assert spread.summarise(d) == (0.0, 0.0, 0.0)


def test_blends_of_two_requests_are_astray(spread, toy2d):
    """Halfway between a matching demonstration and another request's motion: about half a gap or more."""
    items = [it for it in seen(toy2d) if it.level == max(i.level for i in seen(toy2d))]
    by_text = {}
    for it in items:
        mine = toy2d.demos_matching(it.attributes)
        other = next(j for j in range(toy2d.n_demos) if j not in mine)
        by_text[it.text] = 0.5 * (toy2d.trajectories[mine[:1]] + toy2d.trajectories[other:other + 1])
    unit = spread.gap(toy2d)
    assert unit > 0
    d = spread.spread(Replay(by_text), toy2d, items, 4, base_seed=0, unit=unit)[items[0].level]
    med, p95, share = spread.summarise(d)
    assert share > 0.5 and med > spread.ASTRAY and p95 >= med


def test_table_rows_average_over_seeds(spread):
    rows = {"mmfp": [{1: (0.1, 0.3, 0.02), 2: (0.05, 0.2, 0.0)}, {1: (0.3, 0.5, 0.04), 2: (0.05, 0.2, 0.0)}]}
    lines = spread.task_section("pouring", rows, 0.0123, 100, {1: 2, 2: 4}, [0, 1])
    assert "| mmfp | 0.200 / 0.400; 3.0 % | 0.050 / 0.200; 0.0 % |" in lines
    assert any("level 1: 2, level 2: 4" in line and "Gap 0.0123" in line for line in lines)
    assert np.isclose(spread.summarise(np.array([0.0, 0.1, 0.3, 1.0]))[2], 0.5)
