"""``mmfp data plot | build | import-pouring`` and ``mmfp embed``: demonstrations and their texts."""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

from mmfp.cli.common import Parser, add_common, load
from mmfp.errors import MMFPError


def add_parser(sub) -> None:
    data = sub.add_parser("data", help="build, plot and import demonstration data")
    dsub = data.add_subparsers(dest="data_command", parser_class=Parser, required=True)
    plot = dsub.add_parser("plot", help="draw a task's demonstrations")
    plot.add_argument("--task", required=True)
    plot.add_argument("--out", required=True, help="PNG file")
    add_common(plot)
    build = dsub.add_parser("build", help="write a task's demonstrations, texts and figure to a folder")
    build.add_argument("--task", required=True)
    build.add_argument("--out", required=True, help="output folder")
    add_common(build)
    imp = dsub.add_parser("import-pouring", help="convert the upstream pouring pickles (NumPy arrays only)")
    imp.add_argument("raw_dir")
    imp.add_argument("out_dir")
    add_common(imp)
    for p in (plot, build, imp):
        p.set_defaults(handler=cmd_data)

    emb = sub.add_parser("embed", help="encode a task's texts once into the embedding cache")
    emb.add_argument("--task", required=True)
    emb.add_argument("--out", required=True, help="JSON summary (texts, model, dim)")
    add_common(emb)
    emb.set_defaults(handler=cmd_embed)


def cmd_data(args: argparse.Namespace) -> int:
    params = load(args)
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
    data = tasks.load(tasks.check_task_name(args.task, params), params)
    if args.data_command == "plot":
        out = Path(args.out)
        if out.suffix.lower() != ".png":
            raise MMFPError(f"--out {out}: give a .png file name")
        data.task.plot_demonstrations(data, out)
        print(f"wrote {out}")
        return 0
    from mmfp.tasks.export import write_task_folder

    out_dir = write_task_folder(data, Path(args.out))
    print(f"wrote {out_dir}")
    return 0


def cmd_embed(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.text.encoder import TextEncoder

    params = load(args)
    data = tasks.load(tasks.check_task_name(args.task, params), params)
    texts = [s.text for s in data.texts]
    texts += [p for t in texts for p in data.training_paraphrases(t)] + [p for t in texts for p in data.paraphrases_heldout[t]]
    enc = TextEncoder.from_params(params, data.name, data)
    vecs = enc.encode(texts)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"task": data.name, "model": enc.model_name, "dim": int(vecs.shape[1]),
                               "n_texts": len(texts), "norm_mean": round(float(vecs.norm(dim=1).mean()), 6),
                               # the vectors themselves: a stage downstream reruns when any of them changes
                               "vectors_sha256": hashlib.sha256(vecs.numpy().tobytes()).hexdigest()},
                              indent=1))  # deterministic: a DVC dependency of every training stage
    tmp.replace(out)
    print(f"{len(texts)} texts of {data.name} embedded ({enc.n_model_calls} new) -> {out}")
    return 0
