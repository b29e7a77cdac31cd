"""The evaluation protocol: MMD and robust MMD per level, accuracy per attribute, jerk.

For each text: ``n_samples`` samples; biased MMD^2 against the demos annotated with that text, Gaussian
kernel exp(-d^2 / h) with h the mean pairwise d^2 among all the task's demos. Levels average over texts;
robust MMD samples from the held-out paraphrases of each training text instead. Accuracy: the share of
samples whose attributes are right, decided by the task's scorer (attribute classifiers trained on the
demonstrations, or geometric checks such as toy2d's path validity); robust accuracy is the same score on the
samples of the held-out paraphrases, so it measures whether a new wording still gets the motion it asks for;
extra task metrics (pouring: robot feasibility) come from the task too. Nothing here depends on which task it is.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm import tqdm

from mmfp.errors import MMFPError
from mmfp.evaluation.metrics import bandwidth, jerk, mmd2
from mmfp.tasks.base import TaskData


@dataclass
class EvalText:
    """A text to score and the attribute values it names (the MMD reference and accuracy targets)."""

    text: str
    attributes: dict[str, str]
    group: str = "seen"  # "seen" or "robust"

    @property
    def level(self) -> int:
        return 1 + len(self.attributes)


@dataclass
class EvalResult:
    mmd: dict[str, float]
    robust_mmd: dict[str, float]
    accuracy: dict[str, float]
    jerk: float
    sample_ms: float
    per_text: list[dict[str, Any]] = field(default_factory=list)
    classifier_accuracy: dict[str, float] = field(default_factory=dict)
    extra: dict[str, float | None] = field(default_factory=dict)  # task-specific (pouring: ik_feasible...)
    robust_accuracy: dict[str, float] = field(default_factory=dict)  # accuracy columns on held-out paraphrases
    # share of texts per group ("seen", "robust") whose OOD score exceeds 1, and the median score (methods that
    # measure it: MMFP's text support)
    text_ood: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "mmd": self.mmd,
            "robust_mmd": self.robust_mmd,
            "accuracy": self.accuracy,
            "robust_accuracy": self.robust_accuracy,
            "text_ood": self.text_ood,
            "jerk": self.jerk,
            "sample_ms": self.sample_ms,
            "classifier_accuracy": self.classifier_accuracy,
            **self.extra,
            "per_text": self.per_text,
        }


def protocol_texts(data: TaskData) -> list[EvalText]:
    """Seen training texts, then each one's held-out paraphrases (group "robust")."""
    seen = [EvalText(s.text, dict(s.attributes), "seen") for s in data.texts]
    robust = [EvalText(p, dict(s.attributes), "robust") for s in data.texts for p in data.paraphrases_heldout[s.text]]
    return seen + robust


