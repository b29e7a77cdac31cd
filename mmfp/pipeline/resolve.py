"""What each DVC stage reads, written down: one small deterministic JSON per stage instance.

The pipeline's first stage (``mmfp pipeline resolve --out artifacts/resolved``) depends on the whole params file
and the code folders, and writes ``<out>/<task>/{data, embed, classifier, manifold, evaluate, report,
figures}.json`` and ``<out>/<task>/<method>.json`` for every model of ``pipeline.models`` and
``pipeline.latent_models``. Each file holds

* ``config``: the composed configuration that stage reads (e.g. for a model: the task's configuration, the
  method's section merged for that task, ``text`` and ``threads``; for a two-stage method also the manifold's);
* ``inputs``: sha256 of the task's own input files (its text file, data folders it names);
* ``code``: a fingerprint of the source files in the import closure of the modules the stage runs
  (:mod:`mmfp.pipeline.code_deps`).

Every later stage depends on its resolved file instead of hand-listed params keys and code files, so a stage is
stale exactly when something it reads changed, and a user's own task or method needs no edit of ``dvc.yaml``.

The pipeline lists (``params.yaml`` ``pipeline:``): ``tasks`` (names), ``models`` (``task/method`` entries of
one-stage methods) and ``latent_models`` (two-stage methods, trained on the task's motion manifold); a method's
class attribute ``needs_manifold`` says which list it belongs to (:func:`check_pipeline`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from mmfp.config import REPO_ROOT
from mmfp.errors import MMFPError
from mmfp.pipeline import code_deps

# per-task stage files; a method may not take one of these names
TASK_STAGES: tuple[str, ...] = ("data", "text_encoder", "embed", "classifier", "manifold", "evaluate", "report", "figures")


@dataclass(frozen=True)
class StageCode:
    """The CLI command a stage runs and the library modules it reaches by name (besides the task's and methods')."""

    command: str
    modules: tuple[str, ...]


STAGE_CODE: dict[str, StageCode] = {
    "data": StageCode("data", ("mmfp.tasks", "mmfp.tasks.export")),
    "text_encoder": StageCode("text", ("mmfp.tasks", "mmfp.pipeline.text_encoder", "mmfp.text.finetune",
                                       "mmfp.text.encoder")),
    "embed": StageCode("embed", ("mmfp.tasks", "mmfp.text.encoder", "mmfp.text.finetune")),
    "classifier": StageCode("classifier", ("mmfp.tasks", "mmfp.evaluation.classifiers")),
    "manifold": StageCode("train-manifold", ("mmfp.tasks", "mmfp.pipeline.runner")),
    "model": StageCode("train", ("mmfp.tasks", "mmfp.pipeline.runner")),
    "evaluate": StageCode("evaluate", ("mmfp.tasks", "mmfp.pipeline.runner", "mmfp.evaluation.protocol",
                                       "mmfp.evaluation.classifiers", "mmfp.pipeline.evaluation_runs")),
    "report": StageCode("report", ("mmfp.tasks", "mmfp.reporting.build", "mmfp.reporting.tables")),
    "figures": StageCode("figures", ("mmfp.tasks", "mmfp.reporting.build", "mmfp.reporting.figures")),
}


@dataclass(frozen=True)
class CliCode:
    """How the CLI enters the closure: ``modules`` maps a command to the module defining it (followed), and
    ``files`` are read as single files (e.g. a CLI still in one module, whose closure is the whole package)."""

    modules: Mapping[str, str]
    files: tuple[Path, ...] = ()

    def entries(self, command: str) -> list[str]:
        return [self.modules[command]] if command in self.modules else []


@dataclass(frozen=True)
class PipelineModel:
    """One ``task/method`` entry of ``pipeline.models`` (``latent=False``) or ``pipeline.latent_models``."""

    task: str
    method: str
    latent: bool

    @property
    def key(self) -> str:
        return f"{self.task}/{self.method}"


# ---- the pipeline lists ------------------------------------------------------------------------------------
def _lists(params: Mapping[str, Any]) -> dict[str, list]:
    pipe = params.get("pipeline") or {}
    if not isinstance(pipe, Mapping):
        raise MMFPError("params.yaml `pipeline:` must be a mapping with tasks, models and latent_models")
    return {k: list(pipe.get(k) or []) for k in ("tasks", "models", "latent_models")}


def pipeline_tasks(params: Mapping[str, Any]) -> list[str]:
    """``pipeline.tasks``: the tasks whose data, manifolds, tables and figures the pipeline builds."""
    return [str(t) for t in _lists(params)["tasks"]]


def parse_model(entry: Any, latent: bool) -> PipelineModel:
    """``"toy2d/ddpm"`` -> PipelineModel("toy2d", "ddpm", latent)."""
    task, sep, method = str(entry).partition("/")
    if not sep or not task or not method or "/" in method:
        raise MMFPError(f"pipeline entry {entry!r}: write it as TASK/METHOD, e.g. toy2d/ddpm")
    return PipelineModel(task, method, latent)


def pipeline_models(params: Mapping[str, Any]) -> list[PipelineModel]:
    """Every model the pipeline trains: ``pipeline.models`` then ``pipeline.latent_models``, in list order."""
    lists = _lists(params)
    return [parse_model(e, False) for e in lists["models"]] + [parse_model(e, True) for e in lists["latent_models"]]


def task_methods(params: Mapping[str, Any], task: str) -> list[str]:
    """The methods the pipeline trains on ``task`` (the rows of its table), in list order."""
    return list(dict.fromkeys(m.method for m in pipeline_models(params) if m.task == task))


def _task(params: Mapping[str, Any], name: str):
    from mmfp import tasks

    return tasks.get_task(name, params)


def _task_names(params: Mapping[str, Any]) -> list[str]:
    from mmfp import tasks

    return list(tasks.task_names(params))


def _task_space(params: Mapping[str, Any], name: str) -> str:
    return str(_task(params, name).space)


def check_pipeline(params: Mapping[str, Any]) -> list[str]:
    """Problems with the pipeline lists (empty when none): unknown tasks or methods, malformed or repeated
    entries, a method that cannot model the task's configuration space, or one in the wrong list
    (``needs_manifold`` methods belong in ``latent_models``, the others in ``models``)."""
    from mmfp.methods.base import space_kind
    from mmfp.methods.registry import METHODS, get_method

    problems: list[str] = []
    lists = _lists(params)
    known = _task_names(params)
    tasks_ = [str(t) for t in lists["tasks"]]
    if not tasks_:
        problems.append("pipeline.tasks is empty")
    for t in tasks_:
        if t not in known:
            problems.append(f"pipeline.tasks: unknown task {t!r} (known: {', '.join(known)})")
    if len(set(tasks_)) != len(tasks_):
        problems.append("pipeline.tasks lists a task twice")
    seen: set[str] = set()
    spaces: dict[str, str] = {}
    for group, latent in (("models", False), ("latent_models", True)):
        for entry in lists[group]:
            try:
                m = parse_model(entry, latent)
            except MMFPError as exc:
                problems.append(f"pipeline.{group}: {exc}")
                continue
            where = f"pipeline.{group}: {m.key}"
            if m.key in seen:
                problems.append(f"{where} is listed twice")
            seen.add(m.key)
            if m.task not in tasks_:
                problems.append(f"{where}: task {m.task!r} is not in pipeline.tasks")
                continue
            if m.method not in METHODS:
                problems.append(f"{where}: unknown method {m.method!r} (registered: {', '.join(sorted(METHODS))})")
                continue
            if m.method in TASK_STAGES:
                problems.append(f"{where}: a method may not be named like a stage ({', '.join(TASK_STAGES)})")
            cls = get_method(m.method)
            if bool(cls.needs_manifold) != latent:
                right = "latent_models" if cls.needs_manifold else "models"
                problems.append(f"{where}: {m.method} {'needs' if cls.needs_manifold else 'does not need'} a motion "
                                f"manifold; list it under pipeline.{right}")
            if m.task not in spaces:
                spaces[m.task] = _task_space(params, m.task)
            if space_kind(spaces[m.task]) not in cls.spaces:
                problems.append(f"{where}: {m.method} models {' and '.join(cls.spaces)} trajectories, not "
                                f"{spaces[m.task]} ({m.task})")
    return problems


def dvc_mismatches(params: Mapping[str, Any]) -> list[str]:
    """Keys whose composed value differs from the params file's own: dvc.yaml's matrices read the file itself
    (``vars: [params.yaml]``), not the composed layers, so ``seeds`` and the pipeline lists must be set there
    (e.g. ``dvc exp run -S seeds=[0]``), not only in a profile or a tuned file."""
    import yaml

    layers = getattr(params, "layers", ())
    if not layers:
        return []
    raw = yaml.safe_load(Path(layers[0]).read_text()) or {}
    out = []
    for key in ("seeds", "pipeline"):
        if key in params and raw.get(key) != params.get(key):
            out.append(f"{key}: the composed value differs from {Path(layers[0]).name}'s, which dvc.yaml's matrices "
                       f"read; set it in {Path(layers[0]).name} (e.g. dvc exp run -S {key}=...), not in a layer")
    return out


def validate_pipeline(params: Mapping[str, Any]) -> None:
    """Raise :class:`MMFPError` listing every problem of :func:`check_pipeline`."""
    problems = check_pipeline(params) + dvc_mismatches(params)
    if problems:
        raise MMFPError("the pipeline lists in params.yaml are invalid:\n  " + "\n  ".join(problems))


# ---- composed configuration per stage -----------------------------------------------------------------------
def merged(params: Mapping[str, Any], group: str, name: str | None, task: str) -> dict[str, Any]:
    """``params[group][name].default`` updated with its ``task`` block (``mmfp.config.merged_section``)."""
    from mmfp.config import merged_section

    return merged_section(params, group, name, task)


def _public(params: Mapping[str, Any], key: str, default: Any = None) -> Any:
    import copy

    return copy.deepcopy(params.get(key, default))


def task_config(params: Mapping[str, Any], name: str) -> dict[str, Any]:
    """The configuration that determines a task's data (``Task.config()``, else ``tasks.<name>``)."""
    return _task(params, name).config()


