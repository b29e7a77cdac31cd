"""An attribute-aware text encoder: Sentence-BERT's transformer fine-tuned on a task's training sentences.

Frozen sentence vectors mix a request's key words with its frame ("Hey robot, ..., thanks!"), so a linear read-out
of the direction or the size from a *new* wording is often wrong (docs/robustness.md). Fine-tuning the transformer
on the task's training sentences (the training texts, their hand-written paraphrases and the phrasebook's
generated ones: never the held-out paraphrases), each labelled with the attribute values it names, teaches the
encoder which words carry the attributes. The loss is a cross-entropy per attribute of a linear head on the
model's own (mean-pooled, normalised) sentence vector, so the vectors the methods read keep their form and width;
the heads are dropped afterwards.

What is stored is the transformer's weights only (``weights.safetensors``: tensors, no code) beside
``encoder.json`` (base model, configuration, SHA-256 of the weights, training labels and final training loss);
:class:`mmfp.text.encoder.TextEncoder` loads them into the base model's architecture. Every method of a task reads
the same encoder, so the comparison between methods stays fair.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import shutil
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import torch

from mmfp.errors import MMFPError

WEIGHTS_FILE = "weights.safetensors"
RECORD_FILE = "encoder.json"
NONE_VALUE = "none"  # the label of a sentence that does not name an attribute


@dataclass(frozen=True)
class FinetuneConfig:
    """``text.finetune`` in params.yaml.

    Attributes:
        enabled: fine-tune per task (true) or use the frozen base model (false).
        epochs: passes over the task's training sentences (steps = ceil(epochs * sentences / batch_size)).
        max_steps: a cap on the steps (profiles use it), or None.
        batch_size: sentences per step.
        lr: AdamW learning rate of the transformer.
        head_lr: learning rate of the per-attribute linear heads.
        weight_decay: AdamW weight decay.
        logit_scale: the heads read ``logit_scale * v`` for a unit sentence vector v (a temperature).
        seed: seeds dropout, the heads' initialisation and the batch order.
        dir: folder of the encoders, ``<dir>/<task>/encoder``.
    """

    enabled: bool = False
    epochs: float = 2.0
    max_steps: int | None = None
    batch_size: int = 32
    lr: float = 3e-5
    head_lr: float = 1e-3
    weight_decay: float = 0.01
    logit_scale: float = 10.0
    seed: int = 0
    dir: str = "artifacts/text"

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "FinetuneConfig":
        raw = (params.get("text", {}) or {}).get("finetune", {}) or {}
        if not isinstance(raw, Mapping):
            raise MMFPError("text.finetune must be a mapping (enabled, epochs, batch_size, lr, ...)")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise MMFPError(f"text.finetune.{unknown[0]} is not a setting; known: {', '.join(sorted(known))}")
        values = dict(raw)
        for name in ("epochs", "lr", "head_lr", "weight_decay", "logit_scale"):  # YAML reads 1e-4 as text
            if isinstance(values.get(name), str):
                try:
                    values[name] = float(values[name])
                except ValueError:
                    pass
        cfg = cls(**values)
        cfg.check()
        return cfg

    def check(self) -> None:
        if not isinstance(self.enabled, bool):
            raise MMFPError(f"text.finetune.enabled must be true or false, got {self.enabled!r}")
        for name in ("epochs", "lr", "head_lr", "logit_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise MMFPError(f"text.finetune.{name} must be a positive number, got {value!r}")
        if isinstance(self.weight_decay, bool) or not isinstance(self.weight_decay, (int, float)) or self.weight_decay < 0:
            raise MMFPError(f"text.finetune.weight_decay must be a number >= 0, got {self.weight_decay!r}")
        for name in ("batch_size", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (1 if name == "batch_size" else 0):
                raise MMFPError(f"text.finetune.{name} must be an integer >= {1 if name == 'batch_size' else 0}, "
                                f"got {value!r}")
        if self.max_steps is not None and (isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise MMFPError(f"text.finetune.max_steps must be an integer >= 1 or null, got {self.max_steps!r}")
        if not isinstance(self.dir, str) or not self.dir:
            raise MMFPError("text.finetune.dir must be a folder name, e.g. artifacts/text")

    def training(self) -> dict[str, Any]:
        """The settings that determine the weights (not where they are kept)."""
        out = asdict(self)
        out.pop("dir")
        return out

    def steps(self, n_sentences: int) -> int:
        n = max(1, math.ceil(self.epochs * n_sentences / self.batch_size))
        return n if self.max_steps is None else min(n, self.max_steps)


def encoder_dir(params: Mapping[str, Any], task: str) -> Path:
    """``<text.finetune.dir>/<task>/encoder``, resolved like every configured path."""
    from mmfp.config import resolve_path

    return Path(resolve_path(params, FinetuneConfig.from_params(params).dir)) / task / "encoder"


def labelled_sentences(data) -> list[tuple[str, dict[str, str]]]:
    """(sentence, attribute -> value) of a task's training texts and training paraphrases (hand-written and
    generated), in a fixed order; the held-out paraphrases are not among them. ``data``: a :class:`TaskData`."""
    out = []
    for spec in data.texts:
        for sentence in [spec.text] + data.training_paraphrases(spec.text):
            out.append((sentence, dict(spec.attributes)))
    return out


def sentences_sha256(sentences: Sequence[tuple[str, dict[str, str]]]) -> str:
    """SHA-256 of labelled sentences (text and sorted attributes, in order): what an encoder record says it saw."""
    h = hashlib.sha256()
    for text, attrs in sentences:
        h.update(text.encode("utf-8") + b"\x00" + repr(sorted(attrs.items())).encode("utf-8") + b"\x01")
    return h.hexdigest()


def check_sentences(record: Mapping[str, Any], folder: Path, data) -> None:
    """Refuse an encoder fine-tuned on other sentences than ``data``'s (the task's texts, paraphrases or phrasebook
    changed since it was built): the one-line error names the rebuild command."""
    expected = record.get("sentences_sha256")
    if expected and expected != sentences_sha256(labelled_sentences(data)):
        raise MMFPError(f"the text encoder in {folder} was fine-tuned on other sentences than {data.name}'s current "
                        f"texts and paraphrases (the task's text data or phrasebook changed); rebuild it with "
                        f"`mmfp text finetune --task {data.name}` (or `dvc repro text_encoder@{data.name}`)")


def label_sets(data) -> dict[str, list[str]]:
    """Attribute -> its values and ``"none"``, in the task's order."""
    return {a: [str(v) for v in values] + [NONE_VALUE] for a, values in data.attribute_values.items()}


