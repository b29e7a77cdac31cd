"""What every task provides: demonstrations, texts, attributes and their checks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from mmfp.errors import DataValidationError


@dataclass(frozen=True)
class TextSpec:
    """One training text and the attribute values it names (an empty dict names none).

    The text annotates every demonstration whose attributes agree with ``attributes``;
    its level is ``1 + len(attributes)``.
    """

    text: str
    attributes: dict[str, str]

    @property
    def level(self) -> int:
        return 1 + len(self.attributes)


@dataclass
class TaskData:
    """A task's demonstrations with their texts.

    Attributes:
        name: task name (``toy2d``, ``pouring``, ``waving``).
        trajectories: float tensor (N, T, *Q): R^2 -> (N, T, 2); SE(3) -> (N, T, 4, 4); R^7 -> (N, T, 7).
        annotations: (demo index, text, level) for every training text of every demo.
        attributes: per demo, attribute name -> value.
        attribute_values: attribute name -> all values it can take (in a fixed order).
        texts: the distinct training texts with the attributes they name.
        paraphrases_train: text -> paraphrases used in training (robustness term).
        paraphrases_heldout: text -> paraphrases used only for robust MMD.
        space: ``"R2"``, ``"SE3"`` or ``"R7"``.
        meta: extra per-task data (obstacles, start, model paths...).
    """

    name: str
    trajectories: torch.Tensor
    annotations: list[tuple[int, str, int]]
    attributes: list[dict[str, str]]
    attribute_values: dict[str, list[str]]
    texts: list[TextSpec]
    paraphrases_train: dict[str, list[str]]
    paraphrases_heldout: dict[str, list[str]]
    space: str
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_demos(self) -> int:
        return int(self.trajectories.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.trajectories.shape[1])

    def text_spec(self, text: str) -> TextSpec:
        for spec in self.texts:
            if spec.text == text:
                return spec
        raise KeyError(text)

    def demos_matching(self, attributes: dict[str, str]) -> list[int]:
        """Indices of the demos whose attributes agree with every named attribute."""
        return [i for i, a in enumerate(self.attributes) if all(a.get(k) == v for k, v in attributes.items())]

    def texts_of_level(self, level: int) -> list[TextSpec]:
        return [s for s in self.texts if s.level == level]


def check_trajectories(name: str, x: torch.Tensor, expected_shape: tuple[int, ...]) -> None:
    """Shape and finiteness checks, naming the first bad demonstration."""
    if tuple(x.shape) != tuple(expected_shape):
        raise DataValidationError(
            f"{name}: trajectories have shape {tuple(x.shape)}, expected {tuple(expected_shape)}"
        )
    finite = torch.isfinite(x.reshape(x.shape[0], -1)).all(dim=1)
    if not bool(finite.all()):
        bad = int((~finite).nonzero()[0])
        raise DataValidationError(f"{name}: demo {bad} has non-finite values (NaN or inf)")


def check_texts(data: TaskData) -> None:
    """Level rules, annotation coverage and paraphrase disjointness."""
    train_texts = {s.text for s in data.texts}
    for spec in data.texts:
        for key, val in spec.attributes.items():
            if key not in data.attribute_values or val not in data.attribute_values[key]:
                raise DataValidationError(f"{data.name}: text {spec.text!r} names unknown attribute {key}={val}")
        if not data.demos_matching(spec.attributes):
            raise DataValidationError(f"{data.name}: text {spec.text!r} matches no demonstration")
        if len(data.paraphrases_train.get(spec.text, [])) < 5:
            raise DataValidationError(f"{data.name}: text {spec.text!r} has fewer than 5 training paraphrases")
        if len(data.paraphrases_heldout.get(spec.text, [])) < 3:
            raise DataValidationError(f"{data.name}: text {spec.text!r} has fewer than 3 held-out paraphrases")
    train_para = {p for ps in data.paraphrases_train.values() for p in ps}
    for text, ps in data.paraphrases_heldout.items():
        for p in ps:
            if p in train_texts or p in train_para:
                raise DataValidationError(
                    f"{data.name}: held-out paraphrase {p!r} of {text!r} also appears in training texts"
                )
