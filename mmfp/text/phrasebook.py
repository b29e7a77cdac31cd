"""Compositional paraphrase generator: a per-task "phrasebook" of templates and fillers.

A phrasebook is a JSON file::

    {"slots":      {"<slot>": ["filler", ...], ...},                        # generic: verbs, politeness, goals...
     "attributes": {"<attribute>": {"<value>": ["filler", ...], ...}, ...},  # one slot per attribute
     "templates":  {"<key>": ["template with {slot} and {attribute} placeholders", ...], ...}}

* Slot and attribute names are Python identifiers (``verb``, ``passage``); attribute *values* are any strings
  (``"very left"``). A name is either a slot or an attribute, not both.
* A template key is the ``+``-joined sorted names of the attributes a text names: ``""`` for a text naming
  none, ``"passage"``, ``"direction+style"``. Every template of a key names exactly those attributes.
* ``{name}`` placeholders may appear in templates and in fillers; a filler may name generic slots only (not
  attributes), without cycles. Each occurrence is filled independently and uniformly; a filler may be ``""``
  and may be listed twice to be drawn twice as often. Literal braces are not supported.
* An optional top-level ``"description"`` string says what the book is about; other keys are errors.
* Case: a template starting with a placeholder gets its first letter capitalised; a template starting with
  ``~`` (the marker is dropped) is casual lower-case style: the whole sentence is lower-cased. Otherwise the
  template's own case is kept, except that a letter after ``. ``, ``? `` or ``! `` (a second sentence) is
  capitalised.
* Sentences are whitespace-normalised: runs of spaces collapse, no space before ``, . ! ? ; :``, a comma
  before other punctuation is dropped, leading and trailing ``, ; :`` are dropped.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
from dataclasses import dataclass
from math import prod
from pathlib import Path
from typing import Iterable, Mapping

from mmfp.errors import MMFPError

LOWER_MARK = "~"
_FIELD = re.compile(r"\{([^{}]*)\}")
_SENTENCE_START = re.compile(r"([.!?] )([a-z])")  # a new sentence inside a drawn one


def normalise(text: str) -> str:
    """The comparison key of a sentence: case-folded, with every space and punctuation character removed."""
    return "".join(ch for ch in text.casefold() if ch.isalnum())


def tidy(text: str) -> str:
    """Whitespace- and punctuation-normalised sentence (see the module docstring)."""
    text = re.sub(r"\s+", " ", text).strip()
    text = re.sub(r" ([,.!?;:])", r"\1", text)
    text = re.sub(r",+(?=[,.!?;:])", "", text)
    return text.strip(",;: ")


def seed_for(task_name: str, text: str, base_seed: int) -> int:
    """A seed for one (task, text, base seed), stable across runs and machines (sha256, not ``hash``)."""
    digest = hashlib.sha256(f"{task_name}\x00{text}\x00{int(base_seed)}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


def _fillers(where: str, value: object) -> list[str]:
    if not isinstance(value, list) or not value:
        raise MMFPError(f"{where} has no fillers; give it a non-empty list of strings")
    bad = [f for f in value if not isinstance(f, str)]
    if bad:
        raise MMFPError(f"{where} has a non-string filler {bad[0]!r}; fillers must be strings")
    return list(value)  # a repeated filler is drawn more often (counted once by count_combinations)


@dataclass(frozen=True)
class Phrasebook:
    """Templates and fillers of one task; build with :meth:`from_file` or directly (both validate)."""

    slots: dict[str, list[str]]
    attributes: dict[str, dict[str, list[str]]]
    templates: dict[str, list[str]]
    source: str = "phrasebook"

    @classmethod
    def from_file(cls, path: str | Path) -> "Phrasebook":
        try:
            raw = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MMFPError(f"cannot read phrasebook {path}: {exc}") from None
        if not isinstance(raw, dict):
            raise MMFPError(f"phrasebook {path}: the top level must be an object with slots, attributes, templates")
        for key in ("slots", "attributes", "templates"):
            if not isinstance(raw.get(key), dict):
                raise MMFPError(f"phrasebook {path}: missing or non-object key {key!r}")
        extra = sorted(set(raw) - {"slots", "attributes", "templates", "description"})
        if extra:
            raise MMFPError(f"phrasebook {path}: unknown top-level key {extra[0]!r}; "
                            "expected slots, attributes, templates and optionally description")
        return cls(raw["slots"], raw["attributes"], raw["templates"], source=f"phrasebook {path}")

    def __post_init__(self) -> None:
        src = self.source
        slots = {k: _fillers(f"{src}: slot {k!r}", v) for k, v in self.slots.items()}
        attrs: dict[str, dict[str, list[str]]] = {}
        for name, values in self.attributes.items():
            if not isinstance(values, dict) or not values:
                raise MMFPError(f"{src}: attribute {name!r} must map each value to a list of fillers")
            attrs[name] = {v: _fillers(f"{src}: attribute {name!r} value {v!r}", f) for v, f in values.items()}
        for name in [*slots, *attrs]:
            if not name.isidentifier():
                raise MMFPError(f"{src}: name {name!r} is not an identifier; use letters, digits and _")
        if set(slots) & set(attrs):
            raise MMFPError(f"{src}: {sorted(set(slots) & set(attrs))[0]!r} is both a slot and an attribute")
        templates = {k: _fillers(f"{src}: template key {k!r}", v) for k, v in self.templates.items()}
        object.__setattr__(self, "slots", slots)
        object.__setattr__(self, "attributes", attrs)
        object.__setattr__(self, "templates", templates)
        for key, temps in templates.items():
            names = key.split("+") if key else []
            if names != sorted(set(names)) or any(n not in attrs for n in names):
                raise MMFPError(f"{src}: template key {key!r} must be '+'-joined sorted attribute names of {sorted(attrs)}")
            for t in temps:
                fields = set(_FIELD.findall(t))
                unknown = fields - set(slots) - set(attrs)
                if unknown:
                    raise MMFPError(f"{src}: template {t!r} names unknown slot {sorted(unknown)[0]!r}")
                if fields & set(attrs) != set(names):
                    raise MMFPError(f"{src}: template {t!r} under key {key!r} must name exactly the attributes {names}")
        for where, fill in [(f"slot {k!r}", f) for k, fs in slots.items() for f in fs] + [
                (f"attribute {a!r} value {v!r}", f) for a, vs in attrs.items() for v, fs in vs.items() for f in fs]:
            for name in _FIELD.findall(fill):
                if name not in slots:
                    raise MMFPError(f"{src}: {where} filler {fill!r} names {name!r}, which is not a generic slot")
        done: set[str] = set()

        def visit(name: str, path: tuple[str, ...]) -> None:  # depth-first: a slot on its own path is a cycle
            if name in path:
                raise MMFPError(f"{src}: slots refer to each other in a cycle: {' -> '.join(path + (name,))}")
            if name not in done:
                for sub in (s for f in slots[name] for s in _FIELD.findall(f)):
                    visit(sub, path + (name,))
                done.add(name)

        for name in slots:
            visit(name, ())

    # ---- drawing ------------------------------------------------------------------------------
    def key_for(self, attributes: Mapping[str, str]) -> str:
        """The template key of a text naming ``attributes`` (checked: known attributes, values and key)."""
        for name, value in attributes.items():
            if name not in self.attributes:
                raise MMFPError(f"{self.source}: unknown attribute {name!r}; known: {sorted(self.attributes)}")
            if value not in self.attributes[name]:
                raise MMFPError(f"{self.source}: attribute {name!r} has no value {value!r}; "
                                f"known: {sorted(self.attributes[name])}")
        key = "+".join(sorted(attributes))
        if key not in self.templates:
            raise MMFPError(f"{self.source}: no templates for key {key!r}; add templates[{key!r}]")
        return key

    def _choices(self, name: str, attributes: Mapping[str, str]) -> list[str]:
        return self.attributes[name][attributes[name]] if name in self.attributes else self.slots[name]

    def _fill(self, text: str, attributes: Mapping[str, str], rng: random.Random) -> str:
        return _FIELD.sub(lambda m: self._fill(rng.choice(self._choices(m.group(1), attributes)), attributes, rng),
                          text)

    def render(self, template: str, attributes: Mapping[str, str], rng: random.Random) -> str:
        """One sentence from ``template``, fillers drawn uniformly with ``rng``, tidied and cased."""
        lower = template.startswith(LOWER_MARK)
        body = template[len(LOWER_MARK):] if lower else template
        text = tidy(self._fill(body, attributes, rng))
        if lower:
            return text.lower()
        text = _SENTENCE_START.sub(lambda m: m.group(1) + m.group(2).upper(), text)
        return text[:1].upper() + text[1:] if body.startswith("{") else text

    def generate(self, attributes: dict[str, str], n: int, seed: int, exclude: Iterable[str] = ()) -> list[str]:
        """Up to ``n`` distinct sentences for a text naming ``attributes`` (a template drawn uniformly, then each
        filler), deterministic given ``seed``. Sentences equal to an ``exclude`` entry or to an earlier draw up to
        case, spaces and punctuation are dropped; after ``50 n`` draws it stops and returns what it has."""
        templates = self.templates[self.key_for(attributes)]
        rng = random.Random(seed)
        seen = {normalise(e) for e in exclude}
        out: list[str] = []
        for _ in range(50 * max(n, 0)):
            if len(out) >= n:
                break
            sentence = self.render(rng.choice(templates), attributes, rng)
            key = normalise(sentence)
            if key and key not in seen:
                seen.add(key)
                out.append(sentence)
        return out

    # ---- inspection ---------------------------------------------------------------------------
    def _count(self, text: str, attributes: Mapping[str, str]) -> int:
        return prod(sum(self._count(f, attributes) for f in dict.fromkeys(self._choices(name, attributes)))
                    for name in _FIELD.findall(text))

    def count_combinations(self, attributes: Mapping[str, str]) -> int:
        """The number of distinct (template, filler...) choices for a text naming ``attributes``: the number of
        distinct sentences the book can form, less any choices that read the same after normalisation."""
        return sum(self._count(t, attributes) for t in dict.fromkeys(self.templates[self.key_for(attributes)]))

    def expand(self, text: str, attributes: Mapping[str, str] | None = None) -> list[str]:
        """Every distinct string ``text`` (a filler or template) can expand to, untidied (for small fillers: tests)."""
        attributes = attributes or {}
        parts = _FIELD.split(text)  # literal, name, literal, name, ...
        out = [""]
        for i, part in enumerate(parts):
            options = [part] if i % 2 == 0 else [e for f in self._choices(part, attributes)
                                                 for e in self.expand(f, attributes)]
            out = list(dict.fromkeys(o + p for o in out for p in options))
        return out

    def phrases(self, attribute: str, value: str) -> list[str]:
        """Every fully expanded filler of one attribute value."""
        return list(dict.fromkeys(e for f in self.attributes[attribute][value] for e in self.expand(f)))
