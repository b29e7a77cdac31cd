"""Writing evaluation results to MLflow (one ``evaluate`` run per evaluated model run)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

from mmfp.pipeline import tracking
from mmfp.config import params_hash


def flat_metrics(blob: dict[str, Any]) -> dict[str, float]:
    """``{"mmd": {"level 1": x}}`` -> ``{"mmd/level_1": x}`` (MLflow metric names)."""
    out = {}
    for key in ("mmd", "robust_mmd", "mmd_unbiased", "robust_mmd_unbiased", "accuracy", "robust_accuracy",
                "classifier_accuracy", "text_ood"):
        for col, v in blob.get(key, {}).items():
            out[f"{key}/{col.replace(' ', '_')}"] = float(v)
    for key in ("jerk", "sample_ms", "ik_feasible", "ik_feasible_demos"):
        if blob.get(key) is not None:
            out[key] = float(blob[key])
    return out


def log_evaluation(params: dict[str, Any], task: str, method: str, model_run_id: str, blob: dict[str, Any]) -> str:
    """Log an evaluation as its own run (stage ``evaluate``), tagged with the evaluated model's run id.

    The model run need not be in this store (DVC may have restored its checkpoint from cache)."""
    mlflow = tracking.setup(params)
    seed = int(blob.get("seed", 0))
    h = params_hash({"model_run": model_run_id, "evaluation": params.get("evaluation", {})})
    with tracking.run(params, task, method, seed, "evaluate", h, extra_tags={"model_run_id": model_run_id},
                      parent_run_id=None) as active:
        mlflow.log_metrics(flat_metrics(blob))
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "evaluation.json"
            p.write_text(json.dumps(blob, indent=1))
            mlflow.log_artifact(str(p))
        return active.info.run_id
