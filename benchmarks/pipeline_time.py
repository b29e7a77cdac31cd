"""The README's main command, timed from a clean clone.

    python benchmarks/pipeline_time.py            # the whole pipeline -> reports/benchmarks/pipeline.md
    python benchmarks/pipeline_time.py --quick    # the quick check    -> reports/benchmarks/pipeline_quick.md

Clones the repository's committed HEAD into a temporary folder, runs the README's main command there (the first
command of its Set-up section: a fresh virtual environment, the install, then ``mmfp repro``; with ``--quick`` the
same with ``mmfp quick-check``), and writes a report: the total wall time, the install, every stage with its wall
and CPU seconds and the worker that ran it (``artifacts/pipeline/stages.json`` of the run), the cores and the
commit. Beside the report, ``<report>.stages.json`` keeps each stage's wall and CPU seconds: ``mmfp repro`` orders
its stages by such a record (``pipeline.stage_times``). ``--keep`` keeps the clone (its outputs: models, metrics,
tables) and prints where it is. ``--seeds 0`` runs the same pipeline for fewer seeds (the clone's ``params.yaml``
``seeds``; report ``pipeline_seeds-0.md``): every stage kind once per seed, to measure a host before the full run.
Stopping the script (Ctrl-C, SIGTERM) stops the whole command with it: every stage, worker and forkserver it started.

A run longer than one sitting can be stopped and resumed: a stopped run keeps its clone, and

    python benchmarks/pipeline_time.py --resume CLONE

runs ``mmfp repro`` there again (the clone's virtual environment, no new install). What the first part finished is
restored from the run-cache, not recomputed. The report then adds the parts' wall times (each from the script's
start to its end, kept in ``CLONE/.dvc/tmp/pipeline-time.json``), lists every stage with the part that computed
it, and says how long the restores took.

The committed ``dvc.lock`` records the hashes of every output of the run that wrote the tables. In a clone, DVC
therefore skips a stage whose inputs were rebuilt with those same hashes (an evaluation whose model retrained
bit-identically: "didn't change, skipping"), and the report counts such stages apart. To time every stage's work,

    python benchmarks/pipeline_time.py --from-scratch       # (also with --resume CLONE: before that part)

removes the clone's ``dvc.lock`` first, so that every stage runs its command. Either way the report ends its
summary with the reproduction check: whether the run left ``metrics/`` and ``reports/tables/`` byte-identical to
the commit's, with every stage's output hashes in ``dvc.lock`` the ones the commit records.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, command_line, header, md_table, write_report  # noqa: E402

MAIN_COMMAND = "mmfp repro"
QUICK_COMMAND = "mmfp quick-check"
PARTS_FILE = Path(".dvc") / "tmp" / "pipeline-time.json"  # in the clone, ignored by git: the parts of one timing
RUNS_DIR = Path(".dvc") / "tmp" / "mmfp-repro"  # mmfp repro's per-run folders, each with its stages.jsonl
REPRODUCED_FILES = ("metrics", "reports/tables")  # committed results a run of the same commit must leave as is


def readme_main_command(readme: Path) -> str:
    """The first fenced bash command of the README that runs the pipeline (``... mmfp repro``)."""
    for block in re.findall(r"```bash\n(.*?)```", readme.read_text(encoding="utf-8"), flags=re.S):
        for line in block.splitlines():
            if line.strip().endswith(MAIN_COMMAND) and "pip install" in line:
                return line.strip()
    raise SystemExit(f"no set-up command ending in `{MAIN_COMMAND}` found in {readme.name}")


def pouring_dir() -> str:
    sys.path.insert(0, str(REPO))
    from mmfp.config import load_params, resolve_path

    params = load_params(REPO / "params.yaml")
    return str(resolve_path(params, params["tasks"]["pouring"]["data_dir"]).resolve())


def stage_kind(stage: str) -> str:
    return stage.split("@")[0]


def head_commit(clone: Path) -> str:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=clone, capture_output=True, text=True,
                          check=True).stdout.strip()


def resume_command(command: str) -> str:
    """The README's main command without its install steps (``python3.11 -m venv``, ``pip install``): what runs
    again in a kept clone whose virtual environment exists."""
    steps = [step.strip() for step in command.split("&&")]
    kept = [step for step in steps if not step.startswith(("python3.11 -m venv", "python3 -m venv", "pip install"))]
    if not kept or not kept[-1].endswith(MAIN_COMMAND):
        raise SystemExit(f"cannot derive a resume command from {command!r}")
    return " && ".join(kept)


def load_parts(clone: Path) -> dict:
    path = clone / PARTS_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit(f"{clone} has no {PARTS_FILE}: not a clone kept by this script's whole-pipeline timing") from None
    except ValueError as exc:
        raise SystemExit(f"{path} is not valid JSON ({exc}); it records the parts of a timed run") from None


def save_parts(clone: Path, blob: dict) -> None:
    path = clone / PARTS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(blob, indent=1) + "\n")
    tmp.replace(path)


def stage_history(clone: Path) -> list[dict]:
    """Every stage record of every ``mmfp repro`` run in the clone (their ``stages.jsonl``), in start order."""
    rows = []
    for f in sorted((clone / RUNS_DIR).glob("*/stages.jsonl")):
        rows += [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
    return sorted(rows, key=lambda r: r["started"])


def ran_command(record: dict) -> bool:
    """Whether a stage record ran the stage's command: not when DVC found its outputs already those its dvc.lock
    entry records ("didn't change, skipping") or restored them from the run-cache ("is cached - skipping run"),
    as the last lines of its log (``log_tail``) say. A record without a log tail counts as run."""
    tail = record.get("log_tail") or ""
    name = re.escape(record["stage"])
    return not re.search(rf"Stage '{name}' (didn't change, skipping|is cached - skipping run)", tail)


def merge_parts(history: list[dict], last: dict, parts: list[dict]) -> tuple[dict, float, float, str]:
    """(record, total wall s, install s, a sentence on the parts) for a run stopped and resumed: each stage's
    record from the part that computed it (its first success that ran the command, :func:`ran_command`); its other
    successes are run-cache restores. A stage no part ran (its outputs were current in every part) is listed with
    its first success. ``last`` is the final part's ``artifacts/pipeline/stages.json``; ``parts`` the
    started/ended times."""
    computed: dict[str, dict] = {}
    restores = []
    for r in history:
        if r["returncode"] != 0:
            continue
        held = computed.get(r["stage"])
        if held is None:
            computed[r["stage"]] = r
        elif ran_command(r) and not ran_command(held):
            restores.append(held)
            computed[r["stage"]] = r
        else:
            restores.append(r)
    unended = [k + 1 for k, p in enumerate(parts) if p.get("ended") is None]
    if unended:
        raise SystemExit(f"part {unended[0]} of this timing has no end time (its script was killed without a chance "
                         f"to record it); set its \"ended\" in {PARTS_FILE} from its log, or time the run anew")
    total = sum(p["ended"] - p["started"] for p in parts)
    first_stage = min((r["started"] for r in history), default=parts[0]["started"])
    install = max(0.0, first_stage - parts[0]["started"])
    record = {**last, "stages": sorted(computed.values(), key=lambda r: r["started"]), "wall_s": total - install}
    walls = ", ".join(f"{(p['ended'] - p['started']) / 60:.1f} min" for p in parts)
    commits = [p.get("commit", "")[:12] for p in parts]
    at = (f" at commits {', '.join(f'`{c}`' for c in commits)} (a resumed part runs the clone's checkout then)"
          if len(set(commits)) > 1 else "")
    note = (f"Run in {len(parts)} parts (stopped and resumed with `--resume`; part wall times {walls}, added "
            f"up){at}. The later parts restored {len(restores)} stage(s) that an earlier part had finished from the "
            f"run-cache, in {sum(r['wall_s'] for r in restores):.0f} s of stage time; the table lists each "
            "stage's computing run.")
    return record, total, install, note


def lock_stages(text: str) -> dict[str, dict]:
    """The stage entries of a ``dvc.lock``'s text, by name."""
    import yaml

    return (yaml.safe_load(text) or {}).get("stages") or {}


