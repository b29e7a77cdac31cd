"""Report tables from fixture metrics, and the same tables rebuilt from MLflow runs alone."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mmfp.cli import main
from mmfp import tasks
from mmfp.reporting.tables import CSV_HEADER, collect_from_files, summarise

ACC = {"style": 0.9, "direction": 0.8, "both": 0.7}


def _blob(method: str, seed: int, shift: float) -> dict:
    return {
        "task": "pouring", "method": method, "seed": seed, "run_id": "",
        "mmd": {"level 1": 0.1 + shift, "level 2": 0.2 + shift, "level 3": 0.3 + shift},
        "robust_mmd": {"level 1": 0.15 + shift, "level 2": 0.25 + shift, "level 3": 0.35 + shift},
        "accuracy": {k: v - shift for k, v in ACC.items()},
        "jerk": 1e-4, "sample_ms": 12.0, "ik_feasible": 0.5,
    }


@pytest.fixture()
def metrics_dir(tmp_path):
    d = tmp_path / "metrics"
    for method, base in (("mmfp", 0.0), ("mmp", 0.05)):
        for seed, s in ((0, 0.0), (1, 0.02)):
            f = d / "pouring" / method / f"seed{seed}.json"
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_text(json.dumps(_blob(method, seed, base + s)))
    return d


def test_summary_means_stds_and_paper(metrics_dir):
    df = collect_from_files(sorted(metrics_dir.glob("pouring/*/seed*.json")))
    s = summarise(df, tasks.get_task("pouring"))
    assert list(s.columns) == CSV_HEADER
    row = s[(s.method == "mmfp") & (s.metric == "mmd") & (s.column == "level 3")].iloc[0]
    assert row["mean"] == pytest.approx(0.31) and row["std"] == pytest.approx(0.01) and row["n_seeds"] == 2
    assert row["paper"] == pytest.approx(0.007)
    assert list(s.method.unique()) == ["mmp", "mmfp"]  # the paper's row order


def test_cli_writes_md_tex_csv_with_bold_best(metrics_dir, tmp_path, capsys):
    out = tmp_path / "tables"
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out)]) == 0
    csv = pd.read_csv(out / "pouring.csv")
    assert list(csv.columns) == CSV_HEADER
    md = (out / "pouring.md").read_text()
    mmfp_line = next(l for l in md.splitlines() if l.startswith("| MMFP "))
    assert "**0.110 ± 0.010**" in mmfp_line  # MMFP has the lowest level-1 MMD
    assert "(0.042)" in mmfp_line  # paper value beside it
    assert "\\textbf{" in (out / "pouring.tex").read_text()


def test_report_from_mlflow_matches_metrics(metrics_dir, tmp_path, tiny_params, capsys):
    from mmfp.config import load_params
    from mmfp.pipeline.evaluation_runs import log_evaluation

    params = load_params(tiny_params)
    for f in sorted(metrics_dir.glob("pouring/*/seed*.json")):
        blob = json.loads(f.read_text())
        log_evaluation(params, "pouring", blob["method"], "", blob)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(a)]) == 0
    assert main(["report", "--task", "pouring", "--from-mlflow", "--params", str(tiny_params), "--out", str(b)]) == 0
    fa, fb = pd.read_csv(a / "pouring.csv"), pd.read_csv(b / "pouring.csv")
    pd.testing.assert_frame_equal(fa, fb)
    assert (a / "pouring.md").read_text() == (b / "pouring.md").read_text()


def test_missing_metrics_is_a_clear_error(tmp_path, capsys):
    assert main(["report", "--task", "waving", "--metrics-dir", str(tmp_path)]) == 2
    assert "no metrics files" in capsys.readouterr().err


def test_keep_previous_carries_missing_methods_marked(metrics_dir, tmp_path, tiny_params, capsys):
    out = tmp_path / "tables"
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out)]) == 0
    for f in (metrics_dir / "pouring" / "mmp").glob("*.json"):
        f.unlink()  # a partial rebuild: only MMFP's metrics are here now
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out),
                 "--params", str(tiny_params), "--keep-previous"]) == 0
    csv = pd.read_csv(out / "pouring.csv")
    assert list(csv.columns) == CSV_HEADER and list(csv.method.unique()) == ["mmp", "mmfp"]
    assert csv[csv.method == "mmp"].carried.all() and not csv[csv.method == "mmfp"].carried.any()
    md = (out / "pouring.md").read_text()
    assert next(l for l in md.splitlines() if l.startswith("| MMP †")) and "† not rebuilt" in md
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out)]) == 0
    assert list(pd.read_csv(out / "pouring.csv").method.unique()) == ["mmfp"]  # without the flag: only what is here


def test_report_reads_only_the_pipelines_seeds(metrics_dir, tmp_path):
    out = tmp_path / "tables"
    stale = metrics_dir / "pouring" / "mmfp" / "seed7.json"  # e.g. left by an earlier params.yaml
    stale.write_text(json.dumps(_blob("mmfp", 7, 5.0)))
    args = ["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out)]
    assert main(args + ["--set", "seeds=[0, 1]"]) == 0
    csv = pd.read_csv(out / "pouring.csv")
    row = csv[(csv.method == "mmfp") & (csv.metric == "mmd") & (csv.column == "level 3")].iloc[0]
    assert row["n_seeds"] == 2 and row["mean"] == pytest.approx(0.31)
    assert main(args + ["--set", "seeds=[0]"]) == 0
    csv = pd.read_csv(out / "pouring.csv")
    assert set(csv[csv.method == "mmfp"]["n_seeds"]) == {1}


def test_robust_accuracy_columns_when_the_metrics_have_them(metrics_dir, tmp_path):
    """Blobs with robust_accuracy get 'robust acc.' columns (percent, best in bold); blobs without show '–'."""
    f = metrics_dir / "pouring" / "mmfp" / "seed0.json"
    blob = json.loads(f.read_text())
    blob["robust_accuracy"] = {"style": 0.95, "direction": 0.6, "both": 0.55}
    f.write_text(json.dumps(blob))
    out = tmp_path / "tables"
    assert main(["report", "--task", "pouring", "--metrics-dir", str(metrics_dir), "--out", str(out)]) == 0
    md = (out / "pouring.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| method"))
    assert "robust acc. style" in header and "robust acc. both" in header
    mmfp_line = next(line for line in md.splitlines() if line.startswith("| MMFP "))
    assert "**55.0 ± 0.0**" in mmfp_line
    mmp_line = next(line for line in md.splitlines() if line.startswith("| MMP "))
    assert mmp_line.count("–") >= 3
    csv = pd.read_csv(out / "pouring.csv")
    assert set(csv[csv.metric == "robust_accuracy"]["column"]) == {"style", "direction", "both"}


@pytest.mark.parametrize("name", ["toy2d", "pouring", "waving"])
def test_every_builtin_table_has_robust_mmd_per_level(name):
    """Each built-in task's table reports robust MMD at every text level, next to MMD and the robust accuracies."""
    from mmfp.reporting.tables import columns_of

    task = tasks.get_task(name)
    cols = columns_of(task)
    levels = [f"level {lv}" for lv in task.levels()]
    assert [c for m, c in cols if m == "robust_mmd"] == levels
    assert [c for m, c in cols if m == "mmd"] == levels
