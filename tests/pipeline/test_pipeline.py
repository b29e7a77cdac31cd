"""The DVC pipeline: its structure and lists, the code closures and resolved stage files behind its staleness
(fast), and the tiny profile end to end in a temporary copy (slow)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from mmfp.config import REPO_ROOT
from mmfp.pipeline import code_deps
from mmfp.pipeline.resolve import TASK_STAGES, check_pipeline, pipeline_models
from mmfp.reporting.tables import CSV_HEADER

DVC = str(Path(sys.executable).parent / "dvc")
SOURCES = ("mmfp", "baselines", "studies", "configs", "user_tasks")  # the resolve stage's deps


def _dvc_yaml() -> dict:
    return yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())


def _copy_sources(dst: Path, extra: tuple[str, ...] = ()) -> None:
    """The resolve stage's inputs (code folders, configs, params.yaml) and ``extra`` files, without caches."""
    for name in SOURCES:
        if (REPO_ROOT / name).is_dir():
            shutil.copytree(REPO_ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("params.yaml", *extra):
        (dst / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO_ROOT / name, dst / name)


# ---- dvc.yaml -----------------------------------------------------------------------------------------------
def test_stages_call_only_the_cli_and_declare_deps_and_outs():
    stages = _dvc_yaml()["stages"]
    for name, stage in stages.items():
        body = stage.get("do", stage)
        assert body["cmd"].strip().startswith("mmfp "), name
        assert body.get("deps"), name
        assert body.get("outs") or body.get("metrics") or body.get("plots"), name
        if name != "resolve":  # what a stage reads comes from its resolved file, not hand-listed keys or code
            assert "params" not in body, name
            assert any(str(d).startswith("artifacts/resolved/") for d in body["deps"]), name
            assert not any(str(d).endswith(".py") for d in body["deps"]), name
    assert stages["resolve"]["params"] == [{"params.yaml": None}]  # the whole file: `dvc exp run -S ...` works
    assert set(stages["resolve"]["deps"]) == set(SOURCES)


def test_matrices_follow_the_pipeline_lists():
    stages = _dvc_yaml()["stages"]
    for name in ("data", "embed", "classifier", "report", "figures"):
        assert stages[name]["foreach"] == "${pipeline.tasks}", name
    assert stages["manifold"]["matrix"] == {"task": "${pipeline.tasks}", "seed": "${seeds}"}
    for name, key in (("train", "models"), ("evaluate", "models"), ("train_latent", "latent_models"),
                      ("evaluate_latent", "latent_models")):
        assert stages[name]["matrix"] == {"model": f"${{pipeline.{key}}}", "seed": "${seeds}"}, name
    assert "--manifold" in stages["train_latent"]["cmd"] and "--manifold" not in stages["train"]["cmd"]


def test_dvc_lists_every_stage(tmp_path, params):
    """``dvc stage list`` parses dvc.yaml and names one stage per task, (task, seed) and (model, seed)."""
    for name in ("dvc.yaml", "params.yaml", ".dvc/config"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO_ROOT / name, tmp_path / name)
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    r = subprocess.run([DVC, "stage", "list", "--name-only"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    names = set(r.stdout.split())
    tasks_, seeds = params["pipeline"]["tasks"], params["seeds"]
    expected = {"resolve"} | {f"{s}@{t}" for s in ("data", "text_encoder", "embed", "classifier", "report", "figures")
                                  for t in tasks_}
    expected |= {f"manifold@{t}-{s}" for t in tasks_ for s in seeds}
    for m in pipeline_models(params):
        train, evaluate = ("train_latent", "evaluate_latent") if m.latent else ("train", "evaluate")
        expected |= {f"{train}@{m.key}-{s}" for s in seeds} | {f"{evaluate}@{m.key}-{s}" for s in seeds}
    assert names == expected
    assert "train@toy2d/ddpm-0" in names and "train_latent@pouring/mmfp-2" in names


# ---- the pipeline lists -------------------------------------------------------------------------------------
def test_pipeline_lists_name_registered_methods_in_the_right_list(params):
    from mmfp.methods.registry import get_method

    assert check_pipeline(params) == []
    models = pipeline_models(params)
    for m in models:
        assert get_method(m.method).needs_manifold == m.latent, m.key
    runs = {(m.task, m.method) for m in models}
    paper_rows = {("toy2d", m) for m in ("mmp_diffusion_ve", "mmp_diffusion_vp1", "mmp_diffusion_vp2", "mmfp")}
    paper_rows |= {(t, m) for t in ("pouring", "waving") for m in ("ddpm", "tcvae", "mmp", "mmfp_noreg", "mmfp")}
    assert paper_rows | {("pouring", "rfm"), ("waving", "fm")} <= runs


def test_check_pipeline_names_each_problem(params):
    bad = params.overlay({"pipeline.models": ["toy2d/mmfp", "pouring/fm", "toy2d/nosuch", "mars/ddpm", "ddpm"],
                          "pipeline.latent_models": ["waving/ddpm"]}, "test")
    problems = "\n".join(check_pipeline(bad))
    assert "toy2d/mmfp: mmfp needs a motion manifold; list it under pipeline.latent_models" in problems
    assert "waving/ddpm: ddpm does not need a motion manifold; list it under pipeline.models" in problems
    assert "pouring/fm: fm models euclidean trajectories, not SE3" in problems
    assert "unknown method 'nosuch'" in problems
    assert "task 'mars' is not in pipeline.tasks" in problems
    assert "write it as TASK/METHOD" in problems


def test_pipeline_check_command(capsys):
    from argparse import Namespace

    from mmfp.cli.pipeline import check

    assert check(Namespace(params=str(REPO_ROOT / "params.yaml"), overrides=[])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["tasks"] == ["toy2d", "pouring", "waving"] and out["models"] + out["latent_models"] == 20


# ---- code closures ------------------------------------------------------------------------------------------
def _rel(files) -> set[str]:
    return {Path(f).relative_to(REPO_ROOT).as_posix() for f in files}


def test_method_closure_includes_the_shared_modules_it_imports():
    from mmfp.methods.registry import method_module

    ddpm = _rel(code_deps.closure([method_module("ddpm")]))
    assert {"baselines/ddpm.py", "mmfp/methods/trajectory_space.py", "mmfp/core/nets.py", "mmfp/methods/base.py"} <= ddpm
    tcvae = _rel(code_deps.closure([method_module("tcvae")]))
    assert "mmfp/core/nets.py" in tcvae and "mmfp/methods/trajectory_space.py" not in tcvae
    mmfp = _rel(code_deps.closure([method_module("mmfp")]))
    assert {"mmfp/methods/manifold.py", "mmfp/methods/latent_flow.py"} <= mmfp


def test_closure_reads_lazy_relative_and_package_imports(tmp_path):
    pkg = tmp_path / "mmfp"
    (pkg / "cli").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "def f():\n    from mmfp.b import g  # lazy\n    return g\n",
        "b.py": "from . import c\nimport numpy\n",
        "c.py": "",
        "unused.py": "",
        "cli/__init__.py": "from mmfp.cli import one, two\n",  # imports every command module
        "cli/one.py": "from mmfp.cli.common import x\n\ndef h():\n    import mmfp.a\n",
        "cli/two.py": "import mmfp.unused\n",
        "cli/common.py": "x = 1\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    got = {p.relative_to(tmp_path).as_posix() for p in code_deps.closure(["mmfp.cli.one"], tmp_path)}
    # the command module's own closure; its package's __init__ as a file, not its siblings
    assert got == {"mmfp/__init__.py", "mmfp/cli/__init__.py", "mmfp/cli/one.py", "mmfp/cli/common.py",
                   "mmfp/a.py", "mmfp/b.py", "mmfp/c.py"}
    fp1 = code_deps.code_fingerprint(["mmfp.cli.one"], tmp_path)
    (pkg / "unused.py").write_text("# changed\n")
    assert code_deps.code_fingerprint(["mmfp.cli.one"], tmp_path) == fp1
    (pkg / "c.py").write_text("# changed\n")
    fp2 = code_deps.code_fingerprint(["mmfp.cli.one"], tmp_path)
    assert fp2["sha256"] != fp1["sha256"] and fp2["files"]["mmfp/c.py"] != fp1["files"]["mmfp/c.py"]


# ---- resolved stage files -----------------------------------------------------------------------------------
def _resolve(root: Path, overrides: list[str] | None = None) -> set[str]:
    """Run ``mmfp pipeline resolve`` (its handler, in this process) on the copy at ``root``; the files it changed."""
    from argparse import Namespace

    from mmfp.cli.pipeline import resolve

    out = root / "artifacts" / "resolved"

    def snapshot() -> dict[str, str]:
        return {p.relative_to(out).as_posix(): p.read_text() for p in out.glob("*/*.json")}

    before = snapshot()
    assert resolve(Namespace(params=str(root / "params.yaml"), overrides=overrides or [], out=str(out))) == 0
    after = snapshot()
    return {k for k in after if before.get(k) != after[k]}


def test_resolved_files_change_exactly_where_their_inputs_do(tmp_path, params):
    _copy_sources(tmp_path)
    first = _resolve(tmp_path)
    expected = {f"{t}/{s}.json" for t in params["pipeline"]["tasks"] for s in TASK_STAGES}
    expected |= {f"{m.key}.json" for m in pipeline_models(params)}
    assert first == expected
    blob = json.loads((tmp_path / "artifacts/resolved/toy2d/mmfp.json").read_text())
    assert blob["config"]["manifold"]["latent_dim"] == params["manifold"]["default"]["latent_dim"]
    assert "mmfp/methods/mmfp.py" in blob["code"]["files"] and "mmfp/cli/train.py" in blob["code"]["files"]
    assert _resolve(tmp_path) == set()  # deterministic: nothing rewritten
    # a shared module of the trajectory-space baselines (not imported by tcvae, mmp, the latent methods)
    with open(tmp_path / "mmfp/methods/trajectory_space.py", "a") as fh:
        fh.write("\n# a comment\n")
    changed = _resolve(tmp_path)
    assert {"toy2d/ddpm.json", "toy2d/fm.json", "pouring/ddpm.json", "pouring/rfm.json", "waving/fm.json"} <= changed
    assert not changed & {"toy2d/tcvae.json", "pouring/mmp.json", "waving/mmfp.json", "toy2d/data.json",
                          "pouring/evaluate.json", "toy2d/report.json"}
    # a params value: only the stages reading it
    assert _resolve(tmp_path, ["methods.ddpm.toy2d.lr=0.5"]) == {"toy2d/ddpm.json"}


def test_resolved_data_inputs_are_the_files_the_stage_reads_wherever_they_lie(tmp_path, monkeypatch):
    """The pouring data are read in place from ``$MMFP_POURING_DIR`` when it is set (a clone outside the project
    folder): the resolved file hashes that folder, under a name that does not depend on where it lies, and
    changes when a file in it does."""
    work = tmp_path / "work"
    work.mkdir()
    _copy_sources(work)
    for where in ("a", "b"):
        data = tmp_path / where / "pouring"
        data.mkdir(parents=True)
        (data / "pouring.npz").write_bytes(b"demonstrations")
        (data / "texts.json").write_text("[]")
    hashed = {}
    for where in ("a", "b"):
        monkeypatch.setenv("MMFP_POURING_DIR", str(tmp_path / where / "pouring"))
        _resolve(work)
        blob = json.loads((work / "artifacts/resolved/pouring/data.json").read_text())
        hashed[where] = {k: v for k, v in blob["inputs"].items() if k.startswith("external:")}
    assert set(hashed["a"]) == {"external:pouring/pouring.npz", "external:pouring/texts.json"}
    assert hashed["a"] == hashed["b"]  # the same data elsewhere: the same resolved file
    (tmp_path / "b" / "pouring" / "pouring.npz").write_bytes(b"other demonstrations")
    assert "pouring/data.json" in _resolve(work)


def test_dvc_status_reports_the_stages_a_code_change_makes_stale(tmp_path):
    """In a copy of the repository: record resolve and two train stages, change a module only one of the two
    methods imports, resolve again: ``dvc status`` names that train stage, not the other."""
    _copy_sources(tmp_path, ("dvc.yaml", ".dvc/config", ".dvcignore"))
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    _resolve(tmp_path)
    stale, fresh = "train@toy2d/ddpm-0", "train@toy2d/tcvae-0"
    (tmp_path / "data/toy2d").mkdir(parents=True)
    (tmp_path / "data/toy2d/demos.npz").write_text("stand-in")
    (tmp_path / "artifacts/text/toy2d").mkdir(parents=True)
    (tmp_path / "artifacts/text/toy2d/summary.json").write_text("{}")
    (tmp_path / "artifacts/text/toy2d/encoder").mkdir()
    (tmp_path / "artifacts/text/toy2d/encoder/encoder.json").write_text("{}")
    for method in ("ddpm", "tcvae"):
        (tmp_path / f"artifacts/models/toy2d/{method}").mkdir(parents=True)
        (tmp_path / f"artifacts/models/toy2d/{method}/seed0.pt").write_text(method)

    def status() -> dict:
        r = subprocess.run([DVC, "status", "--json", "resolve", stale, fresh], cwd=tmp_path, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout or "{}")

    r = subprocess.run([DVC, "commit", "-f", "-q", "resolve", stale, fresh], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    before = status()
    assert not {"resolve", stale, fresh} & set(before), before
    with open(tmp_path / "mmfp/methods/trajectory_space.py", "a") as fh:  # ddpm imports it, tcvae does not
        fh.write("\n# a comment\n")
    after = status()
    assert "resolve" in after  # its deps changed (it is rerun first, and cheaply)
    _resolve(tmp_path)
    after = status()
    assert stale in after and fresh not in after, after
    changed = {k: v for entry in after[stale] if isinstance(entry, dict) for k, v in entry.get("changed deps", {}).items()}
    assert changed == {"artifacts/resolved/toy2d/ddpm.json": "modified"}


# ---- end to end ---------------------------------------------------------------------------------------------
def _copy_repo(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO_ROOT,
                           capture_output=True, text=True, check=True).stdout.split("\n")
    for f in filter(None, files):
        src = REPO_ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


@pytest.mark.slow
def test_tiny_profile_end_to_end(tmp_path):
    """``dvc repro`` of the whole pipeline under the tiny profile (one seed) in a copy of the repository."""
    from conftest import tiny_params_file

    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_repo(repo)
    tiny = yaml.safe_load(tiny_params_file(tmp_path).read_text())
    tiny["seeds"] = [0]  # dvc.yaml's matrices read params.yaml itself
    (repo / "params.yaml").write_text(yaml.safe_dump(tiny, sort_keys=False))
    shutil.copytree(tmp_path / "configs", repo / "configs", dirs_exist_ok=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("MMFP_PROFILE", None)
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x"]):
        subprocess.run(cmd, cwd=repo, check=True, env=env)
    r = subprocess.run(["dvc", "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "Running stage 'train_latent@toy2d/mmfp-0'" in r.stdout and "Running stage 'evaluate@pouring/rfm-0'" in r.stdout
    for task in ("toy2d", "pouring", "waving"):
        csv = pd.read_csv(repo / "reports" / "tables" / f"{task}.csv")
        assert list(csv.columns) == CSV_HEADER and not csv["carried"].any()
        assert "mmfp" in set(csv["method"])
        assert (repo / "reports" / "tables" / f"{task}.md").read_text().startswith("Mean")
    # nothing changed: a second repro runs nothing
    r2 = subprocess.run(["dvc", "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0 and "Running stage" not in r2.stdout, r2.stdout[-2000:]
    # a comment in a module only the trajectory-space baselines import: resolve reruns, and only their stages
    with open(repo / "mmfp/methods/trajectory_space.py", "a") as fh:
        fh.write("\n# a comment\n")
    r3 = subprocess.run(["dvc", "repro", "resolve"], cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert r3.returncode == 0, r3.stderr
    st = subprocess.run(["dvc", "status", "--json"], cwd=repo, env=env, capture_output=True, text=True)
    stale = {s.split("@")[1].rsplit("-", 1)[0] for s in json.loads(st.stdout) if s.startswith("train@")}
    assert stale == {"toy2d/ddpm", "toy2d/fm", "pouring/ddpm", "pouring/rfm", "waving/ddpm", "waving/fm"}, st.stdout
    # tables from MLflow alone agree with the metrics-file tables
    out = tmp_path / "from_mlflow"
    r4 = subprocess.run(["mmfp", "report", "--task", "pouring", "--from-mlflow", "--out", str(out)], cwd=repo, env=env,
                        capture_output=True, text=True)
    assert r4.returncode == 0, r4.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "pouring.csv"), pd.read_csv(repo / "reports/tables/pouring.csv"))
