"""The benchmark suite in one command: limits, scaling, latency and memory, each in its own process.

    python benchmarks/run_all.py [--only latency memory] [--skip scaling]

Writes ``reports/benchmarks/{limits,scaling,latency,memory}.md`` and ``reports/benchmarks/scaling.png`` (each starts
with the CPU, threads, torch version and commit it was measured on) and prints each benchmark's figures and the
wall time of each. Run it on an otherwise idle machine: the figures are wall-clock times. Models: the newest
finished MLflow run of each (task, method) when there is one (after ``dvc repro``), else an untrained model of the
configured architecture, which costs the same (each report names which). ``fast_path_accuracy.py`` (the evaluation
protocol on trained checkpoints, minutes per task) is not part of the suite.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SUITE = ("limits", "scaling", "latency", "memory")  # cheapest first; each writes reports/benchmarks/<name>.md


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=SUITE, default=None)
    ap.add_argument("--skip", nargs="+", choices=SUITE, default=[])
    args = ap.parse_args(argv)
    chosen = [name for name in (args.only or SUITE) if name not in args.skip]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}
    spent: dict[str, float] = {}
    failed: list[str] = []
    start = time.perf_counter()
    for name in chosen:
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run([sys.executable, str(HERE / f"{name}.py")], cwd=HERE.parent, env=env).returncode
        spent[name] = time.perf_counter() - t0
        if rc != 0:
            failed.append(f"{name} (exit {rc})")
    total = time.perf_counter() - start
    print("\n" + "  ".join(f"{name} {seconds:.0f} s" for name, seconds in spent.items()) + f"  total {total:.0f} s")
    if failed:
        print(f"run_all: failed: {', '.join(failed)}; the reports of the others were written", file=sys.stderr)
        return 1
    print("reports in reports/benchmarks/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