def _outputs(entry: dict | None) -> dict[str, str]:
    """``{output path: md5}`` of one ``dvc.lock`` stage entry."""
    return {o["path"]: str(o.get("md5")) for o in (entry or {}).get("outs") or []}


def _inputs(entry: dict | None) -> dict:
    """What one ``dvc.lock`` stage entry records of its inputs: everything but its outputs (command, dependency
    and parameter hashes)."""
    return {k: v for k, v in (entry or {}).items() if k != "outs"}


def _owner(path: str, stages: dict[str, dict]) -> str | None:
    """The stage whose output ``path`` is (the file itself or a folder above it), by ``dvc.lock``."""
    for name, entry in stages.items():
        if any(path == out or path.startswith(out.rstrip("/") + "/") for out in _outputs(entry)):
            return name
    return None


def reproduction(clone: Path, files: tuple[str, ...] = REPRODUCED_FILES) -> str:
    """A sentence on whether the run reproduced the commit's results: ``files`` (the metrics files, the tables)
    byte-identical to the commit's, and every output hash of every stage in ``dvc.lock`` the same. A stage whose
    recorded input hashes alone differ (e.g. the resolved files of a commit that changed only what they hash) is
    reproduced and counted apart. A stage whose inputs differ from those the committed ``dvc.lock`` records (the
    commit changed its code or parameters after that lock was written, or an upstream output changed with them) is
    expected to compute other outputs: those outputs, and the files among ``files`` they own, are listed as
    recomputed, not as a failure; only a stage with the recorded inputs and other outputs (or a changed file no
    such stage explains) is not reproduced."""
    proc = subprocess.run(["git", "status", "--porcelain", "--", *files], cwd=clone, capture_output=True, text=True)
    committed = subprocess.run(["git", "show", "HEAD:dvc.lock"], cwd=clone, capture_output=True, text=True)
    lock = clone / "dvc.lock"
    if proc.returncode != 0 or committed.returncode != 0 or not lock.is_file():
        return ""
    changed = sorted({line[3:].strip() for line in proc.stdout.splitlines() if line.strip()})
    before, after = lock_stages(committed.stdout), lock_stages(lock.read_text())
    names = before.keys() | after.keys()
    new_inputs = {n for n in names if _inputs(before.get(n)) != _inputs(after.get(n))}
    differ = sorted(n for n in names if _outputs(before.get(n)) != _outputs(after.get(n)))
    inputs_only = len(new_inputs) - len(set(differ) & new_inputs)
    recomputed = [n for n in differ if n in new_inputs]
    unexplained = [n for n in differ if n not in new_inputs]
    expected_files = [f for f in changed if _owner(f, after) in new_inputs]
    unexplained_files = [f for f in changed if f not in expected_files]

    def shown(items: list[str]) -> str:
        return ", ".join(f"`{c}`" for c in items[:12]) + (f" and {len(items) - 12} more" if len(items) > 12 else "")

    if not changed and not differ:
        out = (f"**Reproduced**: after the run every metrics file and table (`{'`, `'.join(files)}`) is "
               f"byte-identical to the commit's, and every output hash of the {len(after)} stages in `dvc.lock` is "
               "the one the commit records")
        if inputs_only:
            out += (f"; {inputs_only} stage(s) of `dvc.lock` record other input hashes (what they read was resolved "
                    "anew), with the same outputs")
        return out + "."
    moved = (f"{len(recomputed)} stage(s) read other inputs than the committed `dvc.lock` records (this commit's code "
             f"or parameters, or an upstream output that changed with them) and computed other outputs: "
             f"{shown(recomputed)}" + (f"; the {len(expected_files)} file(s) of theirs that differ from the commit's: "
                                       f"{shown(expected_files)}" if expected_files else ""))
    if not unexplained and not unexplained_files:
        kept = len(after) - len(recomputed)
        return (f"**Reproduced where the inputs are the commit's**: the {kept} other stage(s) of `dvc.lock` left the "
                f"output hashes the commit records; {moved}.")
    parts = []
    if unexplained_files:
        parts.append(f"{len(unexplained_files)} file(s) differ from the commit's: {shown(unexplained_files)}")
    if unexplained:
        parts.append(f"{len(unexplained)} stage(s) of `dvc.lock` have other output hashes: {shown(unexplained)}")
    return "**Not reproduced**: " + "; ".join(parts) + "." + (f" Expected to differ: {moved}." if recomputed else "")


