"""The ``mmfp`` command line: data, train, sample, evaluate (more stages plug in here).

Every user error is one line on stderr and exit code 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from mmfp.errors import MMFPError  # noqa: E402

EXIT_USER_ERROR = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise MMFPError(f"{self.prog}: {message} (see --help)")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default=None, help="params file (default: ./params.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a params value, e.g. --set tasks.toy2d.seed=3 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mmfp", description="Motion Manifold Flow Primitives")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, required=True)

    data = sub.add_parser("data", help="build, plot and import demonstration data")
    dsub = data.add_subparsers(dest="data_command", parser_class=_Parser, required=True)
    plot = dsub.add_parser("plot", help="draw a task's demonstrations")
    plot.add_argument("--task", required=True)
    plot.add_argument("--out", required=True, help="PNG file")
    _add_common(plot)
    build = dsub.add_parser("build", help="write a task's demonstrations, texts and figure to a folder")
    build.add_argument("--task", required=True)
    build.add_argument("--out", required=True, help="output folder")
    _add_common(build)
    imp = dsub.add_parser("import-pouring", help="convert the upstream pouring pickles (NumPy arrays only)")
    imp.add_argument("raw_dir")
    imp.add_argument("out_dir")
    _add_common(imp)
    train = sub.add_parser("train", help="train a method on a task (one MLflow run per stage); prints the run id")
    train.add_argument("--task", required=True)
    train.add_argument("--method", required=True)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", default=None, help="also write the checkpoint here (for DVC)")
    train.add_argument("--manifold", default=None,
                       help="motion manifold checkpoint to use (two-stage methods); trained and written here if absent")
    train.add_argument("--no-progress", action="store_true")
    _add_common(train)

    sample = sub.add_parser("sample", help="generate trajectories for a text")
    sample.add_argument("--task", required=True)
    sample.add_argument("--method", required=True)
    sample.add_argument("--run", default=None, help="MLflow run id (default: newest finished run)")
    sample.add_argument("--checkpoint", default=None, help="a checkpoint file instead of a run")
    sample.add_argument("--text", required=True)
    sample.add_argument("-n", type=int, default=100)
    sample.add_argument("--seed", type=int, default=0)
    sample.add_argument("--out", default=None, help="write trajectories to FILE.npz")
    sample.add_argument("--plot", default=None, help="draw the samples to FILE.png")
    _add_common(sample)

    ev = sub.add_parser("evaluate", help="score a trained method with the protocol (JSON)")
    ev.add_argument("--task", required=True)
    ev.add_argument("--method", required=True)
    ev.add_argument("--run", default=None)
    ev.add_argument("--checkpoint", default=None)
    ev.add_argument("--texts", default=None, help="JSON list of {text, <attribute>: <value>} to score instead")
    ev.add_argument("--out", default=None, help="write the JSON here (default: print)")
    ev.add_argument("--no-progress", action="store_true")
    ev.add_argument("--no-mlflow", action="store_true", help="do not log the result to MLflow")
    _add_common(ev)

    man = sub.add_parser("train-manifold", help="train (or reuse) the motion manifold of a task and seed")
    man.add_argument("--task", required=True)
    man.add_argument("--seed", type=int, default=0)
    man.add_argument("--out", required=True, help="checkpoint file")
    man.add_argument("--no-progress", action="store_true")
    _add_common(man)

    emb = sub.add_parser("embed", help="encode a task's texts once into the embedding cache")
    emb.add_argument("--task", required=True)
    emb.add_argument("--out", required=True, help="JSON summary (texts, model, dim)")
    _add_common(emb)

    rep = sub.add_parser("report", help="build result tables from metrics JSON files or from MLflow")
    rep.add_argument("--task", required=True, action="append", help="repeatable")
    rep.add_argument("--metrics-dir", default="metrics", help="folder of <task>/<method>/seed<S>.json files (the seeds of params.yaml `seeds`)")
    rep.add_argument("--from-mlflow", action="store_true", help="read the newest evaluate runs from MLflow instead")
    rep.add_argument("--out", default="reports/tables")
    rep.add_argument("--readme", default=None, help="also replace the <!-- table:TASK --> block of this file")
    rep.add_argument("--keep-previous", action="store_true",
                     help="keep, marked with a dagger, the rows of the pipeline's methods that have no metrics now "
                          "from the table already in --out (a partial rebuild)")
    _add_common(rep)

    clf = sub.add_parser("classifier", help="train a task's attribute classifiers (for the accuracy columns)")
    clf.add_argument("--task", required=True)
    clf.add_argument("--out", default=None, help="checkpoint (default: evaluation.classifier_dir/<task>.pt)")
    _add_common(clf)

    fig = sub.add_parser("figures", help="comparison figure of every trained method, and MMFP's latent pictures")
    fig.add_argument("--task", required=True)
    fig.add_argument("--models", required=True, help="folder of <method>/seed<S>.pt checkpoints")
    fig.add_argument("--seed", type=int, default=0, help="which seed's checkpoints to draw")
    fig.add_argument("--out", required=True, help="output folder")
    _add_common(fig)

    st = sub.add_parser("study", help="Optuna studies: launch, list, best, plot")
    ssub = st.add_subparsers(dest="study_command", parser_class=_Parser, required=True)
    for name in ("launch", "worker"):
        sp = ssub.add_parser(name, help="run trials, with --workers processes on this machine" if name == "launch" else
                             "run trials in this one process: start one per machine on a shared --storage URL")
        sp.add_argument("name")
        sp.add_argument("--n-trials", type=int, default=None, help="total finished trials to reach (default: the study's)")
        sp.add_argument("--timeout", type=float, default=None, help="seconds")
        sp.add_argument("--storage", default=None, help="default: params.yaml study.storage (journal:studies/optuna.journal); "
                        "any RDB URL (sqlite:///..., postgresql://...) or journal:FILE")
        sp.add_argument("--workers", type=int, default=1, help="worker processes on this machine")
        sp.add_argument("--parent-run", default=None, help=argparse.SUPPRESS)
        _add_common(sp)
    sl = ssub.add_parser("list", help="studies in a storage")
    sl.add_argument("--storage", default=None)
    _add_common(sl)
    sb = ssub.add_parser("best", help="print the best trial; write its params to studies/best/NAME.yaml")
    sb.add_argument("name")
    sb.add_argument("--storage", default=None)
    sb.add_argument("--apply", action="store_true", help="also write the best values into params.yaml")
    _add_common(sb)
    sc = ssub.add_parser("copy", help="copy a study, trials and all, to another storage (e.g. sqlite -> the journal in git)")
    sc.add_argument("name")
    sc.add_argument("--storage", default=None, help="where it is now (default: params.yaml study.storage)")
    sc.add_argument("--to", required=True, help="where it goes: journal:FILE or an RDB URL; must not hold the study yet")
    _add_common(sc)
    spl = ssub.add_parser("plot", help="history, importances, parallel coordinates under reports/studies/NAME/")
    spl.add_argument("name")
    spl.add_argument("--storage", default=None)
    spl.add_argument("--out", default="reports/studies")
    _add_common(spl)

    sub.add_parser("quick-profile", help="print `-S key=value` flags for a minutes-long `dvc exp run`")

    sub.add_parser("methods", help="list the registered methods and the tasks they support")
    return parser


def _cmd_train_manifold(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.pipeline.runner import get_or_train_manifold

    params = load_params(args.params, args.overrides)
    _threads(params)
    data = tasks.load(tasks.check_task_name(args.task), params)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model, run_id = get_or_train_manifold(params, data, args.seed, progress=not args.no_progress, out=out)
    if not out.exists():
        model.save(out)
    print(run_id)
    return 0


def _cmd_embed(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.text.encoder import TextEncoder

    params = load_params(args.params, args.overrides)
    data = tasks.load(tasks.check_task_name(args.task), params)
    texts = [s.text for s in data.texts]
    texts += [p for t in texts for p in data.paraphrases_train[t]] + [p for t in texts for p in data.paraphrases_heldout[t]]
    enc = TextEncoder.from_params(params)
    vecs = enc.encode(texts)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"task": data.name, "model": enc.model_name, "dim": int(vecs.shape[1]),
                               "n_texts": len(texts), "norm_mean": round(float(vecs.norm(dim=1).mean()), 6)},
                              indent=1))  # deterministic: a DVC dependency of every training stage
    tmp.replace(out)
    print(f"{len(texts)} texts of {data.name} embedded ({enc.n_model_calls} new) -> {out}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.reporting.tables import carry_over, collect_from_files, collect_from_mlflow, summarise, write_tables

    params = load_params(args.params, args.overrides)
    for task in args.task:
        tasks.check_task_name(task)
        if args.from_mlflow:
            df = collect_from_mlflow(params, task)
        else:
            # only the pipeline's seeds: files of other seeds (an earlier params.yaml) must not mix in
            seeds = {f"seed{int(s)}.json" for s in params["seeds"]}
            files = sorted(f for f in (Path(args.metrics_dir) / task).glob("*/seed*.json") if f.name in seeds)
            if not files:
                raise MMFPError(f"no metrics files under {Path(args.metrics_dir) / task}; run `dvc repro` or `mmfp evaluate --out`")
            df = collect_from_files(files)
        summary = summarise(df, task)
        previous_csv = Path(args.out) / f"{task}.csv"
        if args.keep_previous and previous_csv.is_file():
            import pandas as pd

            summary = carry_over(summary, pd.read_csv(previous_csv), params["pipeline"]["methods"][task])
        paths = write_tables(summary, task, Path(args.out))
        for p in paths:
            print(f"wrote {p}")
        if args.readme:
            from mmfp.reporting.tables import update_readme

            update_readme(Path(args.readme), task, paths[1].read_text())
            print(f"updated the {task} table in {args.readme}")
    return 0


def _cmd_classifier(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.evaluation.classifiers import ClassifierConfig, load_or_train
    from mmfp.config import load_params, resolve_path

    params = load_params(args.params, args.overrides)
    _threads(params)
    task = tasks.check_task_name(args.task)
    if task == "toy2d":
        raise MMFPError("toy2d is scored geometrically; classifiers exist for pouring and waving")
    ev = params["evaluation"]
    out = Path(args.out) if args.out else resolve_path(params, ev["classifier_dir"]) / f"{task}.pt"
    raw = {k: tuple(v) if isinstance(v, list) else v for k, v in ev["classifier"].items()}
    _, acc = load_or_train(tasks.load(task, params), ClassifierConfig(**raw), out)
    print(json.dumps({"task": task, "held_out_augmented_accuracy": acc, "checkpoint": str(out)}))
    low = {k: v for k, v in acc.items() if v < 0.99}
    if low:
        print(f"warning: classifier accuracy below 99 % on augmented demos: {low}", file=sys.stderr)
    return 0


def _cmd_figures(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.reporting.figures import plot_comparison, plot_flow_evolution, plot_latent_codes, plot_latent_samples, representative_texts
    from mmfp.methods.base import load_checkpoint
    from mmfp.text.encoder import TextEncoder

    params = load_params(args.params, args.overrides)
    _threads(params)
    data = tasks.load(tasks.check_task_name(args.task), params)
    folder = Path(args.models)
    files = sorted(folder.glob(f"*/seed{args.seed}.pt"))
    if not files:
        raise MMFPError(f"no checkpoints {folder}/<method>/seed{args.seed}.pt; train first (dvc repro)")
    enc = TextEncoder.from_params(params)
    models = {f.parent.name: load_checkpoint(f).attach_text_encoder(enc) for f in files}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [plot_comparison(data, models, out / "comparison.png")]
    if "mmfp" in models:
        m = models["mmfp"]
        texts = [s.text for s in data.texts]
        with __import__("torch").no_grad():
            written.append(plot_latent_codes(m.encode(data.trajectories), data, out / "mmfp_latent_and_text.png",
                                             m.text_embedding(texts), texts))
        written.append(plot_latent_samples(m, data, representative_texts(data), out / "mmfp_latent_samples.png"))
        written.append(plot_flow_evolution(m, data, representative_texts(data)[0], out / "mmfp_flow_evolution.png"))
    for p in written:
        print(f"wrote {p}")
    return 0


def _storage(params: dict, url: str | None) -> str:
    from mmfp.config import resolve_path

    if url:
        return url
    default = params.get("study", {}).get("storage", "journal:studies/optuna.journal")
    if default.startswith("sqlite:///") and not default.startswith("sqlite:////"):
        default = "sqlite:///" + str(resolve_path(params, default[len("sqlite:///"):]).resolve())
    if default.startswith("journal:"):
        default = "journal:" + str(resolve_path(params, default[len("journal:"):]).resolve())
    return default


def _cmd_study(args: argparse.Namespace) -> int:
    import subprocess

    from mmfp.config import load_params
    from mmfp.tuning.study import get_study, open_study, optimize, parent_run, study_names, trial_params

    overrides = getattr(args, "overrides", [])
    trial_command = args.study_command in ("launch", "worker")
    # trials apply --set after the study's budget (so a user can shrink or grow it): keep them aside
    params = load_params(args.params, [] if trial_command else overrides)
    if trial_command:
        params["_overrides"] = list(overrides)
    storage = _storage(params, args.storage)
    c = args.study_command
    if c == "list":
        import optuna

        from mmfp.tuning.study import storage_for

        for summary in optuna.get_all_study_summaries(storage=storage_for(storage)):
            best = summary.best_trial.value if summary.best_trial is not None else None
            print(f"{summary.study_name:24s} trials={summary.n_trials:4d} best={best}")
        if not study_names():
            print("no study definitions")
        return 0
    defn = get_study(args.name)
    if c in ("launch", "worker"):
        trial_params(defn, params, {})  # a bad --set key fails here, before any trial
        _threads(params)
        if c == "launch" and args.workers > 1:
            if storage.startswith("sqlite"):
                raise MMFPError("SQLite is not for parallel workers: pass --storage postgresql://... or journal:FILE")
            parent = parent_run(params, defn)
            open_study(defn, storage)  # create it once before the workers race
            base = [sys.executable, "-m", "mmfp.cli", "study", "worker", args.name, "--storage", storage,
                    "--parent-run", parent] + (["--params", args.params] if args.params else [])
            for o in args.overrides:
                base += ["--set", o]
            if args.n_trials is not None:
                base += ["--n-trials", str(args.n_trials)]
            if args.timeout is not None:
                base += ["--timeout", str(args.timeout)]
            procs = [subprocess.Popen(base) for _ in range(args.workers)]
            codes = [p.wait() for p in procs]
            if any(codes):
                raise MMFPError(f"a study worker failed (exit codes {codes})")
            study = open_study(defn, storage)
        else:
            from mmfp.tuning.study import worker_id

            study = optimize(defn, params, storage, args.n_trials, args.timeout, args.parent_run,
                             worker_salt=worker_id() if c == "worker" else "")
        states = [t.state.name for t in study.trials]
        print(json.dumps({"study": defn.name, "trials": len(states), **{s: states.count(s) for s in sorted(set(states))}}))
        return 0
    if c == "copy":
        from mmfp.tuning.study import copy_study

        n = copy_study(defn.name, storage, args.to)
        print(f"copied study {defn.name} ({n} trials) to {args.to}")
        return 0
    study = open_study(defn, storage)
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    if not complete:
        raise MMFPError(f"study {defn.name} has no completed trial yet; run `mmfp study launch {defn.name}`")
    if c == "best":
        from mmfp.tuning.study import trial_params  # noqa: F401  (same override semantics as the trials)

        best = study.best_trials[0] if len(defn.directions) > 1 else study.best_trial
        values = defn.suggest(_FixedTrial(best.params))
        out = Path(params["_params_dir"]) / "studies" / "best" / f"{defn.name}.yaml"
        out.parent.mkdir(parents=True, exist_ok=True)
        import yaml

        out.write_text(yaml.safe_dump({"study": defn.name, "trial": best.number, "values": list(best.values),
                                       "overrides": values}, sort_keys=False))
        print(json.dumps({"trial": best.number, "values": best.values, "params": best.params}, indent=1))
        print(f"wrote {out}")
        if args.apply:
            _apply_overrides(Path(params["_params_dir"]) / "params.yaml", values)
            print("applied to params.yaml (the pipeline reruns the affected stages)")
        return 0
    from mmfp.tuning.plots import plot_study

    for p in plot_study(study, Path(args.out) / defn.name):
        print(f"wrote {p}")
    return 0


class _FixedTrial:
    """Replays a finished trial's params through a study's suggest function."""

    def __init__(self, values: dict) -> None:
        self.values = values

    def _get(self, name, *a, **k):
        return self.values[name]

    suggest_int = suggest_float = suggest_categorical = _get


def _apply_overrides(path: Path, values: dict) -> None:
    """Write dotted overrides into params.yaml, keeping its comments (ruamel round trip)."""
    from ruamel.yaml import YAML

    y = YAML()
    y.preserve_quotes = True
    y.width = 4096  # keep each line as written: no re-wrapping of untouched lines
    doc = y.load(path.read_text())
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    for dotted, value in values.items():
        node = doc
        parts = dotted.split(".")
        for part in parts[:-1]:
            if node.get(part) is None:
                node[part] = CommentedMap()
            node = node[part]
            if not node:  # an empty block such as `toy2d: {}` stays one flow-style line
                node.fa.set_flow_style()
        if isinstance(value, list):
            value = CommentedSeq(value)
            value.fa.set_flow_style()
        node[parts[-1]] = value
    tmp = path.with_suffix(".yaml.tmp")
    with open(tmp, "w") as fh:
        y.dump(doc, fh)
    tmp.replace(path)


QUICK_PROFILE = {
    "seeds": "[0]",
    "manifold.default.steps": "300",
    "methods.mmfp.default.steps": "300",
    "evaluation.n_samples": "20",
    "evaluation.classifier.steps": "300",
}


def _cmd_quick_profile(args: argparse.Namespace) -> int:
    from mmfp.config import load_params

    params = load_params()
    flags = dict(QUICK_PROFILE)
    for name, node in params.get("methods", {}).items():
        if isinstance(node, dict) and "default" in node and "steps" in node["default"]:
            flags[f"methods.{name}.default.steps"] = "300"
    print(" ".join(f"-S {k}={v}" for k, v in flags.items()))
    return 0


def _cmd_methods(args: argparse.Namespace) -> int:
    from mmfp.methods.base import get_method, method_names

    for name in method_names():
        cls = get_method(name)
        print(f"{name:20s} {', '.join(cls.tasks)}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from mmfp.config import load_params
    from mmfp.pipeline.runner import check_supported, train_method

    params = load_params(args.params, args.overrides)
    _threads(params)
    check_supported(args.method, args.task)
    run_id = train_method(params, args.task, args.method, args.seed, progress=not args.no_progress,
                          out=Path(args.out) if args.out else None,
                          manifold_path=Path(args.manifold) if args.manifold else None)
    print(run_id)
    return 0


def _threads(params: dict) -> None:
    import torch

    torch.set_num_threads(int(params.get("threads", 1)))


def _check_out(path: str | None, suffix: str, flag: str, create_parent: bool = False) -> Path | None:
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise MMFPError(f"{flag} {p}: give a {suffix} file name")
    if create_parent:
        p.parent.mkdir(parents=True, exist_ok=True)
    elif not p.parent.exists():
        raise MMFPError(f"{flag} {p}: folder {p.parent} does not exist")
    return p


def _cmd_sample(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.pipeline.runner import load_model
    from mmfp.text.encoder import check_text

    check_text(args.text)
    if args.n < 1:
        raise MMFPError(f"-n {args.n}: the number of samples must be >= 1")
    out = _check_out(args.out, ".npz", "--out")
    plot = _check_out(args.plot, ".png", "--plot")
    params = load_params(args.params, args.overrides)
    _threads(params)
    model, run_id = load_model(params, tasks.check_task_name(args.task), args.method, args.run,
                               Path(args.checkpoint) if args.checkpoint else None)
    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.methods.mmfp import MMFP

    text_dtype = str(params.get("sampling", {}).get("text_dtype", "float32"))
    sampler = FastSampler(model, text_dtype) if isinstance(model, MMFP) else model  # fewer ops (see the module)
    x = sampler.sample([args.text], args.n, torch.Generator().manual_seed(args.seed))[0]
    if out is not None:
        tmp = out.with_suffix(".tmp.npz")
        np.savez(tmp, trajectories=x.numpy(), text=np.array(args.text), task=np.array(args.task),
                 method=np.array(args.method), run_id=np.array(run_id))
        tmp.replace(out)
        print(f"wrote {out} ({tuple(x.shape)})")
    if plot is not None:
        from mmfp.reporting.figures import plot_samples

        data = tasks.load(args.task, params)
        plot_samples(data, [args.text], x[None], plot, n_show=min(args.n, 30), title=f"{args.method} (run {run_id[:8]})")
        print(f"wrote {plot}")
    if out is None and plot is None:
        print(f"sampled {tuple(x.shape)} from run {run_id}; pass --out FILE.npz or --plot FILE.png to keep them")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.evaluation.protocol import evaluate, texts_from_file
    from mmfp.pipeline.runner import load_model

    params = load_params(args.params, args.overrides)
    _threads(params)
    task = tasks.check_task_name(args.task)
    from mmfp.pipeline.runner import check_supported

    check_supported(args.method, task)
    out = _check_out(args.out, ".json", "--out", create_parent=True)
    data = tasks.load(task, params)
    texts = texts_from_file(Path(args.texts), data) if args.texts else None
    model, run_id = load_model(params, task, args.method, args.run, Path(args.checkpoint) if args.checkpoint else None)
    result = evaluate(model, data, params, texts, progress=not args.no_progress)
    run_id = run_id or model.meta.get("run_id", "")
    seed = model.meta.get("seed")
    if seed is None and run_id:
        from mmfp.pipeline import tracking

        seed = int(tracking.get_run(params, run_id).data.tags.get("seed", 0))
    blob = {"task": task, "method": args.method, "seed": int(seed or 0), "run_id": run_id, **result.to_json()}
    if not args.no_mlflow and run_id:
        from mmfp.pipeline.evaluation_runs import log_evaluation

        log_evaluation(params, task, args.method, run_id, blob)
    text = json.dumps(blob, indent=1)
    if out is not None:
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(text)
        tmp.replace(out)
        print(f"wrote {out}")
    else:
        summary = {k: blob[k] for k in ("mmd", "robust_mmd", "accuracy", "jerk", "sample_ms")}
        print(json.dumps(summary, indent=1))
    return 0


def _cmd_data(args: argparse.Namespace) -> int:
    from mmfp.config import load_params

    params = load_params(args.params, args.overrides)
    if args.data_command == "import-pouring":
        from mmfp.tasks.pouring import import_pouring

        raw = Path(args.raw_dir)
        if not raw.is_dir():
            raise MMFPError(f"RAW_DIR {raw} is not a folder; give the folder holding the upstream *.pkl files")
        cfg = params["tasks"]["pouring"]
        out = import_pouring(raw, Path(args.out_dir), int(cfg["T"]), float(cfg["rotation_tolerance"]))
        print(f"wrote {out / 'pouring.npz'} and {out / 'texts.json'}")
        return 0

    from mmfp import tasks
    from mmfp.core.plotting import plot_demonstrations

    data = tasks.load(tasks.check_task_name(args.task), params)
    if args.data_command == "plot":
        out = Path(args.out)
        if out.suffix.lower() != ".png":
            raise MMFPError(f"--out {out}: give a .png file name")
        plot_demonstrations(data, out)
        print(f"wrote {out}")
        return 0
    from mmfp.tasks.export import write_task_folder

    out_dir = write_task_folder(data, Path(args.out))
    print(f"wrote {out_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        commands = {"data": _cmd_data, "train": _cmd_train, "sample": _cmd_sample, "evaluate": _cmd_evaluate,
                    "methods": _cmd_methods, "classifier": _cmd_classifier, "figures": _cmd_figures,
                    "quick-profile": _cmd_quick_profile, "study": _cmd_study, "train-manifold": _cmd_train_manifold, "embed": _cmd_embed,
                    "report": _cmd_report}
        if args.command in commands:
            return commands[args.command](args)
        raise MMFPError(f"unknown command {args.command!r}")
    except MMFPError as exc:
        print(f"mmfp: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("mmfp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
