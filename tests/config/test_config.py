"""Composed params: layer order, wildcards, profiles, tuned layers, one-line errors, and `study best --apply`."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import pytest
import yaml

from mmfp.cli import main
from mmfp.config import (REPO_ROOT, Params, apply_overrides, from_mapping, get_value, load_params, merged_section,
                         params_hash, resolve_path)
from mmfp.errors import MMFPError

TASKS = ("toy2d", "pouring", "waving")
BASE = {
    "seeds": [0, 1, 2],
    "profile": "none",
    "evaluation": {"n_samples": 100},
    "manifold": {"default": {"steps": 3000, "latent_dim": 3}, "toy2d": {}},
    "methods": {
        "flow": {"default": {"steps": 8000, "lr": 1e-3, "velocity_hidden": [256]}, "waving": {"steps": 24000}},
        "vae": {"default": {"steps": 3000, "lr": 1e-3, "beta": 0.1}, "pouring": {"steps": 2000}},
    },
}


def _record(overrides: dict, study: str = "s") -> dict:
    return {"study": study, "trial": 3, "values": [0.5], "overrides": overrides}


def _project(tmp_path: Path, tuned: dict | None = None, profiles: dict | None = None, base: dict | None = None) -> Path:
    """A params.yaml with configs/tuned/*.yaml (records) and configs/profiles/*.yaml in tmp_path."""
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(base or BASE, sort_keys=False))
    for folder, files in (("tuned", tuned or {}), ("profiles", profiles or {})):
        (tmp_path / "configs" / folder).mkdir(parents=True, exist_ok=True)
        for name, body in files.items():
            text = body if isinstance(body, str) else yaml.safe_dump(body, sort_keys=False)
            (tmp_path / "configs" / folder / f"{name}.yaml").write_text(text)
    return tmp_path / "params.yaml"


@pytest.fixture(autouse=True)
def _no_profile_env(monkeypatch):
    monkeypatch.delenv("MMFP_PROFILE", raising=False)


def test_layers_apply_in_order_params_tuned_sorted_profile_set(tmp_path):
    path = _project(tmp_path,
                    tuned={"b-study": _record({"methods.flow.waving.lr": 2e-3, "manifold.pouring.latent_dim": 6}),
                           "a-study": _record({"methods.flow.waving.lr": 9e-3, "methods.vae.pouring.beta": 0.3})},
                    profiles={"fast": {"evaluation": {"n_samples": 20}, "methods": {"vae": {"pouring": {"beta": 0.4}}}}})
    p = load_params(path)
    assert get_value(p, "methods.flow.waving.lr") == 2e-3  # b after a (sorted)
    assert p["manifold"]["pouring"] == {"latent_dim": 6}  # a tuned file may create a task block
    assert get_value(p, "methods.vae.pouring.beta") == 0.3 and p["evaluation"]["n_samples"] == 100
    assert [f.name for f in p.layers] == ["params.yaml", "a-study.yaml", "b-study.yaml"]
    p = load_params(path, ["profile=fast", "evaluation.n_samples=7"])
    assert get_value(p, "methods.vae.pouring.beta") == 0.4 and p["evaluation"]["n_samples"] == 7
    assert p["profile"] == "fast" and p.layers[-1] == tmp_path / "configs" / "profiles" / "fast.yaml"
    assert (tmp_path / "params.yaml").read_text() == yaml.safe_dump(BASE, sort_keys=False)  # never written


def test_tuned_record_keys_listed_as_not_applied_are_skipped(tmp_path):
    record = _record({"methods.flow.waving.lr": 2e-3, "methods.flow.waving.width": 512})
    record["not_applied"] = {"methods.flow.waving.width": "width does not matter; 256 is three times cheaper"}
    p = load_params(_project(tmp_path, tuned={"a-study": record}))
    assert get_value(p, "methods.flow.waving.lr") == 2e-3
    assert "width" not in p["methods"]["flow"].get("waving", {})
    for bad, message in (({"methods.flow.waving.steps": "x"}, "does not have"),
                         ({"methods.flow.waving.width": ""}, "reason"), (["methods.flow.waving.width"], "reason")):
        record["not_applied"] = bad
        path = _project(tmp_path, tuned={"a-study": record})
        with pytest.raises(MMFPError, match=message):
            load_params(path)


def test_params_is_a_plain_tree_with_root_and_layers(tmp_path):
    p = load_params(_project(tmp_path))
    assert not [k for k in p if k.startswith("_")]
    assert p.root == tmp_path.resolve() and resolve_path(p, "data/x") == tmp_path.resolve() / "data" / "x"
    for q in (copy.deepcopy(p), pickle.loads(pickle.dumps(p))):
        assert q == p and q.root == p.root and q.layers == p.layers
    assert params_hash(p["methods"]) == params_hash(BASE["methods"])
    assert type(p.to_dict()) is dict and yaml.safe_dump(p.to_dict())


def test_wildcard_wins_over_task_blocks_of_earlier_layers_and_loses_to_later_ones(tmp_path):
    path = _project(tmp_path, tuned={"t": _record({"methods.vae.waving.steps": 9000})},
                    profiles={"quick": {"manifold": {"*": {"steps": 30}},
                                        "methods": {"*": {"*": {"steps": 300, "velocity_hidden": [8]}}}}})
    p = load_params(path, ["profile=quick"])
    for m in ("flow", "vae"):
        assert {t: merged_section(p, "methods", m, t)["steps"] for t in TASKS} == dict.fromkeys(TASKS, 300)
    assert {t: merged_section(p, "manifold", None, t)["steps"] for t in TASKS} == dict.fromkeys(TASKS, 30)
    assert merged_section(p, "methods", "flow", "waving")["velocity_hidden"] == [8]
    assert "velocity_hidden" not in merged_section(p, "methods", "vae", "waving")  # only where the default has it
    p = load_params(path, ["profile=quick", "methods.flow.waving.steps=50"])  # a later layer wins over "*"
    assert merged_section(p, "methods", "flow", "waving")["steps"] == 50
    assert merged_section(p, "methods", "flow", "pouring")["steps"] == 300
    p = load_params(path, ["methods.*.default.lr=0.5"])  # default blocks only: task blocks keep theirs
    assert merged_section(p, "methods", "vae", "toy2d")["lr"] == 0.5


def test_within_a_layer_the_more_specific_key_wins_whatever_the_order():
    tree = copy.deepcopy(BASE)
    apply_overrides(tree, {"methods": {"flow": {"waving": {"steps": 600}}, "*": {"*": {"steps": 300}}}}, "test")
    assert merged_section(tree, "methods", "flow", "waving")["steps"] == 600
    assert merged_section(tree, "methods", "vae", "pouring")["steps"] == 300


def test_profile_from_params_key_env_or_set(tmp_path, monkeypatch):
    base = {**BASE, "profile": "a"}
    path = _project(tmp_path, base=base, profiles={"a": {"seeds": [0]}, "b": {"seeds": [1]}})
    assert load_params(path)["seeds"] == [0]
    monkeypatch.setenv("MMFP_PROFILE", "b")
    assert load_params(path)["seeds"] == [1] and load_params(path)["profile"] == "b"
    assert load_params(path, ["profile=none"])["seeds"] == [0, 1, 2]
    assert load_params(path, ["profile=a"])["seeds"] == [0]


def test_repository_params_yaml_has_a_real_profile_key():
    """`dvc exp run -S profile=quick` edits a real params.yaml key."""
    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    assert raw["profile"] == "none"
    assert load_params(REPO_ROOT / "params.yaml", ["profile=quick"])["profile"] == "quick"


@pytest.mark.parametrize("case,needle", [
    ("unknown-set", "unknown params key 'methods.flow.waving.stepz' (--set)"),
    ("unknown-tuned", "unknown params key 'methods.flow.pouring.lrr' (configs/tuned/t.yaml)"),
    ("wildcard-nothing", "unknown params key 'methods.*.*.nope' (configs/profiles/p.yaml); matches no section"),
    ("bad-yaml", "configs/profiles/p.yaml: not valid YAML at line 3"),
    ("not-a-record", "configs/tuned/t.yaml: a tuned file is a study's best-trial record"),
    ("unknown-profile", "unknown profile 'zzz'"),
    ("profile-in-layer", "configs/profiles/p.yaml: a layer cannot choose the profile"),
    ("bad-set", "bad override 'steps' (--set): expected key=value"),
    ("value-not-section", "unknown params key 'manifold.default.steps.x' (--set)"),
])
def test_errors_are_one_line_and_name_the_file_and_key(tmp_path, case, needle):
    tuned, profiles, sets = {}, {}, ["profile=p"]
    if case == "unknown-set":
        sets = ["methods.flow.waving.stepz=1"]
    elif case == "unknown-tuned":
        tuned = {"t": _record({"methods.flow.pouring.lrr": 1})}
    elif case == "wildcard-nothing":
        profiles = {"p": {"methods": {"*": {"*": {"nope": 1}}}}}
    elif case == "bad-yaml":
        profiles = {"p": "seeds: [0]\nmethods: {flow: [\n"}
    elif case == "not-a-record":
        tuned = {"t": {"methods": {"flow": {"waving": {"lr": 1}}}}}
    elif case == "unknown-profile":
        sets = ["profile=zzz"]
    elif case == "profile-in-layer":
        profiles = {"p": {"profile": "q"}}
    elif case == "bad-set":
        sets = ["steps"]
    elif case == "value-not-section":
        sets = ["manifold.default.steps.x=1"]
    path = _project(tmp_path, tuned=tuned, profiles=profiles)
    with pytest.raises(MMFPError) as exc:
        load_params(path, sets)
    assert needle in str(exc.value) and len(str(exc.value).splitlines()) == 1, str(exc.value)


def test_cli_errors_for_layers_are_one_line(tmp_path, capsys):
    path = _project(tmp_path, profiles={"p": "methods: {flow: [\n"})
    assert main(["data", "plot", "--task", "toy2d", "--out", str(tmp_path / "x.png"), "--params", str(path),
                 "--set", "profile=p"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "configs/profiles/p.yaml: not valid YAML" in err[0]


def test_repository_tuned_layers_are_the_applied_studies(params):
    tuned = REPO_ROOT / "configs" / "tuned"
    applied = {"mmfp-pouring", "mmfp-waving", "rfm-pouring", "tcvae-pouring", "tcvae-waving", "mmp-toy2d",
               "mmp-pouring", "mmp-waving", "ddpm-toy2d", "ddpm-waving", "fm-toy2d", "fm-waving"}
    assert {f.stem for f in tuned.glob("*.yaml")} == applied  # not ddpm-pouring, tcvae-toy2d, mmfp-toy2d
    assert [f.name for f in params.layers] == ["params.yaml"] + sorted(f"{s}.yaml" for s in applied)
    for name in applied:
        record = yaml.safe_load((tuned / f"{name}.yaml").read_text())
        skipped = record.pop("not_applied", {})  # keys kept on record but not applied, each with its reason
        assert record == yaml.safe_load((REPO_ROOT / "studies" / "best" / f"{name}.yaml").read_text())
        for key, value in record["overrides"].items():
            assert (get_value(params, key) == value) != (key in skipped), key
    assert merged_section(params, "methods", "mmfp", "waving")["velocity_hidden"] == [256, 256, 256]
    assert merged_section(params, "manifold", None, "pouring")["latent_dim"] == 6
    assert merged_section(params, "methods", "mmfp", "waving")["steps"] == 24000  # hand-set, in params.yaml


def _steps(p) -> dict[str, int]:
    out = {f"manifold.{t}": merged_section(p, "manifold", None, t)["steps"] for t in TASKS}
    for m in p["methods"]:
        out.update({f"methods.{m}.{t}": merged_section(p, "methods", m, t)["steps"] for t in TASKS})
    return out


def test_quick_profile_caps_every_budget_including_tuned_task_blocks(tmp_path):
    import shutil

    shutil.copy(REPO_ROOT / "params.yaml", tmp_path / "params.yaml")
    shutil.copytree(REPO_ROOT / "configs", tmp_path / "configs")
    # a tuned layer that sets task-block budgets, as a study over steps would
    (tmp_path / "configs" / "tuned" / "zz-steps.yaml").write_text(yaml.safe_dump(_record(
        {"methods.mmfp.waving.steps": 50000, "methods.ddpm.pouring.steps": 9000, "manifold.waving.steps": 7000})))
    full = load_params(tmp_path / "params.yaml")
    assert max(_steps(full).values()) == 50000
    quick_layer = yaml.safe_load((REPO_ROOT / "configs" / "profiles" / "quick.yaml").read_text())
    budget = quick_layer["methods"]["*"]["*"]["steps"]
    for how in (["profile=quick"], None):
        if how is None:
            (tmp_path / "params.yaml").write_text((REPO_ROOT / "params.yaml").read_text().replace(
                "\nprofile: none", "\nprofile: quick"))  # what `dvc exp run -S profile=quick` does
        p = load_params(tmp_path / "params.yaml", how)
        steps = _steps(p)
        assert steps.keys() == _steps(full).keys() and max(steps.values()) <= budget, steps
        assert p["seeds"] == [0] and p["evaluation"]["classifier"]["steps"] <= budget
        assert p["evaluation"]["n_samples"] < full["evaluation"]["n_samples"]


def test_quick_check_writes_the_profile_and_its_seeds_into_its_params():
    """dvc.yaml's matrices read ``seeds`` from params.yaml itself, so the quick workspace's params.yaml gets the
    profile's top-level values as well as ``profile: quick``."""
    import yaml

    from mmfp.config import profile_flags
    from mmfp.pipeline.quick import QUICK_PROFILE, quick_params

    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    flags = profile_flags(load_params(REPO_ROOT / "params.yaml"), QUICK_PROFILE)
    assert flags == ["profile=quick", "seeds=[0]"]
    quick = quick_params(raw, flags)
    assert quick["profile"] == "quick" and quick["seeds"] == [0]
    assert raw["profile"] == "none" and raw["seeds"] == [0, 1, 2]  # the repository's params are not modified


def test_tiny_fixture_is_the_tiny_profile(tiny):
    assert tiny["profile"] == "tiny" and tiny.layers[-1].name == "tiny.yaml"
    assert max(_steps(tiny).values()) == 30
    assert merged_section(tiny, "methods", "mmfp", "waving")["velocity_hidden"] == [32, 32]
    assert merged_section(tiny, "methods", "ddpm", "waving")["hidden"] == [32, 32]
    assert Path(tiny["tasks"]["pouring"]["data_dir"]).is_absolute()


def test_study_best_apply_writes_configs_tuned_and_leaves_params_yaml_alone(tiny_params, tmp_path, capsys):
    import optuna

    from mmfp.tuning.definitions import StudyDefinition, register_study
    from mmfp.tuning.space import Float, SearchSpace

    space = SearchSpace({"gamma": Float(0.1, 1.0, log=True)}, {"methods.mmfp.toy2d.gamma": "gamma"})
    register_study(StudyDefinition(name="test-apply", task="toy2d", method="mmfp", space=space))
    url = f"sqlite:///{tmp_path / 'o.db'}"
    study = optuna.create_study(study_name="test-apply", storage=url)
    dist = {"gamma": optuna.distributions.FloatDistribution(0.1, 1.0, log=True)}
    for g, v in ((0.2, 0.9), (0.7, 0.4)):
        study.add_trial(optuna.trial.create_trial(params={"gamma": g}, distributions=dist, value=v))
    before = tiny_params.read_bytes()
    assert main(["study", "best", "test-apply", "--storage", url, "--params", str(tiny_params)]) == 0
    best = tiny_params.parent / "studies" / "best" / "test-apply.yaml"
    tuned = tiny_params.parent / "configs" / "tuned" / "test-apply.yaml"
    assert yaml.safe_load(best.read_text())["overrides"] == {"methods.mmfp.toy2d.gamma": 0.7} and not tuned.exists()
    assert main(["study", "best", "test-apply", "--storage", url, "--params", str(tiny_params), "--apply"]) == 0
    assert f"wrote {tuned}" in capsys.readouterr().out
    assert tuned.read_bytes() == best.read_bytes() and tiny_params.read_bytes() == before
    p = load_params(tiny_params)
    assert get_value(p, "methods.mmfp.toy2d.gamma") == 0.7 and tuned in p.layers


def test_typed_configs_coerce_values_and_name_unknown_keys():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Cfg:
        lr: float = 1e-3
        steps: int = 10
        hidden: tuple = (8,)

    assert from_mapping(Cfg, {"lr": "1e-4", "steps": 3.0, "hidden": [4, 4]}) == Cfg(1e-4, 3, (4, 4))
    with pytest.raises(MMFPError, match=r"Cfg: unknown params keys \['stpes'\]"):
        from_mapping(Cfg, {"stpes": 3})
    with pytest.raises(MMFPError, match="Cfg.steps: 2.5 is not a valid int"):
        from_mapping(Cfg, {"steps": 2.5})


def test_params_wraps_plain_trees():
    p = Params({"a": {"b": 1}}, root="/x")
    q = p.overlay(["a.b=2"], "test")
    assert p["a"]["b"] == 1 and q["a"]["b"] == 2 and q.root == Path("/x")


# ---- bad values: sections stay sections, values keep their kind, numbers are finite ---------------------------


def test_override_kinds_and_finite_numbers():
    import pytest

    from mmfp.config import apply_overrides
    from mmfp.config.sections import check_tree
    from mmfp.errors import MMFPError

    tree = {"manifold": {"default": {"latent_dim": 3, "hidden": [8], "lr": 1e-3, "flag": True, "name": "x"},
                         "toy2d": {}}}
    for item, needle in [("manifold.default=3", "is a section"), ("manifold.default.latent_dim=abc", "holds a number"),
                         ("manifold.toy2d.hidden=8", "holds a list"), ("manifold.default.flag=1", "holds a boolean"),
                         ("manifold.default.lr=.inf", "not a finite number"), ("manifold.toy2d.hidden=[.nan]", "finite"),
                         ("manifold.default.name=[1]", "holds a string"), ("manifold.default.lr=&a [*a]", "refers to itself"),
                         ("manifold.default.lr=!!float abc", "not valid YAML")]:
        with pytest.raises(MMFPError, match=needle):
            apply_overrides(tree, [item], "--set")
    apply_overrides(tree, ["manifold.toy2d.latent_dim=4", "manifold.default.lr=1e-4", "manifold.default.name=null",
                           "manifold.default={latent_dim: 5}"], "--set")
    assert tree["manifold"]["toy2d"]["latent_dim"] == 4 and tree["manifold"]["default"]["latent_dim"] == 5
    assert tree["manifold"]["default"]["hidden"] == [8]  # a mapping value sets the keys it names
    with pytest.raises(MMFPError, match="'methods' must be a mapping"):
        check_tree({"methods": [1, 2]}, "params.yaml")
    with pytest.raises(MMFPError, match="'tasks.toy2d' must be a mapping"):
        check_tree({"tasks": {"toy2d": 3}}, "params.yaml")
    with pytest.raises(MMFPError, match=r"'ik.base\[1\]' is nan"):
        check_tree({"ik": {"base": [0.0, float("nan")]}}, "params.yaml")
    check_tree({"tasks": {"toy2d": None}, "methods": {"mmfp": {"default": {}, "toy2d": None}}}, "params.yaml")


def test_repository_params_pass_the_checks(params):
    from mmfp.config.sections import check_tree

    check_tree(params, "params.yaml")