def report(record: dict, total_s: float, install_s: float, command: str, cmdline: str, quick: bool,
           commit: str, seeds: list[int] | None = None, note: str = "", reproduced: str = "") -> str:
    stages = record["stages"]
    not_run = [s["stage"] for s in stages if not ran_command(s)]
    if not_run:
        note = (note + " " if note else "") + (
            f"{len(not_run)} stage(s) did not run their command: DVC found their outputs already those the committed "
            "`dvc.lock` records (the upstream outputs they read had been rebuilt with the same hashes), so their "
            "times are DVC's check alone.")
    cpu = sum(s["cpu_s"] for s in stages)
    kinds: dict[str, list[dict]] = defaultdict(list)
    for s in stages:
        kinds[stage_kind(s["stage"])].append(s)
    t0 = min((s["started"] for s in stages), default=0.0)
    title = "The quick check from a clean clone" if quick else "The whole pipeline from a clean clone"
    if seeds:
        title += f", seeds {seeds} only"
    lines = [header(title, cmdline, commit),
             f"Command (the README's, run in a fresh clone of commit `{commit[:12]}`"
             + (f", with the clone's params.yaml set to `seeds: {seeds}`" if seeds else "") + "):",
             "", f"    {command}", "",
             f"**Total: {total_s / 60:.1f} min wall** ({total_s:.0f} s): install and start {install_s:.0f} s, "
             f"`{QUICK_COMMAND if quick else MAIN_COMMAND}` {record['wall_s']:.0f} s, of which the closing "
             f"`dvc repro` (every stage restored from the run-cache, dvc.lock written) {record['final_dvc_repro_s']:.0f} s. "
             f"{len(stages)} stages on {record['workers']} worker(s) ({record['scheduler']}), {record['cpu_count']} "
             f"logical CPUs; stage CPU {cpu / 60:.1f} min in all ({cpu / max(record['wall_s'], 1e-9):.2f} cores busy "
             "on average).", "", *([note, ""] if note else []), *([reproduced, ""] if reproduced else []),
             "Each stage's time is its `dvc repro <stage>` in a worker's workspace: DVC's own work (restoring "
             "upstream outputs from the run-cache, hashing, the lock file) plus the stage command.", "",
             "## By kind of stage", "",
             md_table(["kind", "stages", "wall s (sum)", "CPU s (sum)", "longest s"],
                      [[k, len(v), round(sum(s["wall_s"] for s in v)), round(sum(s["cpu_s"] for s in v)),
                        round(max(s["wall_s"] for s in v))] for k, v in sorted(kinds.items(),
                                                                             key=lambda kv: -sum(s["wall_s"] for s in kv[1]))]),
             "", "## Every stage, in start order", "",
             md_table(["stage", "start s", "wall s", "CPU s", "worker"],
                      [[s["stage"], round(s["started"] - t0), round(s["wall_s"], 1), round(s["cpu_s"], 1),
                        f"pid {s['pid']}"] for s in stages]), ""]
    return "\n".join(lines)


