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
