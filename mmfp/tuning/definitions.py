"""Study definitions: what a study tunes, on which task and method, with which trial budget.

The definitions themselves live in ``studies/`` (one module per method family, search spaces as data, see
:mod:`mmfp.tuning.space`); they register here on import.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from mmfp.errors import MMFPError
from mmfp.tuning.space import SearchSpace

Suggest = Callable[[Any], dict[str, Any]]  # optuna.Trial -> {"dotted.params.key": value}


@dataclass(frozen=True)
class StudyDefinition:
    """A study: ``space`` (or a ``suggest`` function) gives each trial's params overrides; ``budget`` is a fixed
    override for every trial (shorter runs). The objective and its validation texts: :mod:`mmfp.tuning.objective`."""

    name: str
    task: str
    method: str
    suggest: Suggest | None = None
    budget: Mapping[str, Any] = field(default_factory=dict)
    directions: tuple[str, ...] = ("minimize",)
    n_trials: int = 30
    timeout: float | None = None
    n_samples: int = 50  # samples per validation text
    val_fraction: float = 0.34  # share of each text's training paraphrases held back for validation
    # weight of the smoothness term of the objective: jerk_weight x log10(samples' jerk / demonstrations' jerk)
    # (0: the objective ignores smoothness, as the first studies did; see mmfp.tuning.objective)
    jerk_weight: float = 0.0
    seed: int = 0
    # pruning (single objective): the validation metric reported each epoch, divided by the value of the params
    # key ``prune_divide_by`` when set. It must be comparable across trials: MMFP's val/loss adds gamma x the
    # text term and its flow-matching loss grows with the latent dim (pruned on it: 20 of 21 pruned trials had m >= 4).
    prune_monitor: str | None = "val/loss"
    prune_divide_by: str | None = None
    space: SearchSpace | None = None

    def __post_init__(self) -> None:
        if self.suggest is None:
            if self.space is None:
                raise MMFPError(f"study {self.name!r}: give a search space or a suggest function")
            object.__setattr__(self, "suggest", self.space.suggest)

    def replay(self, trial_params: Mapping[str, Any]) -> dict[str, Any]:
        """The params overrides of a finished trial, from its Optuna ``params``."""
        if self.space is not None:
            return self.space.overrides(trial_params)
        import optuna

        return self.suggest(optuna.trial.FixedTrial(dict(trial_params)))  # type: ignore[misc]


_STUDIES: dict[str, StudyDefinition] = {}


def register_study(defn: StudyDefinition) -> StudyDefinition:
    _STUDIES[defn.name] = defn
    return defn


def _load_definitions() -> None:
    import studies

    for info in pkgutil.iter_modules(studies.__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"studies.{info.name}")


def study_names() -> list[str]:
    _load_definitions()
    return sorted(_STUDIES)


def get_study(name: str) -> StudyDefinition:
    _load_definitions()
    if name not in _STUDIES:
        raise MMFPError(f"unknown study {name!r}; choose one of: {', '.join(sorted(_STUDIES))}")
    return _STUDIES[name]
