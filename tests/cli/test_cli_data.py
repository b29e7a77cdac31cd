"""`mmfp data` commands: pictures, folders and clean errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from mmfp.cli import main


@pytest.mark.parametrize("task", ["toy2d", "pouring"])
def test_data_plot_writes_png(task, tmp_path):
    out = tmp_path / f"{task}.png"
    assert main(["data", "plot", "--task", task, "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_data_build_writes_folder(tmp_path):
    out = tmp_path / "toy2d"
    assert main(["data", "build", "--task", "toy2d", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"demos.npz", "texts.json", "demos.png"}


def test_unknown_task_exit_code_2(capsys, tmp_path):
    assert main(["data", "plot", "--task", "nope", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown task 'nope'" in err[0]


def test_bad_override_exit_code_2(capsys, tmp_path):
    assert main(["data", "plot", "--task", "toy2d", "--out", str(tmp_path / "x.png"), "--set", "tasks.toy2d.nokey=1"]) == 2
    assert "unknown params key" in capsys.readouterr().err


def test_console_script_installed():
    r = subprocess.run([sys.executable, "-m", "mmfp.cli", "data", "plot", "--task", "zzz", "--out", "x.png"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "unknown task" in r.stderr


def test_override_may_set_a_task_block_key_that_default_has():
    from mmfp.config import apply_overrides, load_params
    from mmfp.errors import MMFPError
    from mmfp.pipeline.runner import method_config

    params = load_params()
    params["manifold"].pop("waving", None)  # as in a params.yaml without a waving block
    params["methods"]["mmfp"]["waving"] = {"steps": 100}
    apply_overrides(params, ["manifold.waving.latent_dim=6"])  # creates the waving block
    apply_overrides(params, ["methods.mmfp.waving.text_dim=7"])  # adds a key to the existing block
    assert params["manifold"]["waving"] == {"latent_dim": 6}
    assert params["methods"]["mmfp"]["waving"] == {"steps": 100, "text_dim": 7}
    assert method_config(params, "mmfp", "waving").text_dim == 7
    assert method_config(params, "mmfp", "waving").gamma == params["methods"]["mmfp"]["default"]["gamma"]
    for bad in ("manifold.waving.latent_dims=6", "methods.mmfp.default.gama=1", "nosection.waving.x=1"):
        with pytest.raises(MMFPError, match="unknown params key"):
            apply_overrides(params, [bad])


def test_set_accepts_wildcards_and_profiles(tmp_path, capsys):
    storage = ["--storage", f"sqlite:///{tmp_path / 'o.db'}"]  # a command that only loads params
    assert main(["study", "list", *storage, "--set", "methods.*.*.steps=300", "--set", "profile=quick"]) == 0
    assert main(["study", "list", *storage, "--set", "methods.*.*.stepz=3"]) == 2
    assert "matches no section" in capsys.readouterr().err
