"""benchmarks/level1_mmd.py: level-1 texts scored with many samples, in chunks, against the floor."""

from __future__ import annotations

import pytest
import torch

from mmfp.config import REPO_ROOT
from mmfp.config.compose import load_params
from mmfp.core import noise
from mmfp.evaluation.protocol import protocol_texts
from mmfp.tasks.registry import load

from _scripts import load_script


@pytest.fixture(scope="module")
def level1():
    return load_script("level1_mmd")


@pytest.fixture(scope="module")
def toy2d():
    return load("toy2d", load_params(REPO_ROOT / "params.yaml"))


class DemoDraws:
    """A 'model' that draws the demonstrations themselves (the ideal sampler), with a call-size limit."""

    per_text_streams = True

    def __init__(self, demos: torch.Tensor, limit: int | None) -> None:
        self.demos, self.sample_batch_limit, self.calls = demos, limit, []

    def sample(self, texts, n, generator):
        self.calls.append(n)
        u = noise.randn((len(texts) * n, 1), generator)  # one draw per sample from the text's stream
        idx = (torch.special.ndtr(u[:, 0]) * len(self.demos)).long().clamp(max=len(self.demos) - 1)
        return self.demos[idx].reshape(len(texts), n, *self.demos.shape[1:])


def test_samples_come_in_calls_within_the_limit_and_repeat_with_the_seed(level1, toy2d):
    model = DemoDraws(toy2d.trajectories, limit=40)
    x = level1.sample_text(model, "Go to the origin.", 100, seed=7)
    assert x.shape == (100, *toy2d.trajectories.shape[1:]) and model.calls == [40, 40, 20]
    assert torch.equal(x, level1.sample_text(DemoDraws(toy2d.trajectories, limit=40), "Go to the origin.", 100, 7))
    assert not torch.equal(x, level1.sample_text(model, "Go to the origin.", 100, seed=8))


def test_draws_of_the_demonstrations_score_the_floor_and_zero(level1, toy2d):
    items = [it for it in protocol_texts(toy2d) if it.level == 1]  # reference: every demonstration
    n, repeats = 50, 40
    scores = [level1.score(DemoDraws(toy2d.trajectories, limit=None), toy2d, items, n, base_seed=s)
              for s in range(repeats)]
    biased = torch.tensor([v[0] for got in scores for v in got.values()])
    unbiased = torch.tensor([v[1] for got in scores for v in got.values()])
    assert set(scores[0]) == {"seen", "robust"}
    floor = level1.floor("toy2d", load_params(REPO_ROOT / "params.yaml"), n)
    se = float(biased.std()) / len(biased) ** 0.5
    assert abs(float(biased.mean()) - floor) < 4 * se and se < 0.25 * floor
    assert abs(float(unbiased.mean())) < 4 * float(unbiased.std()) / len(unbiased) ** 0.5
    assert float((biased - unbiased).mean()) == pytest.approx(floor, rel=0.1)


def test_table_bolds_the_lowest_mean_of_each_column(level1):
    rows = {"mmp": {"robust": [(0.003, 0.001)], "seen": [(0.002, 0.0005)]},
            "mmfp": {"robust": [(0.002, 0.002)], "seen": [(0.001, 0.0)]}}
    lines = level1.task_section("toy2d", rows, 1000, 0.0005, {"robust": 4, "seen": 1}, [0])
    assert "| mmp | 0.00300 ± 0.00000 | **0.00100 ± 0.00000** | 0.00200 ± 0.00000 | 0.00050 ± 0.00000 |" in lines
    assert ("| mmfp | **0.00200 ± 0.00000** | 0.00200 ± 0.00000 | **0.00100 ± 0.00000** | **0.00000 ± 0.00000** |"
            in lines)
    assert any("4 held-out paraphrases, 1 training text" in line for line in lines)


def test_a_workspace_without_models_gives_empty_rows_with_one_or_two_jobs(level1, tmp_path, capsys):
    import shutil

    shutil.copy(REPO_ROOT / "params.yaml", tmp_path / "params.yaml")
    shutil.copytree(REPO_ROOT / "configs", tmp_path / "configs")
    reports = []
    for jobs in (1, 2):
        out = tmp_path / f"report{jobs}.md"
        assert level1.main(["--workspace", str(tmp_path), "--task", "toy2d", "--method", "mmfp", "--seeds", "0", "1",
                            "-n", "10", "--jobs", str(jobs), "--out", str(out)]) == 0
        reports.append(out.read_text().split("\n## toy2d", 1)[1])
        if jobs == 1:  # (the workers of --jobs 2 write to the process's own stderr, which capsys does not see)
            assert "toy2d/mmfp seed 1: no model at seed1.pt, skipped" in capsys.readouterr().err
    assert reports[0] == reports[1] and "| mmfp |" not in reports[0] and "| method |" in reports[0]
