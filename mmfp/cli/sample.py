"""``mmfp sample``: trajectories for a text, to an ``.npz`` and/or a picture."""

from __future__ import annotations

import argparse
from pathlib import Path

from mmfp.cli.common import add_common, check_out, load, sampling_set, threads


def add_parser(sub) -> None:
    sample = sub.add_parser("sample", help="generate trajectories for a text")
    sample.add_argument("--task", required=True)
    sample.add_argument("--method", required=True)
    sample.add_argument("--run", default=None, help="MLflow run id (default: newest finished run)")
    sample.add_argument("--checkpoint", default=None, help="a checkpoint file instead of a run")
    sample.add_argument("--text", required=True)
    sample.add_argument("-n", type=int, default=100,
                        help="number of samples (drawn in chunks of sampling.chunk_size, streamed to --out; a request "
                             "that would not fit in memory or on disk is refused)")
    sample.add_argument("--seed", type=int, default=0)
    sample.add_argument("--out", default=None, help="write trajectories to FILE.npz")
    sample.add_argument("--plot", default=None, help="draw the samples to FILE.png")
    add_common(sample)
    sample.set_defaults(handler=cmd_sample)


def cmd_sample(args: argparse.Namespace) -> int:
    from mmfp.errors import MMFPError
    from mmfp.pipeline.inference import sample_text
    from mmfp.text.encoder import check_text

    check_text(args.text)
    if args.n < 1:
        raise MMFPError(f"-n {args.n}: the number of samples must be >= 1")
    out = check_out(args.out, ".npz", "--out")
    plot = check_out(args.plot, ".png", "--plot")
    params = load(args)
    threads(params)
    s = sample_text(params, args.task, args.method, args.text, args.n, args.seed, args.run,
                    Path(args.checkpoint) if args.checkpoint else None, out, plot,
                    sampling=sampling_set(args, params, args.task, args.method))
    if s.npz is not None:
        print(f"wrote {s.npz} ({tuple(s.shape)})")
    if s.png is not None:
        print(f"wrote {s.png}")
    if s.npz is None and s.png is None:
        print(f"sampled {tuple(s.shape)} from run {s.run_id}; pass --out FILE.npz or --plot FILE.png to keep them")
    if s.ood_score is not None:
        print(f"text OOD score {s.ood_score:.2f} ({'out of' if s.ood_score > 1 else 'within'} the training texts' "
              "region; > 1 is out of distribution)")
    if s.redrawn:
        print(f"{s.redrawn} invalid motion(s) were drawn again (sampling.max_redraws)")
    return 0
