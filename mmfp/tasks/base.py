"""What every task provides: demonstrations, texts, attributes, their checks, a scorer and pictures.

A task is a :class:`Task` subclass (one module per task, listed in :mod:`mmfp.tasks.registry`, or a
user's own task imported from two files, :mod:`mmfp.tasks.imported`). Everything outside this package
asks the Task object, never the task's name: evaluation asks it for its scorer, accuracy columns and extra
metrics; reports for its table columns; figures for its axes and how to draw a trajectory.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, Sequence

import numpy as np
import torch

from mmfp.errors import DataValidationError

if TYPE_CHECKING:  # pragma: no cover
    import matplotlib.pyplot as plt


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
        paraphrases_generated: text -> paraphrases drawn from the task's phrasebook (:meth:`Task.phrasebook`),
            used in training like ``paraphrases_train`` but never held back as tuning validation texts.
        space: ``"R<n>"`` (``"R2"``, ``"R7"``...) or ``"SE3"``.
        meta: extra per-task data (obstacles, start, model paths...).
        task: the :class:`Task` that built this data (scorer, pictures, columns).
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
    task: "Task | None" = field(default=None, repr=False, compare=False)
    paraphrases_generated: dict[str, list[str]] = field(default_factory=dict)

    def training_paraphrases(self, text: str) -> list[str]:
        """The hand-written training paraphrases of ``text``, then its generated ones."""
        return list(self.paraphrases_train.get(text, [])) + list(self.paraphrases_generated.get(text, []))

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

    def fingerprint(self) -> str:
        """Hash of the demonstrations, their attributes and texts (a cached classifier must match it)."""
        h = hashlib.sha256(self.trajectories.numpy().tobytes())
        h.update(json.dumps(self.attributes, sort_keys=True).encode())
        return h.hexdigest()[:16]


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


def check_texts(data: TaskData, min_train: int = 5, min_heldout: int = 3) -> None:
    """Level rules, annotation coverage and paraphrase disjointness."""
    train_texts = {s.text for s in data.texts}
    for spec in data.texts:
        for key, val in spec.attributes.items():
            if key not in data.attribute_values or val not in data.attribute_values[key]:
                raise DataValidationError(f"{data.name}: text {spec.text!r} names unknown attribute {key}={val}")
        if not data.demos_matching(spec.attributes):
            raise DataValidationError(f"{data.name}: text {spec.text!r} matches no demonstration")
        if len(data.paraphrases_train.get(spec.text, [])) < min_train:
            raise DataValidationError(f"{data.name}: text {spec.text!r} has fewer than {min_train} training paraphrases")
        if len(data.paraphrases_heldout.get(spec.text, [])) < min_heldout:
            raise DataValidationError(f"{data.name}: text {spec.text!r} has fewer than {min_heldout} held-out paraphrases")
    annotated = {i for i, _, _ in data.annotations}
    for i in range(data.n_demos):
        if i not in annotated:
            raise DataValidationError(f"{data.name}: demo {i} ({data.attributes[i]}) is annotated by no text; "
                                      "add a text whose attributes it matches (a text naming none matches every demo)")
    train_para = {p for ps in data.paraphrases_train.values() for p in ps}
    train_para |= {p for ps in data.paraphrases_generated.values() for p in ps}
    for text, ps in data.paraphrases_heldout.items():
        for p in ps:
            if p in train_texts or p in train_para:
                raise DataValidationError(
                    f"{data.name}: held-out paraphrase {p!r} of {text!r} also appears in training texts"
                )


def annotate(attributes: list[dict[str, str]], specs: Sequence[TextSpec]) -> list[tuple[int, str, int]]:
    """(demo, text, level) for every text whose named attributes all agree with the demo's."""
    return [(i, spec.text, spec.level) for i, a in enumerate(attributes) for spec in specs
            if all(a.get(k) == v for k, v in spec.attributes.items())]


class Scorer(Protocol):
    """Decides, per generated trajectory, whether it has the attributes a text asks for."""

    classifier_accuracy: dict[str, float]

    def correct(self, x: torch.Tensor, attributes: dict[str, str]) -> dict[str, np.ndarray]:
        """x (n, T, *Q) samples of a text naming ``attributes`` -> accuracy column -> bool (n,)."""
        ...


