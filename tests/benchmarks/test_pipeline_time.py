"""benchmarks/pipeline_time.py without running the pipeline: the seeds edit of the clone's params.yaml, and that
stopping the script stops everything the command started."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from mmfp.config import REPO_ROOT

from _scripts import load_script


def test_set_seeds_rewrites_only_the_seeds_line(tmp_path):
    pt = load_script("pipeline_time")
    text = (REPO_ROOT / "params.yaml").read_text()
    f = tmp_path / "params.yaml"
    f.write_text(text)
    pt.set_seeds(f, [0])
    new = f.read_text()
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines()) if a != b]
    assert len(changed) == 1 and changed[0][1] == "seeds: [0]"
    import yaml

    assert yaml.safe_load(new)["seeds"] == [0]
    f.write_text("tasks: [toy2d]\n")
    with pytest.raises(SystemExit, match="seeds"):
        pt.set_seeds(f, [0])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is gone for our purposes
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_stops_the_whole_command(tmp_path):
    """The command's own children (here a background sleep, like a stage worker) die with the script."""
    pidfile = tmp_path / "grandchild.pid"
    script = textwrap.dedent(f"""
        import importlib.util, sys
        spec = importlib.util.spec_from_file_location("pt", {str(REPO_ROOT / 'benchmarks' / 'pipeline_time.py')!r})
        pt = importlib.util.module_from_spec(spec); spec.loader.exec_module(pt)
        try:
            pt.run_command("sleep 300 & echo $! > {pidfile}; wait", {str(tmp_path)!r}, dict(__import__('os').environ))
        except KeyboardInterrupt:
            sys.exit(3)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 30
    while not (pidfile.exists() and pidfile.read_text().strip()) and time.time() < deadline:
        time.sleep(0.05)
    grandchild = int(pidfile.read_text())
    assert _alive(grandchild)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 3
    deadline = time.time() + 10
    while _alive(grandchild) and time.time() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


def test_stage_times_keep_names_and_times_but_not_the_clone_paths():
    pt = load_script("pipeline_time")
    record = {"wall_s": 9.0, "stages": [
        {"stage": "train@toy2d/fm-0", "host": "vm", "pid": 3, "wall_s": 12.345, "cpu_s": 11.04,
         "log": "CLONE/.dvc/tmp/mmfp-repro/r/logs/train.log", "log_tail": "ran"}]}
    out = pt.stage_times(record, "reports/benchmarks/pipeline.md")
    assert out == {"source": "reports/benchmarks/pipeline.md",
                   "stages": [{"stage": "train@toy2d/fm-0", "wall_s": 12.3, "cpu_s": 11.0}]}


def test_resume_command_drops_the_install_steps():
    pt = load_script("pipeline_time")
    readme = pt.readme_main_command(REPO_ROOT / "README.md")
    resumed = pt.resume_command(readme)
    assert resumed.endswith("mmfp repro") and "pip install" not in resumed and "-m venv" not in resumed
    assert ". .venv/bin/activate" in resumed
    with pytest.raises(SystemExit, match="resume command"):
        pt.resume_command("pip install -e .")


def _stage(name, started, wall, rc=0):
    return {"stage": name, "host": "vm", "pid": 1, "wall_s": wall, "cpu_s": wall, "returncode": rc, "log": "x",
            "started": started}


def test_a_resumed_run_reports_each_stage_from_the_part_that_computed_it(tmp_path):
    pt = load_script("pipeline_time")
    first = tmp_path / ".dvc" / "tmp" / "mmfp-repro" / "20261222-053641-aaaaaa"
    second = tmp_path / ".dvc" / "tmp" / "mmfp-repro" / "20261222-090000-bbbbbb"
    for folder, rows in ((first, [_stage("resolve", 1100.0, 5.0), _stage("train@t/fm-0", 1105.0, 600.0),
                                  _stage("train@t/fm-1", 1105.0, 300.0, rc=1)]),   # killed in the first part
                         (second, [_stage("train@t/fm-0", 9000.0, 2.0), _stage("train@t/fm-1", 9000.0, 500.0)])):
        folder.mkdir(parents=True)
        (folder / "stages.jsonl").write_text("".join(__import__("json").dumps(r) + "\n" for r in rows))
    parts = [{"started": 1000.0, "ended": 2000.0, "returncode": 143},   # 100 s of install, then stages
             {"started": 8990.0, "ended": 9510.0, "returncode": 0}]
    last = {"wall_s": 515.0, "final_dvc_repro_s": 9.0, "workers": 2, "scheduler": "local", "cpu_count": 2,
            "stages": []}
    record, total, install, note = pt.merge_parts(pt.stage_history(tmp_path), last, parts)
    assert total == pytest.approx(1000.0 + 520.0) and install == pytest.approx(100.0)
    assert [(r["stage"], r["wall_s"]) for r in record["stages"]] == [
        ("resolve", 5.0), ("train@t/fm-0", 600.0), ("train@t/fm-1", 500.0)]   # not the 2 s restore, not the kill
    assert record["wall_s"] == pytest.approx(total - install)
    assert "2 parts" in note and "restored 1 stage(s)" in note
    text = pt.report(record, total, install, "cmd", "python benchmarks/pipeline_time.py --resume x", False,
                     "0123456789abcdef", None, note)
    assert note in text and "train@t/fm-1" in text
    with pytest.raises(SystemExit, match="no end time"):
        pt.merge_parts(pt.stage_history(tmp_path), last, [parts[0], {**parts[1], "ended": None}])


def test_resume_refuses_a_folder_without_a_timing_record(tmp_path):
    pt = load_script("pipeline_time")
    with pytest.raises(SystemExit, match="pipeline-time.json"):
        pt.main(["--resume", str(tmp_path)])
    with pytest.raises(SystemExit, match="--resume"):
        pt.main(["--resume", str(tmp_path), "--quick"])


def test_a_stage_dvc_skipped_as_unchanged_did_not_run_its_command():
    pt = load_script("pipeline_time")
    tail = ("Stage 'train@w/ddpm-1' is cached - skipping run, checking out outputs\n\n"
            "Stage 'evaluate@w/ddpm-1' didn't change, skipping\nUse `dvc push` to send your updates to remote storage.")
    assert not pt.ran_command({"stage": "evaluate@w/ddpm-1", "log_tail": tail})
    assert not pt.ran_command({"stage": "train@w/ddpm-1", "log_tail": tail})  # restored from the run-cache
    assert pt.ran_command({"stage": "train@w/ddpm-2", "log_tail": tail})     # only its upstream stages skipped
    assert pt.ran_command({"stage": "evaluate@w/ddpm-1"})                   # no log tail recorded


def test_a_later_part_that_ran_a_skipped_stage_is_its_computing_run(tmp_path):
    pt = load_script("pipeline_time")
    skip = "Stage 'evaluate@t/fm-0' didn't change, skipping\n"
    first = tmp_path / ".dvc" / "tmp" / "mmfp-repro" / "20261222-053641-aaaaaa"
    second = tmp_path / ".dvc" / "tmp" / "mmfp-repro" / "20261222-090000-bbbbbb"
    for folder, rows in ((first, [{**_stage("evaluate@t/fm-0", 1100.0, 2.5), "log_tail": skip},
                                  {**_stage("evaluate@t/fm-1", 1100.0, 2.5), "log_tail": skip.replace("0", "1")}]),
                         (second, [_stage("evaluate@t/fm-0", 9000.0, 300.0)])):
        folder.mkdir(parents=True)
        (folder / "stages.jsonl").write_text("".join(__import__("json").dumps(r) + "\n" for r in rows))
    parts = [{"started": 1000.0, "ended": 1200.0, "returncode": 0},
             {"started": 8990.0, "ended": 9310.0, "returncode": 0, "from_scratch": True}]
    last = {"wall_s": 315.0, "final_dvc_repro_s": 9.0, "workers": 2, "scheduler": "local", "cpu_count": 2,
            "stages": []}
    record, total, install, note = pt.merge_parts(pt.stage_history(tmp_path), last, parts)
    assert [(r["stage"], r["wall_s"]) for r in record["stages"]] == [("evaluate@t/fm-1", 2.5), ("evaluate@t/fm-0", 300.0)]
    assert "restored 1 stage(s)" in note
    scratch = pt.scratch_note(parts)
    assert "Part(s) 2" in scratch and "--from-scratch" in scratch
    text = pt.report(record, total, install, "cmd", "python benchmarks/pipeline_time.py --resume x", False,
                     "0123456789abcdef", None, note + " " + scratch)
    assert "1 stage(s) did not run their command" in text and scratch in text


LOCK = """schema: '2.0'
stages:
  train:
    cmd: mmfp train
    deps:
    - path: artifacts/resolved/toy2d/ddpm.json
      md5: {dep}
    outs:
    - path: artifacts/models/toy2d/ddpm
      md5: {out}.dir
"""


def test_the_reproduction_check_names_the_outputs_that_differ_from_the_commit(tmp_path):
    pt = load_script("pipeline_time")

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "metrics").mkdir()
    (tmp_path / "dvc.lock").write_text(LOCK.format(dep="d1", out="o1"))
    (tmp_path / "metrics" / "a.json").write_text("{}\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "run")
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Reproduced**") and "other input hashes" not in out
    (tmp_path / "dvc.lock").unlink()                       # --from-scratch, then the run rewrites it identically
    (tmp_path / "dvc.lock").write_text(LOCK.format(dep="d1", out="o1"))
    assert pt.reproduction(tmp_path).startswith("**Reproduced**")
    (tmp_path / "dvc.lock").write_text(LOCK.format(dep="d2", out="o1"))  # an input resolved anew, the same model
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Reproduced**") and "1 stage(s) of `dvc.lock` record other input hashes" in out
    (tmp_path / "dvc.lock").write_text(LOCK.format(dep="d1", out="o2"))  # another model
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Not reproduced**: 1 stage(s) of `dvc.lock` have other output hashes: `train`")
    (tmp_path / "dvc.lock").write_text(LOCK.format(dep="d1", out="o1"))
    (tmp_path / "metrics" / "a.json").write_text('{"mmd": 1}\n')
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Not reproduced**: 1 file(s)") and "`metrics/a.json`" in out


TWO_STAGES = LOCK + """  evaluate:
    cmd: mmfp evaluate
    deps:
    - path: artifacts/models/toy2d/ddpm
      md5: {out}.dir
    outs:
    - path: metrics/a.json
      md5: {metric}
"""


def test_the_reproduction_check_tells_recomputed_stages_from_unreproduced_ones(tmp_path):
    """A commit that changed a stage's inputs after its dvc.lock was written: that stage and everything downstream
    compute other outputs, as intended; a stage whose recorded inputs are the same must give the same outputs."""
    pt = load_script("pipeline_time")

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "metrics").mkdir()
    (tmp_path / "dvc.lock").write_text(TWO_STAGES.format(dep="d1", out="o1", metric="m1"))
    (tmp_path / "metrics" / "a.json").write_text("{}\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "run")
    # the training code changed: a new model, so a new evaluation and metrics file
    (tmp_path / "dvc.lock").write_text(TWO_STAGES.format(dep="d2", out="o2", metric="m2"))
    (tmp_path / "metrics" / "a.json").write_text('{"mmd": 1}\n')
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Reproduced where the inputs are the commit's**: the 0 other stage(s)")
    assert "2 stage(s) read other inputs" in out and "`evaluate`, `train`" in out
    assert "the 1 file(s) of theirs that differ from the commit's: `metrics/a.json`" in out
    # the same inputs, another model: not reproduced, whatever changed downstream
    (tmp_path / "dvc.lock").write_text(TWO_STAGES.format(dep="d1", out="o2", metric="m2"))
    out = pt.reproduction(tmp_path)
    assert out.startswith("**Not reproduced**: 1 stage(s) of `dvc.lock` have other output hashes: `train`.")
    assert "Expected to differ: 1 stage(s) read other inputs" in out and "`evaluate`" in out


def test_from_scratch_is_refused_with_the_quick_check():
    pt = load_script("pipeline_time")
    with pytest.raises(SystemExit, match="--from-scratch"):
        pt.main(["--quick", "--from-scratch"])


def test_the_report_header_names_the_commit_that_was_measured():
    """A report on a clone names the clone's commit, not the checkout's HEAD the script was started from."""
    common = load_script("_common")
    measured = "0123456789abcdef0123456789abcdef01234567"
    assert f"commit `{measured[:12]}`" in common.header("t", "cmd", measured)
    assert f"commit `{measured[:12]}`" not in common.header("t", "cmd")