def set_seeds(params_file: Path, seeds: list[int]) -> None:
    """Replace the top-level ``seeds: [...]`` line of a params.yaml (the clone's), keeping the rest verbatim."""
    text = params_file.read_text(encoding="utf-8")
    new, count = re.subn(r"(?m)^seeds:\s*\[[^\]]*\]", f"seeds: [{', '.join(map(str, seeds))}]", text)
    if count != 1:
        raise SystemExit(f"{params_file.name}: no single top-level `seeds: [...]` line to replace")
    params_file.write_text(new, encoding="utf-8")


def stage_times(record: dict, source: str) -> dict:
    """The stage record's names and times only (its log paths name the temporary clone)."""
    rows = [{"stage": r["stage"], "wall_s": round(float(r["wall_s"]), 1), "cpu_s": round(float(r["cpu_s"]), 1)}
            for r in record["stages"]]
    return {"source": source, "stages": rows}


def run_command(command: str, cwd: Path, env: dict[str, str]) -> int:
    """Run ``bash -c command`` in its own process group and wait; if this script is interrupted or terminated,
    the whole group (the command, its stage workers and their forkservers) is terminated too, then killed."""
    proc = subprocess.Popen(["bash", "-c", command], cwd=cwd, env=env, start_new_session=True)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        for sig, grace in ((signal.SIGTERM, 30), (signal.SIGKILL, 5)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=grace)
                break
            except subprocess.TimeoutExpired:
                continue
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="time the quick check instead of the whole pipeline")
    ap.add_argument("--keep", action="store_true", help="keep the clone")
    ap.add_argument("--seeds", type=lambda v: [int(x) for x in v.split(",")], default=None,
                    help="comma-separated seeds instead of params.yaml's (e.g. 0): a cheaper measuring run")
    ap.add_argument("--resume", type=Path, metavar="CLONE",
                    help="run the main command again in a clone kept by a stopped timing and report all parts")
    ap.add_argument("--from-scratch", action="store_true",
                    help="remove the clone's committed dvc.lock first, so that every stage runs its command (not "
                         "only those whose inputs differ from the committed run's); the reproduction check then "
                         "compares the rewritten dvc.lock's output hashes, the metrics and the tables with the "
                         "commit's")
    args = ap.parse_args(argv)
    if args.quick and (args.seeds or args.from_scratch):
        raise SystemExit("--seeds and --from-scratch apply to the whole pipeline, not to --quick")
    if args.resume and (args.quick or args.seeds):
        raise SystemExit("--resume continues a kept clone as it was started; give no --quick or --seeds with it")
    try:  # the report's header (matmul rate, torch version) is measured here, after the run: fail before it
        import torch  # noqa: F401
    except ImportError:
        raise SystemExit("pipeline_time.py: torch is not importable here; run it in the project's virtual "
                         "environment (. .venv/bin/activate), which also writes the report") from None
    if args.resume:
        return resume(args.resume.resolve(), argv, args.from_scratch)
    command = readme_main_command(REPO / "README.md")
    if args.quick:
        command = command.removesuffix(MAIN_COMMAND) + QUICK_COMMAND
    clone = Path(tempfile.mkdtemp(prefix="mmfp-pipeline-time-"))
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        commit = head_commit(clone)
        env = clone_env()
        if args.seeds:
            set_seeds(clone / "params.yaml", args.seeds)
        if args.from_scratch:
            (clone / "dvc.lock").unlink(missing_ok=True)
        print(f"clone: {clone}\ncommand: {command}", flush=True)
        parts = {"commit": commit, "command": command, "seeds": args.seeds, "quick": args.quick,
                 "parts": [{"started": time.time(), "ended": None, "returncode": None, "commit": commit,
                            "from_scratch": args.from_scratch}]}
        save_parts(clone, parts)
        t0 = time.perf_counter()
        returncode = None
        try:
            returncode = run_command(command, clone, env)  # the whole command, once, as a user would
        finally:
            parts["parts"][-1].update(ended=time.time(), returncode=returncode)
            save_parts(clone, parts)
        total_s = time.perf_counter() - t0
        if returncode != 0:
            print(f"the main command failed (exit {returncode}) after {total_s:.0f} s; clone kept: {clone} "
                  f"(continue it with --resume {clone})")
            args.keep = True
            return 1
        ws = clone / ".cache" / "quick-check" if args.quick else clone
        record = json.loads((ws / "artifacts" / "pipeline" / "stages.json").read_text())
        install_s = total_s - record["wall_s"]  # venv, pip install and the start of the command
        checked = "" if args.quick or args.seeds else reproduction(clone)
        text = report(record, total_s, install_s, command, command_line("pipeline_time.py", argv), args.quick, commit,
                      args.seeds, scratch_note(parts["parts"]), checked)
        name = "pipeline_quick" if args.quick else "pipeline"
        if args.seeds:
            name += "_seeds-" + "-".join(map(str, args.seeds))
        path = write_report(name, text)
        times = path.with_suffix(".stages.json")  # what `mmfp repro` can order the stages by (pipeline.stage_times)
        times.write_text(json.dumps(stage_times(record, f"reports/benchmarks/{path.name}"), indent=1) + "\n")
        print(f"total {total_s / 60:.1f} min; wrote {path} and {times}")
        return 0
    except KeyboardInterrupt:
        args.keep = True  # a stopped run can be continued: python benchmarks/pipeline_time.py --resume CLONE
        print(f"stopped; continue with: python benchmarks/pipeline_time.py --resume {clone}", flush=True)
        return 130
    finally:
        if args.keep:
            print(f"clone kept: {clone}")
        else:
            shutil.rmtree(clone, ignore_errors=True)


