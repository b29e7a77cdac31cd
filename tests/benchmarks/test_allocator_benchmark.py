"""benchmarks/allocator.py: the two environments it compares, and its report."""

from __future__ import annotations

from _scripts import load_script


def test_the_compared_environments_differ_only_in_the_allocator_settings(monkeypatch):
    al = load_script("allocator")
    from mmfp.pipeline.parallel import STAGE_ALLOCATOR_ENV

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")  # e.g. inherited from a Dask worker
    plain, stage = al.environment("glibc defaults"), al.environment("stage settings")
    assert not any(k.startswith("MALLOC_") for k in plain)
    assert {k: stage[k] for k in STAGE_ALLOCATOR_ENV} == STAGE_ALLOCATOR_ENV
    assert {k: v for k, v in stage.items() if k not in STAGE_ALLOCATOR_ENV} == plain


def test_the_report_gives_medians_and_the_ratio():
    al = load_script("allocator")
    runs = {"glibc defaults": [{"wall_s": w, "sys_s": 1.0, "minflt": 9e5} for w in (2.0, 4.0, 3.0)],
            "stage settings": [{"wall_s": w, "sys_s": 0.2, "minflt": 1e5} for w in (2.4, 1.5, 2.1)]}
    text = al.report({"rfm-sample": runs}, "python benchmarks/allocator.py")
    row = next(line for line in text.splitlines() if line.startswith("| pouring rfm sample"))
    assert "| 3.00 | 2.10 | 0.70 |" in row and "1.00 / 0.20" in row and "900000 / 100000" in row