@dataclass
class FinetuneResult:
    state_dict: dict[str, torch.Tensor]
    steps: int
    final_loss: float
    train_accuracy: dict[str, float]
    losses: list[float]


def _label_tensor(batch: Sequence[tuple[str, dict[str, str]]], attribute: str, values: list[str]) -> torch.Tensor:
    return torch.tensor([values.index(attrs.get(attribute, NONE_VALUE)) for _, attrs in batch], dtype=torch.long)


def finetune(model, sentences: Sequence[tuple[str, dict[str, str]]], labels: Mapping[str, list[str]],
             cfg: FinetuneConfig, on_step: Callable[[int, float], None] | None = None) -> FinetuneResult:
    """Fine-tune ``model`` (a SentenceTransformer, changed in place) on ``sentences``.

    Each step draws ``cfg.batch_size`` sentences (a seeded shuffle per epoch), encodes them to unit vectors
    v (B, dim), and minimises sum over attributes of CE(W_a (logit_scale * v) + b_a, label_a). Returns the
    transformer's weights (``model[0].auto_model``'s state dict, float32, CPU) and the training record."""
    if not sentences:
        raise MMFPError("no training sentences to fine-tune the text encoder on")
    if not labels:
        raise MMFPError("the task names no attributes: there is nothing to fine-tune the text encoder for")
    torch.manual_seed(cfg.seed)
    order_rng = random.Random(cfg.seed)
    dim = int(model.get_embedding_dimension())
    heads = torch.nn.ModuleDict({a: torch.nn.Linear(dim, len(v)) for a, v in labels.items()})
    opt = torch.optim.AdamW([{"params": list(model.parameters()), "lr": float(cfg.lr)},
                             {"params": list(heads.parameters()), "lr": float(cfg.head_lr)}],
                            weight_decay=float(cfg.weight_decay))
    n_steps = cfg.steps(len(sentences))
    order: list[int] = []
    losses: list[float] = []
    model.train()
    for step in range(n_steps):
        if len(order) < cfg.batch_size:
            epoch = list(range(len(sentences)))
            order_rng.shuffle(epoch)
            order += epoch
        idx, order = order[:cfg.batch_size], order[cfg.batch_size:]
        batch = [sentences[i] for i in idx]
        features = (getattr(model, "preprocess", None) or model.tokenize)([s for s, _ in batch])
        v = model(features)["sentence_embedding"]  # (B, dim), unit norm for the built-in models
        loss = sum(torch.nn.functional.cross_entropy(heads[a](cfg.logit_scale * v), _label_tensor(batch, a, values))
                   for a, values in labels.items())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if on_step is not None:
            on_step(step, losses[-1])
    model.eval()
    accuracy = _train_accuracy(model, heads, sentences, labels, cfg)
    state = {k: v.detach().to("cpu", torch.float32).contiguous().clone()
             for k, v in model[0].auto_model.state_dict().items()}
    return FinetuneResult(state, n_steps, losses[-1], accuracy, losses)


