"""Interrupted commands: SIGTERM / SIGINT exit 143 / 130 with one line and leave the run KILLED; a killed training
resumes from its periodic resume file to the same bits as an uninterrupted run; orphaned RUNNING runs are reaped;
rejected configs and unwritable outputs fail before any run or training."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning as L
import pytest
import torch

from conftest import tiny_params_file
from mmfp.cli import main

TERM_LINE = "mmfp: terminated (SIGTERM); the run is marked KILLED, rerun the same command to resume"


def _runs(params_file, task="toy2d"):
    from mmfp.config import load_params
    from mmfp.pipeline import tracking

    p = load_params(params_file)
    mlflow = tracking.setup(p)
    exp = mlflow.get_experiment_by_name(tracking.experiment_name(p, task))
    if exp is None:
        return []
    return mlflow.search_runs([exp.experiment_id], order_by=["attributes.start_time ASC"], output_format="list")


def _state(path):
    from mmfp.methods.checkpoint import load_checkpoint

    return load_checkpoint(Path(path)).state_dict()


def _assert_equal_states(a, b):
    assert a.keys() == b.keys()
    diff = [k for k in a if not torch.equal(a[k], b[k])]
    assert not diff, f"weights differ: {diff}"


# ---- resume is bitwise ----------------------------------------------------------------------------------------


class _Stop(Exception):
    pass


class _StopAt(L.Callback):
    def __init__(self, step):
        self.step = step

    def on_train_batch_start(self, trainer, *args):
        if trainer.global_step == self.step:
            raise _Stop()


@pytest.mark.parametrize("every,stop", [(10, 25), pytest.param(7, 9, marks=pytest.mark.slow)])  # epoch end, mid-epoch
def test_resumed_training_is_bitwise_an_uninterrupted_one(tmp_path, every, stop):
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.pipeline.runner import fit_method
    from mmfp.pipeline.training import Resume, resume_info
    from mmfp.text.encoder import TextEncoder

    params = load_params(tiny_params_file(tmp_path, steps=2 * 20))
    data = tasks.load("toy2d", params)
    enc = TextEncoder.from_params(params)
    ref = fit_method(params, "ddpm", data, enc, 0, progress=False).state_dict()
    resume = Resume(tmp_path / "resume" / "ddpm.ckpt", every, {"run_id": "r1"})
    with pytest.raises(_Stop):
        fit_method(params, "ddpm", data, enc, 0, progress=False, callbacks=[_StopAt(stop)], resume=resume)
    assert resume_info(resume.path) == ((stop // every) * every, {"run_id": "r1"})
    blob = torch.load(resume.path, weights_only=True)  # plain tensors and containers only
    assert {"state_dict", "optimizer_states", "lr_schedulers", "loops", "mmfp"} <= set(blob)
    model = fit_method(params, "ddpm", data, enc, 0, progress=False, resume=resume)
    assert model.resumed_from_step == (stop // every) * every
    assert not resume.path.exists()  # removed once the training finished
    _assert_equal_states(ref, model.state_dict())


# ---- SIGTERM in-process: exit 143, one line, run KILLED, the rerun resumes -----------------------------------


def test_sigterm_during_training_exits_143_and_the_rerun_resumes(tmp_path, monkeypatch, capsys):
    from mmfp.pipeline import training

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    params = tiny_params_file(tmp_path, steps=40)
    base = ["train", "--task", "toy2d", "--method", "ddpm", "--params", str(params), "--no-progress"]
    original = training.ResumeCheckpoint.on_train_batch_start

    def sigterm_at_15(self, trainer, pl_module, batch, batch_idx):
        original(self, trainer, pl_module, batch, batch_idx)
        if trainer.global_step == 15:
            os.kill(os.getpid(), signal.SIGTERM)  # through Lightning's own SIGTERM handler, composed with ours
            time.sleep(5)  # the handler raises before this ends

    monkeypatch.setattr(training.ResumeCheckpoint, "on_train_batch_start", sigterm_at_15)
    before = signal.getsignal(signal.SIGTERM)
    out1 = tmp_path / "resumed.pt"
    rc = main(base + ["--out", str(out1), "--set", "training.checkpoint_every=10"])
    err = capsys.readouterr().err
    assert rc == 143
    assert err.strip().splitlines()[-1] == TERM_LINE and err.count("mmfp:") == 1, err
    assert signal.getsignal(signal.SIGTERM) is before  # main restores the handlers it replaced
    (killed,) = _runs(params)
    assert killed.info.status == "KILLED"
    assert killed.data.tags["mmfp.end_reason"] == "terminated by SIGTERM"
    assert killed.data.tags["pid"] == str(os.getpid()) and killed.data.tags["host"]
    resume_files = list((tmp_path / "artifacts" / "resume" / "toy2d").glob("ddpm-seed0-*.ckpt"))
    assert len(resume_files) == 1 and not out1.exists()

    monkeypatch.setattr(training.ResumeCheckpoint, "on_train_batch_start", original)
    rc = main(base + ["--out", str(out1), "--set", "training.checkpoint_every=10"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "resuming ddpm on toy2d seed 0 from step 10" in err
    runs = _runs(params)
    assert [r.info.status for r in runs] == ["KILLED", "FINISHED"]
    assert runs[1].data.tags["resumed_from_step"] == "10"
    assert runs[1].data.tags["resumed_from_run"] == killed.info.run_id
    assert not resume_files[0].exists()

    out2 = tmp_path / "uninterrupted.pt"
    rc = main(base + ["--out", str(out2), "--set", "training.checkpoint_every=0"])
    assert rc == 0, capsys.readouterr().err
    _assert_equal_states(_state(out1), _state(out2))


def test_sigint_exits_130_and_an_error_fails_the_run(tiny_params, monkeypatch, capsys):
    from mmfp.pipeline import runner

    argv = ["train", "--task", "toy2d", "--method", "ddpm", "--params", str(tiny_params), "--no-progress"]

    def fit_then_interrupt(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)

    monkeypatch.setattr(runner, "fit_method", fit_then_interrupt)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 130
    assert err.strip() == "mmfp: interrupted (SIGINT); the run is marked KILLED, rerun the same command to resume"

    def broken(*args, **kwargs):
        raise FloatingPointError("ddpm: non-finite training loss at step 3")

    monkeypatch.setattr(runner, "fit_method", broken)
    with pytest.raises(FloatingPointError):
        main(argv)
    killed, failed = _runs(tiny_params)
    assert killed.info.status == "KILLED" and killed.data.tags["mmfp.end_reason"] == "terminated by SIGINT"
    assert failed.info.status == "FAILED"
    assert failed.data.tags["mmfp.end_reason"] == "FloatingPointError: ddpm: non-finite training loss at step 3"


# ---- orphaned runs ------------------------------------------------------------------------------------------


def test_running_run_of_a_dead_process_is_marked_killed(tiny_params, monkeypatch):
    import socket

    from mmfp.config import load_params
    from mmfp.pipeline import tracking

    p = load_params(tiny_params)
    mlflow = tracking.setup(p)
    exp = tracking.experiment_id(p, "toy2d")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    client = mlflow.MlflowClient()
    host = socket.gethostname()
    orphan = client.create_run(exp, tags={"pid": str(dead.pid), "host": host, "stage": "model"}).info.run_id
    alive = client.create_run(exp, tags={"pid": str(os.getpid()), "host": host, "stage": "model"}).info.run_id
    other_host = client.create_run(exp, tags={"pid": str(dead.pid), "host": host + "-elsewhere"}).info.run_id
    detached = client.create_run(exp, tags={"pid": str(dead.pid), "host": host, tracking.DETACHED_TAG: "1"}).info.run_id
    tracking.find_runs(p, "toy2d", {"stage": "model"})  # any command that looks at the store reaps
    status = {r: client.get_run(r).info.status for r in (orphan, alive, other_host, detached)}
    assert status == {orphan: "KILLED", alive: "RUNNING", other_host: "RUNNING", detached: "RUNNING"}
    assert f"process {dead.pid} on {host} ended" in client.get_run(orphan).data.tags["mmfp.end_reason"]


# ---- rejected before any run --------------------------------------------------------------------------------


@pytest.mark.parametrize("method,override,needle", [
    ("mmfp", "methods.mmfp.default.lr=-1", "lr must be > 0"),
    pytest.param("mmfp", "manifold.toy2d.steps=0", "must be positive", marks=pytest.mark.slow),
    pytest.param("ddpm", "training.checkpoint_every=-5", "checkpoint_every", marks=pytest.mark.slow),
])
def test_rejected_config_leaves_no_run(tiny_params, capsys, method, override, needle):
    rc = main(["train", "--task", "toy2d", "--method", method, "--params", str(tiny_params), "--no-progress",
               "--set", override])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert _runs(tiny_params) == []


def test_unwritable_out_and_artifact_store_fail_before_training(tiny_params, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    argv = ["train", "--task", "toy2d", "--method", "ddpm", "--params", str(tiny_params), "--no-progress"]
    rc = main(argv + ["--out", str(blocker / "sub" / "model.pt")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "cannot write" in err, err
    rc = main(argv + ["--set", f"mlflow.artifact_root={blocker / 'store'}"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "artifact store" in err, err
    assert _runs(tiny_params) == []


@pytest.mark.slow
def test_failed_upload_keeps_out_and_is_one_line(tiny_params, tmp_path, capsys, monkeypatch):
    import mlflow

    def refuse(local_path, artifact_path=None, **kwargs):
        raise PermissionError(13, "Permission denied", str(artifact_path))

    monkeypatch.setattr(mlflow, "log_artifact", refuse)
    out = tmp_path / "models" / "ddpm.pt"
    rc = main(["train", "--task", "toy2d", "--method", "ddpm", "--params", str(tiny_params), "--no-progress",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"the model is saved at {out}" in err and "PermissionError" in err
    assert out.is_file() and _state(out)
    (run,) = _runs(tiny_params)
    assert run.info.status == "FAILED"


# ---- a real process: SIGTERM, exit 143, rerun resumes to the same bits -------------------------------------


def _cli(params, *args):
    return [sys.executable, "-m", "mmfp.cli", "train", "--task", "toy2d", "--method", "ddpm", "--params", str(params),
            "--no-progress", *args]


@pytest.mark.slow
def test_sigterm_to_a_training_process(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)  # mlflow.set_tracking_uri exports it
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    params = tiny_params_file(tmp_path, steps=1500)
    out1, out2 = tmp_path / "resumed.pt", tmp_path / "uninterrupted.pt"
    resume_dir = tmp_path / "artifacts" / "resume" / "toy2d"
    proc = subprocess.Popen(_cli(params, "--out", str(out1), "--set", "training.checkpoint_every=50"), cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not list(resume_dir.glob("*.ckpt")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines()[-1] == TERM_LINE, stderr
    assert stdout == "" and not out1.exists()
    runs = _runs(params)
    assert len(runs) == 1, [(r.info.status, r.data.tags) for r in runs]
    (killed,) = runs
    assert killed.info.status == "KILLED" and killed.data.tags["mmfp.end_reason"] == "terminated by SIGTERM"
    (resume_file,) = resume_dir.glob("*.ckpt")

    done = subprocess.run(_cli(params, "--out", str(out1), "--set", "training.checkpoint_every=50"), cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "mmfp: resuming ddpm on toy2d seed 0 from step" in done.stderr
    runs = _runs(params)
    assert [r.info.status for r in runs] == ["KILLED", "FINISHED"]
    assert int(runs[1].data.tags["resumed_from_step"]) >= 50 and not resume_file.exists()

    ref = subprocess.run(_cli(params, "--out", str(out2), "--set", "training.checkpoint_every=0"), cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr
    _assert_equal_states(_state(out1), _state(out2))
