"""``python -m mmfp.pipeline.dvc_repro``: DVC's ``repro`` with one ``dvc.lock`` write per run, the same lock file."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import yaml

GIT = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
DVC = [sys.executable, "-m", "dvc"]
BATCHED = [sys.executable, "-m", "mmfp.pipeline.dvc_repro"]


def _repo(path: Path, fail_at: str | None = None) -> Path:
    """A DVC repository with a chain a -> b -> c of shell stages (``fail_at``: that stage exits 1)."""
    path.mkdir()
    stages = {}
    for name, dep in (("a", None), ("b", "a.txt"), ("c", "b.txt")):
        cmd = "exit 1" if name == fail_at else (f"cat {dep} > {name}.txt && echo {name} >> {name}.txt" if dep
                                                else "echo a > a.txt")
        stages[name] = {"cmd": cmd, "outs": [f"{name}.txt"], **({"deps": [dep]} if dep else {})}
    (path / "dvc.yaml").write_text(yaml.safe_dump({"stages": stages}, sort_keys=False))
    subprocess.run([*GIT, "init", "-q"], cwd=path, check=True)
    subprocess.run([*DVC, "init", "-q"], cwd=path, check=True)
    subprocess.run([*DVC, "config", "core.analytics", "false"], cwd=path, check=True)
    return path


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    # the repository's own mmfp package, whatever the test's folder is
    env = {"PYTHONPATH": str(Path(__file__).resolve().parents[2]), "PATH": str(Path(sys.executable).parent)
           + ":/usr/bin:/bin"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)


def _lock_writes(out: str) -> int:
    """DVC says "Updating lock file" once per write of dvc.lock (a new one: "Generating ..." before it)."""
    return sum(line.startswith("Updating lock file") for line in out.splitlines())


def test_one_lock_write_for_the_whole_run_and_the_same_lock_file(tmp_path):
    serial, batched = _repo(tmp_path / "serial"), _repo(tmp_path / "batched")
    one = _run([*DVC, "repro"], serial)
    two = _run(BATCHED, batched)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert _lock_writes(one.stdout) == 3 and _lock_writes(two.stdout) == 1, (one.stdout, two.stdout)
    assert (batched / "dvc.lock").read_bytes() == (serial / "dvc.lock").read_bytes()
    assert (batched / "c.txt").read_text() == "a\nb\nc\n"
    # b and c restored from the run-cache in a copy without outputs or lock (a, with no deps, always runs)
    restored = tmp_path / "restored"
    shutil.copytree(batched, restored, ignore=shutil.ignore_patterns("*.txt", "dvc.lock"))
    again = _run([*BATCHED, "c"], restored)
    assert again.returncode == 0 and "Stage 'c' is cached - skipping run" in again.stdout, again.stdout
    assert (restored / "dvc.lock").read_bytes() == (serial / "dvc.lock").read_bytes()
    status = _run([*DVC, "status", "-q"], restored)
    assert status.returncode == 0, status.stdout


def test_a_failed_run_still_records_the_stages_that_finished(tmp_path):
    serial, batched = _repo(tmp_path / "serial", fail_at="c"), _repo(tmp_path / "batched", fail_at="c")
    one, two = _run([*DVC, "repro"], serial), _run(BATCHED, batched)
    assert one.returncode != 0 and two.returncode == one.returncode
    assert "failed to reproduce 'c'" in two.stderr
    assert (batched / "dvc.lock").read_bytes() == (serial / "dvc.lock").read_bytes()
    assert set(yaml.safe_load((batched / "dvc.lock").read_text())["stages"]) == {"a", "b"}