@torch.no_grad()
def _train_accuracy(model, heads, sentences, labels, cfg: FinetuneConfig) -> dict[str, float]:
    v = model.encode([s for s, _ in sentences], batch_size=128, convert_to_tensor=True, show_progress_bar=False)
    out = {}
    for a, values in labels.items():
        pred = heads[a](cfg.logit_scale * v.float()).argmax(dim=1)
        out[a] = round(float((pred == _label_tensor(sentences, a, values)).float().mean()), 6)
    return out


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


def write_encoder(out: Path, record: dict[str, Any], state_dict: dict[str, torch.Tensor] | None) -> Path:
    """Write ``encoder.json`` (and ``weights.safetensors`` when given) into ``out`` atomically: a new folder
    beside it is filled, then swapped in, so a reader never sees a half-written encoder."""
    from safetensors.torch import save_file

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        record = dict(record)
        if state_dict is not None:
            save_file(state_dict, str(tmp / WEIGHTS_FILE))
            os.chmod(tmp / WEIGHTS_FILE, 0o644)  # safetensors writes 0600; the folder is shared like any artifact
            record["weights_sha256"] = file_sha256(tmp / WEIGHTS_FILE)
        (tmp / RECORD_FILE).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        old = out.parent / f".{out.name}.{os.getpid()}.old"
        if out.exists():
            out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def read_record(folder: Path) -> dict[str, Any]:
    """``encoder.json`` of an encoder folder, with one-line errors for a missing or unreadable one."""
    f = Path(folder) / RECORD_FILE
    if not f.is_file():
        raise MMFPError(f"{folder} holds no fine-tuned text encoder ({RECORD_FILE} is missing)")
    try:
        record = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise MMFPError(f"{f} is not a readable encoder record ({type(exc).__name__}); rebuild it with "
                        "`mmfp text finetune --task TASK`") from None
    if not isinstance(record, dict):
        raise MMFPError(f"{f} is not an encoder record (a JSON object); rebuild it with `mmfp text finetune`")
    return record


def load_weights(folder: Path, expected_sha256: str) -> dict[str, torch.Tensor]:
    """The transformer weights of an encoder folder, after checking their SHA-256 against the record's.
    safetensors holds tensors only: reading it cannot run code."""
    from safetensors.torch import load_file

    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        raise MMFPError(f"{path} is missing; rebuild the encoder with `mmfp text finetune --task TASK`")
    actual = file_sha256(path)
    if actual != expected_sha256:
        raise MMFPError(f"{path} does not match its record (sha256 {actual[:12]}... vs {expected_sha256[:12]}...): "
                        "the file is damaged or was replaced; rebuild it with `mmfp text finetune --task TASK`")
    return load_file(str(path))
