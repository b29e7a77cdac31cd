"""benchmarks/mmd_estimators.py: the floor of the biased MMD, the tables and the verdicts."""

from __future__ import annotations

import json

import pytest
import torch

from mmfp.config import REPO_ROOT
from mmfp.config.compose import load_params
from mmfp.evaluation.metrics import bandwidth, mmd2_estimates
from mmfp.tasks.registry import load

from _scripts import load_script


@pytest.fixture(scope="module")
def estimators():
    return load_script("mmd_estimators")


@pytest.fixture(scope="module")
def params():
    return load_params(REPO_ROOT / "params.yaml")


def test_floor_is_the_mean_biased_mmd_of_draws_of_the_reference(estimators, params):
    n = 20
    floor = estimators.floors("toy2d", params, n)["seen"]["level 1"]
    data = load("toy2d", params)
    ref = data.trajectories  # level 1: every demonstration
    h = bandwidth(ref, data.space)
    gen = torch.Generator().manual_seed(0)
    draws = torch.tensor([mmd2_estimates(ref[torch.randint(0, ref.shape[0], (n,), generator=gen)], ref, h,
                                         data.space) for _ in range(400)])
    biased, unbiased = draws[:, 0], draws[:, 1]
    assert abs(float(biased.mean()) - floor) < 3 * float(biased.std()) / 20
    assert abs(float(unbiased.mean())) < 3 * float(unbiased.std()) / 20
    assert floor > 0.01  # 1/20 of (1 - mean kernel): far from zero at level 1


def _blob(l1: float, l1u: float) -> dict:
    return {"robust_mmd": {"level 1": l1}, "robust_mmd_unbiased": {"level 1": l1u},
            "mmd": {"level 1": l1}, "mmd_unbiased": {"level 1": l1u}}


def test_tables_bold_the_lowest_mean_and_name_who_beats_mmfp(estimators):
    blobs = {"mmp": [_blob(0.003, 0.002), _blob(0.003, 0.002)], "mmfp": [_blob(0.006, 0.001), _blob(0.006, 0.001)]}
    floor = {"robust": {"level 1": 0.005}, "seen": {"level 1": 0.005}}
    lines = estimators.task_section("toy2d", blobs, floor, 100)
    rows = [line for line in lines if line.startswith("| mmp |") or line.startswith("| mmfp |")]
    assert rows[0] == "| mmp | **0.00300 ± 0.00000** | 0.00200 ± 0.00000 |"
    assert rows[1] == "| mmfp | 0.00600 ± 0.00000 | **0.00100 ± 0.00000** |"
    assert "MMFP: level 1 biased: not lowest (mmp); level 1 unbiased: lowest." in lines
    assert "| *floor* | 0.00500 | 0 |" in lines


def test_metrics_without_unbiased_values_show_a_dash_and_no_verdict(estimators):
    old = {"robust_mmd": {"level 1": 0.004}, "mmd": {"level 1": 0.004}}
    lines = estimators.task_section("toy2d", {"mmp": [old], "mmfp": [old]},
                                    {"robust": {"level 1": 0.005}}, 100)
    assert "| mmfp | 0.00400 ± 0.00000 | — |" in lines
    assert "MMFP: level 1 biased: not lowest (mmp)." in lines  # a tie is not lowest


def test_missing_metrics_is_one_line_and_a_nonzero_exit(estimators, tmp_path, monkeypatch, capsys):
    out = tmp_path / "report.md"
    monkeypatch.setattr("sys.argv", ["mmd_estimators.py", "--metrics-dir", str(tmp_path), "--task", "toy2d",
                                     "--out", str(out)])
    assert estimators.main() == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no metrics files" in err[0] and "mmfp repro" in err[0]
    assert not out.exists()


def test_report_is_written_from_metrics_files(estimators, tmp_path, monkeypatch):
    for method, value in (("mmp", 0.003), ("mmfp", 0.006)):
        folder = tmp_path / "toy2d" / method
        folder.mkdir(parents=True)
        blob = {"robust_mmd": {"level 1": value, "level 2": value}, "mmd": {"level 1": value, "level 2": value},
                "robust_mmd_unbiased": {"level 1": value / 3, "level 2": value / 3},
                "mmd_unbiased": {"level 1": value / 3, "level 2": value / 3}}
        (folder / "seed0.json").write_text(json.dumps(blob))
    out = tmp_path / "report.md"
    monkeypatch.setattr("sys.argv", ["mmd_estimators.py", "--metrics-dir", str(tmp_path), "--task", "toy2d",
                                     "--out", str(out)])
    assert estimators.main() == 0
    text = out.read_text()
    assert text.startswith("# Biased and sample-unbiased MMD") and "## toy2d" in text
    assert "| mmp | **0.00300 ± 0.00000** | **0.00100 ± 0.00000** |" in text