def texts_from_file(path: Path, data: TaskData) -> list[EvalText]:
    """A JSON list of {"text": ..., <attribute>: <value>}; validated against the task's attributes."""
    from mmfp.text.encoder import check_text

    p = Path(path)
    if p.is_dir():
        raise MMFPError(f"texts file {path} is a folder; give a JSON file such as my_texts.json")
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MMFPError(f"texts file not found: {path}") from None
    except UnicodeDecodeError as exc:
        raise MMFPError(f"texts file {path} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                        f"{exc.start}); save it as UTF-8 JSON") from None
    except json.JSONDecodeError as exc:
        raise MMFPError(f"texts file {path} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise MMFPError(f"texts file {path}: JSON nested too deeply; expected a list of objects") from None
    except OSError as exc:
        raise MMFPError(f"texts file {path}: cannot read it ({exc.strerror or type(exc).__name__})") from None
    if not isinstance(raw, list) or not raw:
        raise MMFPError(f"texts file {path}: expected a non-empty JSON list of objects with a 'text' key")
    out = []
    for k, item in enumerate(raw):
        if not isinstance(item, dict) or not isinstance(item.get("text"), str) or not item["text"].strip():
            raise MMFPError(f"texts file {path}: entry {k} needs a non-empty string 'text'")
        try:
            check_text(item["text"])
        except MMFPError as exc:
            raise MMFPError(f"texts file {path}: entry {k}: {exc}") from None
        attrs = {}
        for key, val in item.items():
            if key == "text":
                continue
            if key not in data.attribute_values:
                raise MMFPError(f"texts file {path}: entry {k} has unknown attribute {_short(key)}; "
                                f"{data.name} has {', '.join(data.attribute_values)}")
            if not isinstance(val, str) or val not in data.attribute_values[key]:
                raise MMFPError(f"texts file {path}: entry {k} has {key}={_short(val)}; choose one of "
                                f"{', '.join(data.attribute_values[key])}")
            attrs[key] = val
        if not data.demos_matching(attrs):
            raise MMFPError(f"texts file {path}: entry {k} ({attrs}) matches no demonstration")
        out.append(EvalText(item["text"], attrs, "seen"))
    return out


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def evaluate(model, data: TaskData, params: dict[str, Any], texts: Sequence[EvalText] | None = None,
             n_samples: int | None = None, seed: int | None = None, progress: bool = True) -> EvalResult:
    """Run the protocol (or score ``texts``) for a trained method."""
    ev = params.get("evaluation", {})
    n = int(n_samples or ev.get("n_samples", 100))
    gen = torch.Generator().manual_seed(int(seed if seed is not None else ev.get("seed", 12345)))
    items = list(texts) if texts is not None else protocol_texts(data)
    h = bandwidth(data.trajectories, data.space)
    task = data.task
    scorer = task.scorer(data)
    per_text, jerks, times = [], [], []
    hits: dict[str, dict[str, list[np.ndarray]]] = {"seen": {}, "robust": {}}
    seen_samples: list[tuple[EvalText, torch.Tensor]] = []
    ood = model.text_ood_score([item.text for item in items]) if hasattr(model, "text_ood_score") else None
    for k, item in enumerate(tqdm(items, desc=f"evaluate {model.name} on {data.name}", disable=not progress, leave=False)):
        t0 = time.perf_counter()
        x = model.sample([item.text], n, gen)[0]
        times.append(time.perf_counter() - t0)
        if not torch.isfinite(x).all():
            raise MMFPError(f"{model.name} produced non-finite samples for {item.text!r}")
        ref = data.trajectories[data.demos_matching(item.attributes)]
        score = mmd2(x, ref, h, data.space)
        row = {"text": item.text, "group": item.group, "level": item.level, "attributes": item.attributes,
               "mmd": score}
        if ood is not None:
            row["ood_score"] = float(ood[k])
        for k, v in scorer.correct(x, item.attributes).items():
            hits[item.group].setdefault(k, []).append(v)
            row[f"acc_{k}"] = float(v.mean())
        if item.group == "seen":
            jerks.append(jerk(x, data.space))
            seen_samples.append((item, x))
        per_text.append(row)
    extra = task.extra_metrics(data, seen_samples)

    def by_level(group: str) -> dict[str, float]:
        levels = sorted({r["level"] for r in per_text if r["group"] == group})
        return {f"level {lv}": float(np.mean([r["mmd"] for r in per_text if r["group"] == group and r["level"] == lv]))
                for lv in levels}

    text_ood = {}
    if ood is not None:
        for group in ("seen", "robust"):
            scores = np.array([r["ood_score"] for r in per_text if r["group"] == group])
            if len(scores):
                text_ood[f"{group}_share"] = float((scores > 1.0).mean())
                text_ood[f"{group}_median"] = float(np.median(scores))

    def share(group: str) -> dict[str, float]:
        acc = {k: float(np.concatenate(v).mean()) for k, v in hits[group].items()}
        return {k: acc[k] for k in task.accuracy_columns() if k in acc}

    return EvalResult(
        mmd=by_level("seen"),
        robust_mmd=by_level("robust"),
        accuracy=share("seen"),
        robust_accuracy=share("robust"),
        text_ood=text_ood,
        jerk=float(np.mean(jerks)) if jerks else float("nan"),
        sample_ms=1000.0 * float(np.median(times)),
        per_text=per_text,
        classifier_accuracy=scorer.classifier_accuracy,
        extra=extra,
    )