def _display(path: Path, root: Path) -> str:
    path = Path(os.path.abspath(path))
    try:
        return path.relative_to(Path(os.path.abspath(root))).as_posix()
    except ValueError:
        return Path(os.path.relpath(path, os.path.abspath(root))).as_posix()


EXTERNAL = "external:"  # key prefix of input files outside the workspace


def _hash_tree(path: Path, root: Path) -> dict[str, str]:
    """``{name: sha256}`` of the files under ``path``. Inside ``root`` a name is the path relative to it; outside
    (e.g. the pouring data read in place) it is ``external:<folder name>/<path inside the folder>``, so that the
    resolved files do not depend on where the workspace or the data lie (clones, worker workspaces, machines)."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()
                                                 and "__pycache__" not in p.parts and p.suffix != ".lock")
    base = Path(os.path.abspath(path))
    inside = Path(os.path.abspath(root)) in (base, *base.parents)

    def name(f: Path) -> str:
        if inside:
            return _display(f, root)
        rel = Path(os.path.abspath(f)).relative_to(base.parent)
        return EXTERNAL + rel.as_posix()

    return {name(f): code_deps.file_sha256(f) for f in files}


def task_input_files(params: Mapping[str, Any], name: str, root: Path = REPO_ROOT) -> list[Path]:
    """Files and folders a task reads besides code and params: ``Task.input_files()`` when the task defines it;
    else its text file ``mmfp/tasks/textdata/<name>.json`` and phrasebook (``<name>.phrasebook.json``), an imported
    task's folder, and every existing path
    named by a ``*_dir`` / ``*_file`` / ``*_path`` key of its configuration (:func:`_configured_path`)."""
    from mmfp.config import resolve_path

    task = _task(params, name)
    if task is not None and hasattr(task, "input_files"):
        return [Path(p) for p in task.input_files()]
    found: list[Path] = []
    for text in (Path(root, "mmfp", "tasks", "textdata", f"{name}.json"),
                 Path(root, "mmfp", "tasks", "textdata", f"{name}.phrasebook.json")):  # texts, generated paraphrases
        if text.is_file():
            found.append(text)
    folder = getattr(task, "folder", None)
    if folder is not None and Path(folder).exists():
        found.append(Path(folder))
    cfg = params.get("tasks", {}).get(name) or {}
    for key, value in (cfg.items() if isinstance(cfg, Mapping) else []):
        if isinstance(value, str) and key.endswith(("_dir", "_file", "_path")):
            p = _configured_path(task, params, key, value)
            if p.exists():
                found.append(p)
    return found


def _configured_path(task: Any, params: Mapping[str, Any], key: str, value: str) -> Path:
    """The path a task reads for its ``key``: the task's own method of that name where it has one (e.g.
    ``PouringTask.data_dir()``, which honours ``$MMFP_POURING_DIR``), so that the files hashed are the files the
    stage reads wherever the data lie; else ``value`` relative to the params file."""
    own = getattr(task, key, None)
    if callable(own):
        return Path(own())
    return resolve_path(params, value)


def task_inputs(params: Mapping[str, Any], name: str, root: Path = REPO_ROOT) -> dict[str, str]:
    """``{path: sha256}`` of every file under :func:`task_input_files` (paths relative to ``root``)."""
    out: dict[str, str] = {}
    for p in task_input_files(params, name, root):
        out.update(_hash_tree(Path(p), root))
    return dict(sorted(out.items()))


def _method_section(params: Mapping[str, Any], method: str, task: str) -> dict[str, Any]:
    from mmfp.methods.registry import get_method

    cls = get_method(method)
    return merged(params, "methods", cls.params_section or cls.name, task)


def _task_module(name: str) -> str:
    from mmfp.tasks.registry import task_module

    return task_module(name)


def _method_module(name: str) -> str:
    from mmfp.methods.registry import method_module

    return method_module(name)


class Resolver:
    """Builds the resolved blobs of one configuration; code closures are computed under ``root``."""

    def __init__(self, params: Mapping[str, Any], cli: CliCode, root: Path = REPO_ROOT) -> None:
        self.params = params
        self.cli = cli
        self.root = Path(root)
        self._inputs: dict[str, dict[str, str]] = {}

    def code(self, stage: str, task: str | None, methods: Iterable[str] = ()) -> dict[str, object]:
        spec = STAGE_CODE[stage]
        entries = [*self.cli.entries(spec.command), *spec.modules, *(_method_module(m) for m in methods)]
        if task is not None:
            entries.append(_task_module(task))
        return code_deps.code_fingerprint(entries, self.root, self.cli.files)

    def inputs(self, task: str) -> dict[str, str]:
        if task not in self._inputs:
            self._inputs[task] = task_inputs(self.params, task, self.root)
        return self._inputs[task]

    def blob(self, stage: str, task: str, config: dict[str, Any], methods: Iterable[str] = (),
             method: str | None = None, inputs: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {"stage": stage, "task": task}
        if method is not None:
            out["method"] = method
        out["config"] = config
        if inputs:
            out["inputs"] = self.inputs(task)
        out["code"] = self.code(stage, task, methods)
        return out

    def task_blobs(self, task: str) -> dict[str, dict[str, Any]]:
        p = self.params
        tcfg = task_config(p, task)
        rows = task_methods(p, task)
        return {
            "data": self.blob("data", task, {"task": tcfg}),
            "text_encoder": self.blob("text_encoder", task, {"task": tcfg, "text": _public(p, "text", {}),
                                                             "threads": _public(p, "threads")}),
            "embed": self.blob("embed", task, {"task": tcfg, "text": _public(p, "text", {})}),
            "classifier": self.blob("classifier", task, {
                "task": tcfg, "evaluation": {k: _public(p.get("evaluation", {}), k) for k in ("classifier", "classifier_dir")},
                "threads": _public(p, "threads")}),
            "manifold": self.blob("manifold", task, {
                "task": tcfg, "manifold": merged(p, "manifold", None, task), "threads": _public(p, "threads")},
                methods=["manifold"]),
            "evaluate": self.blob("evaluate", task, {
                "task": tcfg, "evaluation": _public(p, "evaluation", {}),
                **{key: _public(p, key, {}) for key in _task(p, task).evaluation_sections},
                "text": _public(p, "text", {}), "threads": _public(p, "threads")}),
            "report": self.blob("report", task, {"task": tcfg, "rows": rows, "seeds": _public(p, "seeds", [])},
                                inputs=False),
            "figures": self.blob("figures", task, {
                "task": tcfg, "rows": rows, "text": _public(p, "text", {}), "threads": _public(p, "threads")},
                methods=rows),
        }

    def model_blob(self, model: PipelineModel) -> dict[str, Any]:
        p = self.params
        config: dict[str, Any] = {"task": task_config(p, model.task),
                                  "method": _method_section(p, model.method, model.task),
                                  "text": _public(p, "text", {}), "threads": _public(p, "threads")}
        methods = [model.method]
        if model.latent:
            config["manifold"] = merged(p, "manifold", None, model.task)
            methods.append("manifold")
        return self.blob("model", model.task, config, methods=methods, method=model.method)

    def all_blobs(self) -> dict[str, dict[str, Any]]:
        """``{relative file name: blob}`` for every stage instance of the pipeline."""
        out: dict[str, dict[str, Any]] = {}
        for task in pipeline_tasks(self.params):
            for stage, blob in self.task_blobs(task).items():
                out[f"{task}/{stage}.json"] = blob
        for model in pipeline_models(self.params):
            out[f"{model.key}.json"] = self.model_blob(model)
        return out


def dumps(blob: Mapping[str, Any]) -> str:
    """The canonical text of a resolved blob (sorted keys: identical configurations give identical files)."""
    return json.dumps(blob, indent=1, sort_keys=True, default=str) + "\n"


def write_resolved(params: Mapping[str, Any], out_dir: Path, cli: CliCode, root: Path = REPO_ROOT) -> list[Path]:
    """Validate the pipeline lists, then write every resolved blob under ``out_dir`` (files whose text is
    unchanged are left alone; ``*.json`` files no stage needs any more are removed). Returns the paths written."""
    validate_pipeline(params)
    blobs = Resolver(params, cli, root).all_blobs()
    out_dir = Path(out_dir)
    wanted = {out_dir / rel for rel in blobs}
    written = []
    for rel, blob in blobs.items():
        path = out_dir / rel
        text = dumps(blob)
        if path.is_file() and path.read_text() == text:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(text)
        tmp.replace(path)
        written.append(path)
    if out_dir.is_dir():
        for stale in out_dir.glob("*/*.json"):
            if stale not in wanted:
                stale.unlink()
    return written
