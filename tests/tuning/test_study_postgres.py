"""Scale-out: two worker processes on one study through a real PostgreSQL server on a loopback port.

Slow tier (``-m slow``), run by CI, which installs PostgreSQL from Debian's packages when it is missing.
The server (fixture ``postgres_url`` in tests/conftest.py) lives in a temporary folder and is stopped at the
end; as root, it runs as the ``postgres`` user.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.postgres]


def test_two_workers_share_one_study_through_postgresql(tiny_params, tmp_path, postgres_url):
    import optuna

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}",
           "PYTHONPATH": str(Path(__file__).resolve().parent)}
    n_trials = 6
    # `mmfp study launch NAME --workers 2 --storage postgresql://...`: two worker processes, one study
    cmd = [sys.executable, "-m", "mmfp.cli", "study", "launch", "mmfp-toy2d", "--workers", "2", "--n-trials",
           str(n_trials), "--storage", postgres_url, "--params", str(tiny_params), "--set",
           "manifold.toy2d.steps=30", "--set", "methods.mmfp.toy2d.steps=30", "--set", "evaluation.n_samples=4"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    study = optuna.load_study(study_name="mmfp-toy2d", storage=postgres_url)
    finished = [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]  # what counts toward n_trials
    workers = {t.user_attrs.get("worker") for t in study.trials}
    assert len(finished) >= n_trials, [t.state.name for t in study.trials]  # >=: two workers may overshoot by one
    assert all(t.state.name != "RUNNING" for t in study.trials)  # none left hanging or lost
    assert len(workers) == 2 and None not in workers, workers  # both processes ran trials
    assert sorted(t.number for t in study.trials) == list(range(len(study.trials)))  # no gap: no trial lost
    # a third process (another machine, in a cluster) resumes the same study and adds one trial
    again = [a if a != str(n_trials) else str(len(finished) + 1) for a in cmd]
    again[again.index("--workers") + 1] = "1"
    r = subprocess.run(again, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    study = optuna.load_study(study_name="mmfp-toy2d", storage=postgres_url)
    assert sum(t.state.name in ("COMPLETE", "PRUNED") for t in study.trials) == len(finished) + 1