class Task:
    """One task: builds its validated :class:`TaskData` and knows how to score and draw it.

    Subclasses set ``name``/``space`` and implement :meth:`build`; they may override the scorer
    (default: attribute classifiers trained on the demonstrations), the accuracy columns, extra
    metrics and the pictures. ``params`` is the composed configuration.
    """

    name: str = ""
    space: str = ""
    attribute_names: tuple[str, ...] = ()  # in the order of the accuracy columns
    report_robust_mmd: bool = True  # robust-MMD columns in the result table
    extra_columns: tuple[tuple[str, str], ...] = ()  # (metric key of EvalResult.extra, table header)
    evaluation_sections: tuple[str, ...] = ()  # top-level config sections its extra metrics read (pouring: "ik")
    min_paraphrases: tuple[int, int] = (5, 3)  # training / held-out paraphrases required per text

    def __init__(self, params: Any) -> None:
        self.params = params
        self._data: TaskData | None = None

    # ---- data ---------------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        """The configuration that determines this task's data (hashed into run and stage keys)."""
        from mmfp.config import section

        return section(self.params, "tasks", self.name)

    def text_sets(self) -> tuple[list[TextSpec], dict[str, list[str]], dict[str, list[str]]]:
        """(training texts, text -> training paraphrases, text -> held-out paraphrases)."""
        raise NotImplementedError

    def build(self) -> TaskData:
        """Generate or read the demonstrations and texts (validated by :meth:`load`)."""
        raise NotImplementedError

    def load(self) -> TaskData:
        """The validated data, built once per Task object."""
        if self._data is None:
            data = self.build()
            data.task = self
            data.paraphrases_generated = self.generated_paraphrases(data)
            check_texts(data, *self.min_paraphrases)
            self._data = data
        return self._data

    def phrasebook_path(self) -> Path | None:
        """The task's phrasebook (templates and fillers per attribute value; :mod:`mmfp.text.phrasebook`), if any."""
        return None

    def generated_paraphrases(self, data: TaskData) -> dict[str, list[str]]:
        """``tasks.<name>.generated_paraphrases`` sentences per training text drawn from the phrasebook
        (seeded by ``tasks.<name>.phrasebook_seed``, the task and the text); none without a phrasebook. Sentences
        equal to a training text, a hand-written paraphrase or a held-out paraphrase (up to case, spaces and
        punctuation) are never drawn."""
        cfg = self.config()
        n = int(cfg.get("generated_paraphrases", 0) or 0)
        path = self.phrasebook_path()
        if n <= 0 or path is None or not Path(path).is_file():
            return {}
        from mmfp.text.phrasebook import Phrasebook, seed_for

        book = Phrasebook.from_file(path)
        taken = [s.text for s in data.texts]
        taken += [p for ps in data.paraphrases_train.values() for p in ps]
        taken += [p for ps in data.paraphrases_heldout.values() for p in ps]
        base_seed = int(cfg.get("phrasebook_seed", 0))
        return {s.text: book.generate(dict(s.attributes), n, seed_for(self.name, s.text, base_seed), exclude=taken)
                for s in data.texts}

    def levels(self) -> list[int]:
        return sorted({s.level for s in self.text_sets()[0]})

    # ---- scoring ------------------------------------------------------------------------------
    @property
    def joint_column(self) -> str | None:
        """Accuracy column of samples whose every attribute is right (texts naming all of them)."""
        n = len(self.attribute_names)
        return None if n < 2 else ("both" if n == 2 else "all")

    def accuracy_columns(self) -> list[str]:
        return list(self.attribute_names) + ([self.joint_column] if self.joint_column else [])

    @property
    def uses_classifier(self) -> bool:
        """Whether :meth:`scorer` trains attribute classifiers (else it decides geometrically)."""
        return True

    def scorer(self, data: TaskData) -> Scorer:
        from mmfp.evaluation.classifiers import ClassifierScorer

        return ClassifierScorer(data, self.params, self.joint_column)

    def valid_motions(self, data: TaskData, x: torch.Tensor) -> np.ndarray | None:
        """Whether each trajectory of x (n, T, *Q) is a motion the task allows (toy2d: a collision-free path from
        start to goal; waving: within the joint limits), bool (n,); None where the task cannot check."""
        return None

    def extra_metrics(self, data: TaskData, seen: Sequence[tuple[TextSpec, torch.Tensor]]) -> dict[str, float | None]:
        """Task-specific metrics of the samples of the seen texts (e.g. robot feasibility); keys of
        ``extra_columns``."""
        return {}

    # ---- pictures -----------------------------------------------------------------------------
    @property
    def primary_attribute(self) -> str | None:
        return self.attribute_names[0] if self.attribute_names else None

    @property
    def is_3d(self) -> bool:
        return self.space == "SE3" or self.space == "R3"

    def new_axis(self, fig: "plt.Figure", rows: int, cols: int, k: int):
        return fig.add_subplot(rows, cols, k, projection="3d" if self.is_3d else None)

    def draw(self, ax, x: np.ndarray, color, alpha: float = 0.5, lw: float = 0.8) -> None:
        """Draw trajectories x (n, T, *Q) in one colour on an axis made by :meth:`new_axis`."""
        from mmfp.core.plotting import draw_generic

        draw_generic(ax, x, self.space, color, alpha=alpha, lw=lw)

    def plot_demonstrations(self, data: TaskData, out: str | Path) -> Path:
        """The demonstrations, one panel per attribute, coloured by its value."""
        from mmfp.core.plotting import plot_demos_by_attribute

        return plot_demos_by_attribute(data, out)

    def figure_texts(self, data: TaskData) -> list[str]:
        """Texts whose samples are drawn after training (MLflow figures)."""
        return [s.text for s in data.texts][:8]