def clone_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "MLFLOW_TRACKING_URI", "MMFP_PROFILE",
                                                           "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not p.startswith(str(REPO)))  # not this checkout's virtual environment
    env["MMFP_POURING_DIR"] = pouring_dir()
    return env


def scratch_note(parts: list[dict]) -> str:
    """A sentence naming the parts that started with the committed dvc.lock removed (``--from-scratch``)."""
    marked = [k + 1 for k, p in enumerate(parts) if p.get("from_scratch")]
    if not marked:
        return ""
    which = "The run" if len(parts) == 1 else f"Part(s) {', '.join(map(str, marked))}"
    return (f"{which} started with the clone's committed `dvc.lock` removed (`--from-scratch`), so every stage not "
            "in the clone's own run-cache ran its command.")


def resume(clone: Path, argv: list[str] | None, from_scratch: bool = False) -> int:
    """Run the main command again in ``clone`` (kept by a stopped timing), then report all its parts; with
    ``from_scratch``, remove the clone's dvc.lock first (stages the earlier parts ran are still restored from the
    run-cache; stages they skipped as unchanged now run)."""
    parts = load_parts(clone)
    if parts.get("quick"):
        raise SystemExit(f"{clone} timed the quick check; resume applies to the whole pipeline")
    if not (clone / ".venv" / "bin" / "activate").is_file():
        raise SystemExit(f"{clone} has no .venv: its first part stopped before the install finished; start anew")
    command = resume_command(parts["command"])
    print(f"clone: {clone}\ncommand: {command}", flush=True)
    if from_scratch:
        (clone / "dvc.lock").unlink(missing_ok=True)
    parts["parts"].append({"started": time.time(), "ended": None, "returncode": None, "commit": head_commit(clone),
                           "from_scratch": from_scratch})
    save_parts(clone, parts)
    returncode = None
    try:
        returncode = run_command(command, clone, clone_env())
    except KeyboardInterrupt:
        print(f"stopped; continue with: python benchmarks/pipeline_time.py --resume {clone}", flush=True)
        return 130
    finally:
        parts["parts"][-1].update(ended=time.time(), returncode=returncode)
        save_parts(clone, parts)
    if returncode != 0:
        print(f"the main command failed (exit {returncode}); clone kept: {clone}")
        return 1
    last = json.loads((clone / "artifacts" / "pipeline" / "stages.json").read_text())
    record, total_s, install_s, note = merge_parts(stage_history(clone), last, parts["parts"])
    seeds = parts.get("seeds")
    note = " ".join(x for x in (note, scratch_note(parts["parts"])) if x)
    checked = "" if seeds else reproduction(clone)
    text = report(record, total_s, install_s, parts["command"], command_line("pipeline_time.py", argv), False,
                  parts["commit"], seeds, note, checked)
    name = "pipeline" + ("_seeds-" + "-".join(map(str, seeds)) if seeds else "")
    path = write_report(name, text)
    times = path.with_suffix(".stages.json")
    times.write_text(json.dumps(stage_times(record, f"reports/benchmarks/{path.name}"), indent=1) + "\n")
    print(f"total {total_s / 60:.1f} min in {len(parts['parts'])} parts; wrote {path} and {times}; clone kept: {clone}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
