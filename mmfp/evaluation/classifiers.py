"""Attribute classifiers for the accuracy columns of every task that has no geometric scorer
(pouring: style, direction; waving: direction, style; a user's own task: its attributes).

Trained on the demonstrations with augmentation (Gaussian noise, random monotone time warps, small
constant offsets, small amplitude scaling) on per-step features: SE(3) local coordinates around the
demos' reference poses, or joint angles. Their accuracy on freshly augmented demos (another seed) is
reported; it must be >= 99 % for the accuracy columns to mean anything.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from mmfp.core.nets import mlp
from mmfp.core.representation import TrajectoryCoordinates


@dataclass
class ClassifierConfig:
    n_time: int = 48  # features are averaged down to this many time steps
    hidden: tuple[int, ...] = (128, 64)
    steps: int = 1500
    batch_size: int = 256
    lr: float = 2e-3
    noise: float = 0.05  # std of feature noise (normalised units)
    time_warp: float = 0.08  # max shift of the warped time, as a fraction of the horizon
    offset: float = 0.05  # std of a constant offset per trajectory (normalised units)
    scale: float = 0.05  # std of an amplitude scale around 1
    n_test: int = 2000
    seed: int = 0


def time_warp(seq: torch.Tensor, strength: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Random monotone warp of (B, T, d) sequences, resampled by linear interpolation; ends fixed."""
    B, T, _ = seq.shape
    t = torch.linspace(0, 1, T)
    a = (torch.rand(B, 1, generator=generator) * 2 - 1) * strength * torch.pi
    b = (torch.rand(B, 1, generator=generator) * 2 - 1) * strength * torch.pi / 2
    warped = t + a / torch.pi * torch.sin(torch.pi * t) + b / torch.pi * torch.sin(2 * torch.pi * t)
    warped = warped.clamp(0, 1) * (T - 1)
    lo = warped.floor().long().clamp(0, T - 2)
    frac = (warped - lo)[..., None]
    idx = torch.arange(B)[:, None]
    return seq[idx, lo] * (1 - frac) + seq[idx, lo + 1] * frac


