"""Search spaces as data: named distributions, and the params keys each trial sets from them.

A :class:`SearchSpace` is what a study in ``studies/`` declares::

    SearchSpace(
        params={"width": Choice(256, 512), "lr": Float(3e-4, 3e-3, log=True)},
        keys={"methods.tcvae.{task}.lr": "lr", "methods.tcvae.{task}.encoder_hidden": ("width", 256, 128)},
    ).for_task("pouring")

A key's target is a parameter name, a tuple (a list whose strings name parameters and whose numbers are
constants) or :class:`Repeat` (one parameter repeated as many times as another says). Parameters are
suggested in the order given, so a study resumed from its journal draws as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Union


@dataclass(frozen=True)
class Float:
    low: float
    high: float
    log: bool = False

    def suggest(self, trial: Any, name: str) -> float:
        return trial.suggest_float(name, self.low, self.high, log=self.log)


@dataclass(frozen=True)
class Int:
    low: int
    high: int
    log: bool = False

    def suggest(self, trial: Any, name: str) -> int:
        return trial.suggest_int(name, self.low, self.high, log=self.log)


@dataclass(frozen=True)
class Choice:
    options: tuple[Any, ...]

    def __init__(self, *options: Any) -> None:
        object.__setattr__(self, "options", tuple(options))

    def suggest(self, trial: Any, name: str) -> Any:
        return trial.suggest_categorical(name, list(self.options))


@dataclass(frozen=True)
class Repeat:
    """``[values[name]] * values[times]`` (``times`` a parameter name or a number): e.g. width x depth."""

    name: str
    times: str | int


Distribution = Union[Float, Int, Choice]
Target = Union[str, tuple, Repeat]


@dataclass(frozen=True)
class SearchSpace:
    params: Mapping[str, Distribution]
    keys: Mapping[str, Target] = field(default_factory=dict)

    def for_task(self, task: str) -> "SearchSpace":
        """The space with ``{task}`` in its keys filled in."""
        return SearchSpace(dict(self.params), {k.format(task=task): v for k, v in self.keys.items()})

    def suggest(self, trial: Any) -> dict[str, Any]:
        """Draw every parameter from an Optuna trial; return the trial's params overrides (dotted keys)."""
        return self.overrides({name: dist.suggest(trial, name) for name, dist in self.params.items()})

    def overrides(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The params overrides for given parameter values (a finished trial's ``params``)."""
        return {key: _resolve(target, values) for key, target in self.keys.items()}


def _resolve(target: Target, values: Mapping[str, Any]) -> Any:
    if isinstance(target, Repeat):
        times = values[target.times] if isinstance(target.times, str) else target.times
        return [values[target.name]] * int(times)
    if isinstance(target, tuple):
        return [values[t] if isinstance(t, str) else t for t in target]
    return values[target]
