"""``dvc repro`` with one ``dvc.lock`` write per run: ``python -m mmfp.pipeline.dvc_repro [dvc repro arguments]``.

DVC rewrites ``dvc.lock`` after every stage of a ``dvc repro``: it parses the whole file with ruamel's round-trip
YAML loader and dumps it again. One parse of the quick profile's 64 KB lock file took 0.37 s on a 2-core EPYC
host, so a run that restores or runs n stages costs O(n^2): restoring the quick check's 59 stages from the
run-cache took 40.2 s one lock write per stage and 29.5 s with one write, and the full pipeline has 2.5 times as
many stages.

This runs DVC's own command line, with the lock entries of the stages that one ``repro`` reproduced gathered and
written once when it ends (also when it fails or is interrupted), inside DVC's repository lock: the same entries,
in the same order, as DVC writes one by one. DVC reads ``dvc.lock`` once, when it loads the pipeline, so nothing it
decides in the run depends on when the file is written. A killed run (SIGKILL) leaves the lock file as it was before
the run; its stages' outputs are in the cache and the run-cache, so the next ``dvc repro`` restores them.

Used by ``mmfp repro`` for every stage in a worker's workspace and for the closing ``dvc repro``
(:mod:`mmfp.pipeline.parallel`).
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Any, Iterator


@contextmanager
def one_lock_write_per_repro() -> Iterator[None]:
    """While active, each ``Repo.reproduce`` writes ``dvc.lock`` once, at its end."""
    from dvc import dvcfile
    from dvc.repo import reproduce as repro_module

    write_now = dvcfile.Lockfile.dump_stages
    reproduce_stages = repro_module._reproduce
    pending: list[dict[str, Any]] = []  # one entry per lock file: {"lockfile", "stages", "kwargs"}

    def gather(self, stages, **kwargs):
        for entry in pending:
            if entry["lockfile"].path == self.path and entry["kwargs"] == kwargs:
                entry["stages"].extend(stages)
                return
        pending.append({"lockfile": self, "stages": list(stages), "kwargs": kwargs})

    def reproduce_then_write(*args, **kwargs):
        dvcfile.Lockfile.dump_stages = gather
        try:
            return reproduce_stages(*args, **kwargs)
        finally:
            dvcfile.Lockfile.dump_stages = write_now
            while pending:
                entry = pending.pop(0)
                latest: dict[str, Any] = {}
                for stage in entry["stages"]:  # a stage dumped twice keeps its last state, at its first place
                    latest[stage.name] = stage
                write_now(entry["lockfile"], list(latest.values()), **entry["kwargs"])

    repro_module._reproduce = reproduce_then_write
    try:
        yield
    finally:
        repro_module._reproduce = reproduce_stages


def main(argv: list[str] | None = None) -> int:
    """``dvc repro *argv`` in this process, with :func:`one_lock_write_per_repro`; DVC's exit status."""
    from dvc.cli import main as dvc_main

    with one_lock_write_per_repro():
        return int(dvc_main(["repro", *(sys.argv[1:] if argv is None else argv)]) or 0)


if __name__ == "__main__":
    sys.exit(main())
