"""The evaluation protocol: MMD and robust MMD per level, accuracy per attribute, jerk.

For each text: ``n_samples`` samples; biased MMD^2 (and, beside it, the sample-unbiased one) against the demos
annotated with that text, Gaussian kernel exp(-d^2 / h) with h the mean pairwise d^2 among all the task's demos. Levels average over texts;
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

from mmfp.core.noise import TextStreams
from mmfp.errors import MMFPError
from mmfp.evaluation.metrics import bandwidth, jerk, mmd2_estimates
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
    # the same MMDs with the sample-unbiased estimator (mmfp.evaluation.metrics.mmd2_estimates): beside the
    # protocol's biased numbers, not instead of them; docs/robustness.md, "Level 1 at 100 samples"
    mmd_unbiased: dict[str, float] = field(default_factory=dict)
    robust_mmd_unbiased: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "mmd": self.mmd,
            "robust_mmd": self.robust_mmd,
            "mmd_unbiased": self.mmd_unbiased,
            "robust_mmd_unbiased": self.robust_mmd_unbiased,
            "accuracy": self.accuracy,
            "robust_accuracy": self.robust_accuracy,
            "text_ood": self.text_ood,
            "jerk": self.jerk,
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


def text_seeds(seed: int, count: int) -> list[int]:
    """The protocol's random stream of text k is a generator seeded with ``seed + k`` (k in protocol order), so a
    text gets the same samples whether it is sampled alone or with others (:class:`mmfp.core.noise.TextStreams`)."""
    return [int(seed) + k for k in range(count)]


def text_groups(count: int, n: int, batch_samples: int) -> list[range]:
    """Consecutive runs of texts sampled in one call: at most ``batch_samples`` samples (at least one text)."""
    per_call = max(1, int(batch_samples) // max(n, 1)) if batch_samples > 0 else 1
    return [range(i, min(i + per_call, count)) for i in range(0, count, per_call)]


def score_many(scorer, xs: Sequence[torch.Tensor], attributes: Sequence[dict[str, str]]) -> list[dict[str, np.ndarray]]:
    """Scores of many texts' samples; one classifier pass where the scorer has ``correct_many``."""
    if hasattr(scorer, "correct_many"):
        return scorer.correct_many(xs, attributes)
    return [scorer.correct(x, a) for x, a in zip(xs, attributes)]


def sampling_latency_ms(model, text: str, n: int, seed: int, repeats: int = 3) -> float:
    """Median wall time (ms) of one text's ``n`` samples in one call, timed on its own."""
    times = []
    for r in range(repeats):
        gen = torch.Generator().manual_seed(int(seed) + r)
        t0 = time.perf_counter()
        model.sample([text], n, gen)
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def evaluate(model, data: TaskData, params: dict[str, Any], texts: Sequence[EvalText] | None = None,
             n_samples: int | None = None, seed: int | None = None, progress: bool = True,
             batch_samples: int | None = None) -> EvalResult:
    """Run the protocol (or score ``texts``) for a trained method.

    Texts are sampled in groups of up to ``batch_samples`` samples per call (``evaluation.batch_samples``; 0: one
    text per call), each text from its own seeded stream, and each group is scored in one pass: the numbers do
    not depend on the grouping (``tests/evaluation/test_batched.py``)."""
    ev = params.get("evaluation", {})
    n = int(n_samples or ev.get("n_samples", 100))
    base_seed = int(seed if seed is not None else ev.get("seed", 12345))
    per_call = int(batch_samples if batch_samples is not None else ev.get("batch_samples", 0))
    streams_ok = bool(getattr(model, "per_text_streams", False))
    limit = getattr(model, "sample_batch_limit", None)
    if limit:
        per_call = min(per_call, int(limit)) if per_call > 0 else 0
    if not streams_ok:
        per_call = 0  # a method that draws its noise without mmfp.core.noise is sampled one text at a time
    items = list(texts) if texts is not None else protocol_texts(data)
    seeds = text_seeds(base_seed, len(items))
    h = bandwidth(data.trajectories, data.space)
    task = data.task
    scorer = task.scorer(data)
    per_text, jerks = [], []
    hits: dict[str, dict[str, list[np.ndarray]]] = {"seen": {}, "robust": {}}
    seen_samples: list[tuple[EvalText, torch.Tensor]] = []
    ood = model.text_ood_score([item.text for item in items]) if hasattr(model, "text_ood_score") else None
    groups = text_groups(len(items), n, per_call)
    bar = tqdm(total=len(items), desc=f"evaluate {model.name} on {data.name}", disable=not progress, leave=False)
    for group in groups:
        chunk = [items[k] for k in group]
        streams = TextStreams.seeded([seeds[k] for k in group], n)
        xs = model.sample([item.text for item in chunk], n, streams if streams_ok else streams.generators[0])
        for item, x in zip(chunk, xs):
            if not torch.isfinite(x).all():
                raise MMFPError(f"{model.name} produced non-finite samples for {item.text!r}")
        scores = score_many(scorer, list(xs), [item.attributes for item in chunk])
        for k, item, x, correct in zip(group, chunk, xs, scores):
            ref = data.trajectories[data.demos_matching(item.attributes)]
            biased, unbiased = mmd2_estimates(x, ref, h, data.space)
            row = {"text": item.text, "group": item.group, "level": item.level, "attributes": item.attributes,
                   "mmd": biased, "mmd_unbiased": unbiased}
            if ood is not None:
                row["ood_score"] = float(ood[k])
            for col, v in correct.items():
                hits[item.group].setdefault(col, []).append(v)
                row[f"acc_{col}"] = float(v.mean())
            if item.group == "seen":
                jerks.append(jerk(x, data.space))
                seen_samples.append((item, x))
            per_text.append(row)
        bar.update(len(chunk))
    bar.close()
    extra = task.extra_metrics(data, seen_samples)
    sample_ms = sampling_latency_ms(model, items[0].text, n, base_seed) if items else float("nan")

    def by_level(group: str, key: str = "mmd") -> dict[str, float]:
        levels = sorted({r["level"] for r in per_text if r["group"] == group})
        return {f"level {lv}": float(np.mean([r[key] for r in per_text if r["group"] == group and r["level"] == lv]))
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
        mmd_unbiased=by_level("seen", "mmd_unbiased"),
        robust_mmd_unbiased=by_level("robust", "mmd_unbiased"),
        accuracy=share("seen"),
        robust_accuracy=share("robust"),
        text_ood=text_ood,
        jerk=float(np.mean(jerks)) if jerks else float("nan"),
        sample_ms=sample_ms,
        per_text=per_text,
        classifier_accuracy=scorer.classifier_accuracy,
        extra=extra,
    )
