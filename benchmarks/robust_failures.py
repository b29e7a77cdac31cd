"""Held-out paraphrases whose samples miss an accuracy target, averaged over seeds, from evaluation JSON files.

    python benchmarks/robust_failures.py metrics/pouring/mmfp/seed*.json --target both=0.97 --target style=0.97
    python benchmarks/robust_failures.py eval0.json eval1.json --target path=0.99 --target passage=0.97

Reads the ``per_text`` rows of ``mmfp evaluate --out`` (or the pipeline's metrics files), keeps the held-out
paraphrases (group "robust"), averages each accuracy column over the files and prints, per sentence below a target,
the attributes it names, the columns below target and its mean OOD score (``> 1``: outside the training texts).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path, help="evaluation JSON files (one per seed)")
    ap.add_argument("--target", action="append", default=[], metavar="COLUMN=SHARE",
                    help="accuracy target of a column, e.g. both=0.97 (repeatable)")
    args = ap.parse_args()
    targets = {}
    for item in args.target:
        column, _, share = item.partition("=")
        try:
            targets[column] = float(share)
        except ValueError:
            ap.error(f"--target {item!r}: give COLUMN=SHARE, e.g. both=0.97")
    acc: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    ood: dict[str, list[float]] = defaultdict(list)
    names: dict[str, dict[str, str]] = {}
    for f in args.files:
        try:
            rows = json.loads(f.read_text())["per_text"]
        except (OSError, ValueError, KeyError) as exc:
            ap.error(f"{f}: not an evaluation JSON with per_text rows ({type(exc).__name__})")
        for r in rows:
            if r.get("group") != "robust":
                continue
            names[r["text"]] = r["attributes"]
            if "ood_score" in r:
                ood[r["text"]].append(float(r["ood_score"]))
            for key, value in r.items():
                if key.startswith("acc_"):
                    acc[r["text"]][key[4:]].append(float(value))
    below = 0
    for text, columns in acc.items():
        misses = {c: sum(v) / len(v) for c, v in columns.items() if c in targets and sum(v) / len(v) < targets[c]}
        if not misses:
            continue
        below += 1
        attrs = ", ".join(f"{k}={v}" for k, v in names[text].items()) or "no attribute"
        score = f"; OOD {sum(ood[text]) / len(ood[text]):.2f}" if ood[text] else ""
        print(f"- {text!r} ({attrs}): " + ", ".join(f"{c} {100 * v:.1f} %" for c, v in misses.items()) + score)
    print(f"{below} of {len(acc)} held-out sentences below target ({len(args.files)} file(s))")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