class AttributeClassifier(nn.Module):
    """Predicts each attribute from a trajectory: ``predict(x (N, T, *Q)) -> {attr: [values]}``."""

    def __init__(self, space: str, T: int, q_shape: tuple[int, ...], attribute_values: dict[str, list[str]],
                 cfg: ClassifierConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.attribute_values = {k: list(v) for k, v in attribute_values.items()}
        self.coords = TrajectoryCoordinates(space, T, q_shape)
        d = self.coords.step_dim * cfg.n_time
        with torch.random.fork_rng():  # initial weights from cfg.seed, not from the process's global RNG state
            torch.manual_seed(cfg.seed)
            self.heads = nn.ModuleDict({k: mlp(d, cfg.hidden, len(v)) for k, v in self.attribute_values.items()})

    def sequence(self, x: torch.Tensor) -> torch.Tensor:
        """(N, T, *Q) -> normalised per-step features (N, T, step_dim)."""
        return self.coords.to_flat(x).reshape(x.shape[0], self.coords.T, self.coords.step_dim)

    def features(self, seq: torch.Tensor) -> torch.Tensor:
        """(N, T, d) -> (N, n_time * d) by averaging over equal time bins."""
        N, T, d = seq.shape
        pooled = nn.functional.adaptive_avg_pool1d(seq.transpose(1, 2), self.cfg.n_time)
        return pooled.transpose(1, 2).reshape(N, -1)

    def augment(self, seq: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        c = self.cfg
        s = time_warp(seq, c.time_warp, generator)
        s = s * (1 + c.scale * torch.randn(s.shape[0], 1, 1, generator=generator))
        s = s + c.offset * torch.randn(s.shape[0], 1, s.shape[2], generator=generator)
        return s + c.noise * torch.randn(s.shape, generator=generator)

    def fit(self, x: torch.Tensor, attributes: list[dict[str, str]]) -> dict[str, float]:
        """Train on augmented demos; return accuracy per attribute on unseen augmented demos."""
        c = self.cfg
        self.coords.fit(x)
        seq = self.sequence(x).float()
        labels = {k: torch.tensor([v.index(a[k]) for a in attributes]) for k, v in self.attribute_values.items()}
        gen = torch.Generator().manual_seed(c.seed)
        torch.manual_seed(c.seed)
        opt = torch.optim.Adam(self.parameters(), lr=c.lr)
        for _ in range(c.steps):
            idx = torch.randint(0, len(seq), (c.batch_size,), generator=gen)
            f = self.features(self.augment(seq[idx], gen))
            loss = sum(nn.functional.cross_entropy(head(f), labels[k][idx]) for k, head in self.heads.items())
            opt.zero_grad()
            loss.backward()
            opt.step()
        test_gen = torch.Generator().manual_seed(c.seed + 10_000)
        idx = torch.randint(0, len(seq), (c.n_test,), generator=test_gen)
        with torch.no_grad():
            f = self.features(self.augment(seq[idx], test_gen))
            return {k: float((head(f).argmax(-1) == labels[k][idx]).float().mean()) for k, head in self.heads.items()}

    @torch.no_grad()
    def predict(self, x: torch.Tensor) -> dict[str, list[str]]:
        f = self.features(self.sequence(x).float())
        return {k: [self.attribute_values[k][i] for i in head(f).argmax(-1).tolist()] for k, head in self.heads.items()}


CLASSIFIER_METADATA = ("kind", "task", "config", "data", "n_demos", "test_accuracy")  # hashed with the weights


def _intact(blob: dict, path: Path) -> bool:
    """A cached classifier passes its checksum (one without, written before checksums, passes with a warning)."""
    import sys

    from mmfp.methods.checkpoint import CHECKSUM_KEY, checkpoint_digest

    if CHECKSUM_KEY not in blob:
        print(f"mmfp: warning: cached classifier {path} has no checksum; using it unverified "
              "(delete it to retrain with one)", file=sys.stderr)
        return True
    if blob[CHECKSUM_KEY] != checkpoint_digest(blob, CLASSIFIER_METADATA):
        print(f"mmfp: warning: cached classifier {path} failed its checksum; retraining it", file=sys.stderr)
        return False
    return True


def load_or_train(data, cfg: ClassifierConfig, path: Path) -> tuple[AttributeClassifier, dict[str, float]]:
    """A task's classifier from ``path`` if it was trained with the same config and data, else train and save it.

    The file is read with ``weights_only=True`` (no code runs on load) and verified by its checksum; an
    unreadable, foreign or corrupt file is retrained over, atomically."""
    from mmfp.methods.checkpoint import CHECKSUM_KEY, checkpoint_digest

    clf = AttributeClassifier(data.space, data.horizon, tuple(data.trajectories.shape[2:]), data.attribute_values, cfg)
    fingerprint = data.fingerprint()
    if path.is_file():
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001 - a corrupt or unsafe file is retrained over
            blob = None
        if (isinstance(blob, dict) and blob.get("config") == asdict(cfg) and blob.get("data") == fingerprint
                and _intact(blob, path)):
            try:
                clf.load_state_dict(blob["state_dict"])
                clf.eval()
                return clf, {str(k): float(v) for k, v in dict(blob["test_accuracy"]).items()}
            except Exception:  # noqa: BLE001 - wrong keys or shapes: retrained over, like an unreadable file
                clf = AttributeClassifier(data.space, data.horizon, tuple(data.trajectories.shape[2:]),
                                          data.attribute_values, cfg)
    acc = clf.fit(data.trajectories, data.attributes)
    clf.eval()
    path.parent.mkdir(parents=True, exist_ok=True)
    from mmfp.core.files import save_torch

    blob = {"kind": "classifier", "task": data.name, "config": asdict(cfg), "data": fingerprint,
            "n_demos": data.n_demos, "state_dict": clf.state_dict(), "test_accuracy": acc}
    blob[CHECKSUM_KEY] = checkpoint_digest(blob, CLASSIFIER_METADATA)
    save_torch(blob, path)
    return clf, acc


def classifier_config(params) -> ClassifierConfig:
    raw = dict(params.get("evaluation", {}).get("classifier", {}))
    return ClassifierConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


def classifier_path(params, task_name: str) -> Path:
    from mmfp.config import resolve_path

    folder = resolve_path(params, params.get("evaluation", {}).get("classifier_dir", "artifacts/classifiers"))
    return folder / task_name / "scorer.pt"


class ClassifierScorer:
    """Accuracy by attribute classifiers: per named attribute, and ``joint`` (e.g. "both") for texts that
    name every attribute."""

    def __init__(self, data, params, joint: str | None, path: Path | None = None) -> None:
        self.attribute_values = data.attribute_values
        self.joint = joint
        self.classifier, self.classifier_accuracy = load_or_train(data, classifier_config(params),
                                                                  path or classifier_path(params, data.name))

    def correct(self, x: torch.Tensor, attributes: dict[str, str]):
        """x (n, T, *Q) samples of one text -> accuracy column -> bool (n,)."""
        return self.correct_many([x], [attributes])[0]

    def correct_many(self, xs, attributes):
        """The samples of many texts (a list of (n_k, T, *Q)) scored in one classifier pass."""
        import numpy as np

        pred = self.classifier.predict(torch.cat(list(xs)))
        out, start = [], 0
        for x, attrs in zip(xs, attributes):
            rows = slice(start, start + x.shape[0])
            start += x.shape[0]
            hit = {k: np.array([p == v for p in pred[k][rows]]) for k, v in attrs.items()}
            if self.joint and len(attrs) == len(self.attribute_values):
                hit[self.joint] = np.logical_and.reduce([hit[k] for k in attrs])
            out.append(hit)
        return out


def prepare_scorer(data, params, out: Path) -> dict:
    """Train (or reuse) the task's classifiers into ``out``; a task scored geometrically gets a small
    weights-only record instead, so that every task has one scorer file (a DVC output)."""
    task = data.task
    if task.uses_classifier:
        _, acc = load_or_train(data, classifier_config(params), out)
        return {"task": data.name, "scorer": "classifier", "held_out_augmented_accuracy": acc, "checkpoint": str(out)}
    from mmfp.core.files import save_torch

    save_torch({"kind": "geometric", "task": data.name, "data": data.fingerprint(),
                "accuracy_columns": task.accuracy_columns()}, out)
    return {"task": data.name, "scorer": "geometric", "accuracy_columns": task.accuracy_columns(), "checkpoint": str(out)}
