"""Bad input gets one line, ``mmfp: error: ...``, exit code 2: no traceback, no half-written file, no new MLflow run.

One test per known case (texts, params files, ``--set``, pouring data, non-finite numbers, long texts), then a
fuzz of the command line's inputs generated from a fixed seed (``random.Random(0)``). Everything runs in-process
through :func:`mmfp.cli.main`; one tiny model is trained once for the module (sample / evaluate cases).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import traceback
from pathlib import Path

import numpy as np
import pytest
import yaml

from mmfp.cli import main

TEXT = "Go to the origin via the left passage."


def run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in argv])
    except BaseException as exc:  # noqa: BLE001 - what the user would see as a traceback
        out = capsys.readouterr()
        pytest.fail(f"traceback for mmfp {' '.join(map(str, argv))[:300]!r}: {exc!r}\n{traceback.format_exc()}"
                    f"\n{out.err[-2000:]}")
    out = capsys.readouterr()
    return rc, out.out, out.err


def user_error(capsys, *argv: str, needle: str | None = None) -> str:
    """Run ``mmfp argv``; assert exit 2 and one ``mmfp: error:`` line on stderr (naming ``needle``)."""
    rc, _, err = run(capsys, *argv)
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("Loading weights")]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("mmfp: error: "), (argv[:6], rc, err[-2000:])
    assert "Traceback" not in err
    if needle is not None:
        assert needle in lines[0], lines[0]
    return lines[0]


def n_runs(params_path: Path) -> int:
    import mlflow

    from mmfp.config import load_params
    from mmfp.pipeline import tracking

    tracking.setup(load_params(params_path))
    client = mlflow.MlflowClient()
    ids = [e.experiment_id for e in client.search_experiments()]
    return len(client.search_runs(ids)) if ids else 0


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """A tiny params file with its own MLflow store and one trained toy2d MMFP."""
    from _pytest.monkeypatch import MonkeyPatch

    from conftest import tiny_params_file

    mp = MonkeyPatch()
    mp.delenv("MLFLOW_TRACKING_URI", raising=False)
    root = tmp_path_factory.mktemp("reliability")
    params = tiny_params_file(root, steps=10)  # holds the pouring data folder as an absolute path
    mp.delenv("MMFP_POURING_DIR", raising=False)  # so that --set tasks.pouring.data_dir=... is what counts
    rc = main(["train", "--task", "toy2d", "--method", "mmfp", "--params", str(params), "--no-progress"])
    assert rc == 0
    yield params
    mp.undo()


def outputs(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()} if folder.exists() else set()


# ---- case 9: texts ------------------------------------------------------------------------------------------


def test_undecodable_argv_text(env, capsys, tmp_path):
    out = tmp_path / "s.npz"
    user_error(capsys, "sample", "--task", "toy2d", "--method", "mmfp", "--params", env, "-n", "2",
               "--text", os.fsdecode(b"go \xff left"), "--out", out, needle="not valid UTF-8")
    assert not out.exists() and outputs(tmp_path) == set()


@pytest.mark.parametrize("content,needle", [
    (b'[{"text": "\\ud800"}]', "lone surrogate U+D800"),
    (b'[{"text": "go \xff left"}]', "not UTF-8"),
    (None, "is a folder"),
])
def test_bad_texts_file(env, capsys, tmp_path, content, needle):
    path = tmp_path / "texts.json"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    before = n_runs(env)
    out = tmp_path / "eval.json"
    user_error(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", env, "--texts", path,
               "--no-progress", "--out", out, needle=needle)
    assert not out.exists() and n_runs(env) == before


def test_check_text_rules():
    from mmfp.errors import MMFPError
    from mmfp.text.encoder import check_text

    assert check_text("tab\tand\nnewline ok, ünïcödé ok 🙂") .startswith("tab")
    for bad in ("", "  \n", "\ud800", "go\x00left", "bell\x07", "\x1b[31mred"):
        with pytest.raises(MMFPError):
            check_text(bad)


# ---- case 9: params files and --set ------------------------------------------------------------------------


def _params_variant(env: Path, folder: Path, text: str | bytes) -> Path:
    shutil.copytree(env.parent / "configs", folder / "configs")
    p = folder / "params.yaml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def _with_section(env: Path, key: str, value) -> str:
    raw = yaml.safe_load(env.read_text())
    raw[key] = value
    return yaml.safe_dump(raw)


@pytest.mark.parametrize("make,needle", [
    (lambda env: "tasks: {toy2d: [1, 2\nseeds: 3\n", "not valid YAML at line"),
    (lambda env: "- 1\n- 2\n", "expected a mapping"),
    (lambda env: random.Random(0).randbytes(2000), "not UTF-8"),
    (lambda env: "tasks: !!python/object/apply:os.system [echo hi]\n", "could not determine a constructor"),
    (lambda env: _with_section(env, "manifold", [1, 2]), "'manifold' must be a mapping"),
    (lambda env: _with_section(env, "methods", 3), "'methods' must be a mapping"),
    (lambda env: _with_section(env, "mlflow", "x"), "'mlflow' must be a mapping"),
    (lambda env: _with_section(env, "tasks", {"toy2d": 5}), "'tasks.toy2d' must be a mapping"),
    (lambda env: "a: &x [*x]\n", "refers to itself"),
])
def test_bad_params_file(env, capsys, tmp_path, make, needle):
    p = _params_variant(env, tmp_path, make(env))
    user_error(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", p, "--no-progress", needle=needle)
    assert outputs(tmp_path) == {"configs", "params.yaml"}  # no store, no artifacts


@pytest.mark.parametrize("item,needle", [
    ("manifold.default=3", "is a section"),
    ("methods.mmfp.default.lr=.inf", "not a finite number"),
    ("methods.mmfp.default.lr=.nan", "not a finite number"),
    ("lr=.inf", "unknown params key 'lr'"),
    ("tasks.toy2d.T=abc", "holds a number"),
    ("methods.mmfp.default.velocity_hidden=64", "holds a list"),
])
def test_bad_set(env, capsys, item, needle):
    before = n_runs(env)
    user_error(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", env, "--no-progress",
               "--set", item, needle=needle)
    assert n_runs(env) == before


@pytest.mark.parametrize("value", ["0", "-3", "2.5", "abc"])
def test_bad_text_batch_size(env, capsys, tmp_path, value):
    """text.batch_size reaches sentence-transformers only as a positive integer: anything else is one line, and
    nothing is written."""
    out = tmp_path / "embed.json"
    user_error(capsys, "embed", "--task", "toy2d", "--params", env, "--out", out, "--set", f"text.batch_size={value}",
               needle="text.batch_size")
    assert not out.exists()


def test_non_finite_in_typed_configs():
    from mmfp.config import from_mapping
    from mmfp.errors import MMFPError
    from mmfp.methods.base import MethodConfig

    for raw in ({"lr": float("inf")}, {"lr": "1e400"}, {"weight_decay": float("nan")}, {"steps": float("inf")}):
        with pytest.raises(MMFPError, match="MethodConfig"):
            from_mapping(MethodConfig, raw)
    with pytest.raises(MMFPError, match="lr"):
        MethodConfig(lr=float("inf"))


# ---- case 9: pouring data -----------------------------------------------------------------------------------


def _pouring_copy(env: Path, folder: Path) -> tuple[Path, dict[str, np.ndarray]]:
    from mmfp.config import load_params, resolve_path

    p = load_params(env)
    src = resolve_path(p, p["tasks"]["pouring"]["data_dir"])
    folder.mkdir()
    shutil.copy(src / "texts.json", folder / "texts.json")  # the real data is only read
    with np.load(src / "pouring.npz") as z:
        return folder, {k: z[k] for k in z.files}


def _object_traj(a):
    o = np.empty(a["traj"].shape[0], dtype=object)
    o[:] = list(a["traj"])
    return {**a, "traj": o}


def _nan_label(a):
    label = a["label"].astype(np.float64)
    label[3, 0] = np.nan
    return {**a, "label": label}


@pytest.mark.parametrize("make,needle", [
    (lambda a, b: b[: len(b) // 2], "not a readable .npz"),
    (lambda a, b: b"", "not a readable .npz"),
    (lambda a, b: {k: v for k, v in a.items() if k != "traj"}, "no 'traj' array"),
    (lambda a, b: _nan_label(a), "demo 3: label"),
    (lambda a, b: _object_traj(a), "Object arrays"),
    (lambda a, b: {**a, "traj": a["traj"].astype(str)}, "'traj' has dtype"),
])
def test_bad_pouring_npz(env, capsys, tmp_path, make, needle):
    folder, arrays = _pouring_copy(env, tmp_path / "pouring")
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    made = make(arrays, buf.getvalue())
    if isinstance(made, bytes):
        (folder / "pouring.npz").write_bytes(made)
    else:
        np.savez(folder / "pouring.npz", **made)
    user_error(capsys, "task", "show", "pouring", "--params", env, "--set", f"tasks.pouring.data_dir={folder}",
               needle=needle)


# ---- case 11: long texts are truncated with a warning, everywhere ---------------------------------------------


def test_long_text_warns_once_in_sample(env, capsys, tmp_path):
    import warnings

    from mmfp.text.encoder import TextTruncatedWarning

    long = " ".join(["pour the wine slowly from the left"] * 3000)  # ~100 KB
    out = tmp_path / "s.npz"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, _, err = run(capsys, "sample", "--task", "toy2d", "--method", "mmfp", "--params", env, "--text", long,
                         "-n", "2", "--out", out)  # the fast sampling path
    assert rc == 0, err
    warned = [w for w in caught if issubclass(w.category, TextTruncatedWarning)]
    assert len(warned) == 1 and out.exists()
    w = warned[0]
    line = warnings.formatwarning(w.message, w.category, w.filename, w.lineno)  # what stderr shows
    assert line.count("\n") == 1 and line.startswith("mmfp: warning: text of 21002 tokens truncated")
    assert "limit of 256 tokens" in line


def test_long_text_warns_once_per_text_in_encoder(encoder, recwarn):
    from mmfp.text.encoder import TextTruncatedWarning

    long = "left " * 600
    encoder.encode([long, long, "short"])
    encoder.encode([long])
    assert sum(issubclass(w.category, TextTruncatedWarning) for w in recwarn.list) == 1


# ---- the fuzz -----------------------------------------------------------------------------------------------

RNG_SEED = 0


def _garbled_texts(rng: random.Random) -> list[str]:
    """Texts that are no sentence: empty, whitespace, control characters, surrogates (fixed seed)."""
    out = ["", " ", "\t\n \r", "\x00", "\u3000 \u2003"]
    for _ in range(12):
        base = "".join(rng.choice("abc pour left ünï") for _ in range(rng.randint(0, 30)))
        bad = rng.choice([chr(rng.randint(0, 8)), "\x1b", "\x7f", chr(rng.randint(0x80, 0x9f)),
                          chr(rng.randint(0xd800, 0xdfff)), os.fsdecode(bytes([rng.randint(0x80, 0xff)]))])
        k = rng.randint(0, len(base))
        out.append(base[:k] + bad + base[k:])
    out.append("x" * 100_000 + "\x00")
    return out


def test_fuzz_texts(env, capsys, tmp_path):
    rng = random.Random(RNG_SEED)
    before = n_runs(env)
    out = tmp_path / "s.npz"
    for text in _garbled_texts(rng):
        user_error(capsys, "sample", "--task", "toy2d", "--method", "mmfp", "--params", env, "--text", text,
                   "-n", "2", "--out", out)
    assert outputs(tmp_path) == set() and n_runs(env) == before


def _bad_sets(rng: random.Random) -> list[str]:
    keys = ["tasks.toy2d.T", "methods.mmfp.default.lr", "methods.mmfp.toy2d.steps", "manifold.default.latent_dim",
            "methods.mmfp.default.velocity_hidden", "text.model", "evaluation.n_samples"]
    out = ["noequals", "=3", "tasks..T=3", ".=1", "nope.key=1", "tasks.toy2d.nope=1", "methods.*.default.nope=1",
           "tasks.*.nope=1", "nothing.*=1", "methods.mmfp.*.*=1", "tasks.toy2d=3", "methods=[]", "profile=../x",
           "profile=nope", "tasks.toy2d.T=!!python/object/apply:os.system [ls]", "tasks.toy2d.T=!!float abc",
           "tasks.toy2d.T=!!python/name:os.system", "tasks.toy2d.T=[1, 2", "tasks.toy2d.T=&a [*a]",
           "tasks.toy2d.T={a: 1}", "methods.mmfp.default.lr=1e400", "methods.mmfp.default.lr=-.inf"]
    wrong = ["abc", "[1, 2]", "{}", "true", ".nan", "'x'", "[a, b]", "!!binary aGk=", "2020-01-01", "[.inf]"]
    for _ in range(20):
        out.append(f"{rng.choice(keys)}={rng.choice(wrong)}")
    return out


def test_fuzz_set(env, capsys):
    rng = random.Random(RNG_SEED + 1)
    before = n_runs(env)
    for item in _bad_sets(rng):
        rc, _, err = run(capsys, "task", "show", "toy2d", "--params", env, "--set", item)
        if rc == 0:  # a value of the right kind (``text.model=abc``): fine for `task show`; training would refuse it
            continue
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("mmfp: error: "), (item, rc, err[-1000:])
    for item in _bad_sets(random.Random(RNG_SEED + 2))[:10]:  # the same through a command that would train
        user_error(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", env, "--no-progress",
                   "--set", item)
    assert n_runs(env) == before


def _bad_texts_files(rng: random.Random) -> list[bytes | None]:
    out: list[bytes | None] = [None, b"", b"[]", b"{}", b"null", b"3", b'"text"', b"[1, 2]", b'[{"txt": "go"}]',
                               b'[{"text": 3}]', b'[{"text": ""}]', b'[{"text": "  "}]', b'[{"text": ["go"]}]',
                               b'[{"text": "go", "passage": 3}]', b'[{"text": "go", "passage": ["upper"]}]',
                               b'[{"text": "go", "passage": {"a": 1}}]', b'[{"text": "go", "nope": "x"}]',
                               b'[{"text": "go\\u0000"}]', b'[{"text": "\\udfff"}]', b"[" * 100_000 + b"]" * 100_000,
                               b'[{"text": "go", "passage": NaN}]', b"\xef\xbb\xbf[]", b"\xff\xfe[\x00]\x00"]
    out.append(json.dumps([{"text": "go", "passage": "nowhere"}] * 20_000).encode())  # huge
    for _ in range(8):
        out.append(rng.randbytes(rng.randint(1, 400)))
    return out


def test_fuzz_texts_files(env, capsys, tmp_path):
    rng = random.Random(RNG_SEED + 3)
    before = n_runs(env)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for i, content in enumerate(_bad_texts_files(rng)):
        path = tmp_path / f"texts{i}.json"
        if content is None:
            path.mkdir()
        else:
            path.write_bytes(content)
        user_error(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", env, "--texts", path,
                   "--no-progress", "--out", out_dir / "eval.json")
    assert outputs(out_dir) == set() and n_runs(env) == before


def _task_texts() -> dict:
    return {"attributes": {"side": ["a", "b"]}, "demos": [{"side": "a"}, {"side": "b"}],
            "texts": [{"text": "go a", "side": "a", "paraphrases_train": ["move a"], "paraphrases_heldout": ["head a"]},
                      {"text": "go b", "side": "b", "paraphrases_train": ["move b"], "paraphrases_heldout": ["head b"]}]}


def _bad_demos(rng: random.Random) -> list[bytes | dict]:
    good = np.cumsum(np.random.default_rng(0).normal(size=(2, 20, 2)), axis=1)
    obj = np.empty(2, dtype=object)
    obj[:] = [good[0], good[1]]
    buf = _npz_bytes(trajectories=good)
    out: list[bytes | dict] = [b"", buf[: len(buf) // 2], buf[:-10], rng.randbytes(300), b"PK\x03\x04" + rng.randbytes(100),
                               {"other": good}, {"trajectories": obj}, {"trajectories": good.astype(str)},
                               {"trajectories": good.astype(complex)}, {"trajectories": np.array(3.0)},
                               {"trajectories": good[0]}, {"trajectories": good[:1]},
                               {"trajectories": np.where(np.arange(20)[None, :, None] == 5, np.nan, good)},
                               {"trajectories": np.full((2, 20, 4, 4), np.inf)},
                               {"trajectories": np.zeros((2, 20, 4, 4))}, {"trajectories": good[:, :, None]},
                               {"trajectories": np.zeros((2, 0, 2))}, {"trajectories": good.astype(bool)}]
    for _ in range(4):
        b = bytearray(buf)
        for _ in range(8):
            b[rng.randrange(len(b))] = rng.randrange(256)
        out.append(bytes(b))
    return out


def _npz_bytes(**arrays) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_fuzz_task_import(env, capsys, tmp_path):
    from mmfp.config import load_params, resolve_path

    rng = random.Random(RNG_SEED + 4)
    texts = tmp_path / "texts.json"
    texts.write_text(json.dumps(_task_texts()))
    tasks_dir = resolve_path(load_params(env), load_params(env)["imported_tasks_dir"])
    before = outputs(tasks_dir)
    for i, demos in enumerate(_bad_demos(rng)):
        path = tmp_path / f"demos{i}.npz"
        path.write_bytes(demos if isinstance(demos, bytes) else _npz_bytes(**demos))
        user_error(capsys, "task", "import", f"fuzz{i}", "--demos", path, "--texts", texts, "--params", env)
    assert outputs(tasks_dir) == before  # nothing registered, no temporary folder left
