"""Shared pieces of the questionnaires: item definitions and answer-validation errors.

A questionnaire is a list of items, each with an exact prompt, its anchors or options, and
the set of answers it accepts. Answers arrive as a mapping item name → value, are checked
against the definition as a whole (every problem reported at once, nothing stored unless all
pass) and are stored exactly as given; scores are computed from them by pure functions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["LANGUAGES", "AnswerError", "Item", "ItemProblem", "Option", "Questionnaire"]

LANGUAGES: dict[str, str] = {"en": "English", "nl": "Nederlands", "de": "Deutsch"}
"""Languages of the tablet questionnaires (code → name in that language); the tablet's own
texts exist in these."""


@dataclass(frozen=True)
class Option:
    """One choice of a categorical item."""

    value: int
    label: str


@dataclass(frozen=True)
class Item:
    """One question. ``kind`` is "scale" (integers min..max in steps), or "choice" (options)."""

    name: str
    prompt: str
    kind: str
    minimum: int = 0
    maximum: int = 0
    step: int = 1
    left_anchor: str = ""
    right_anchor: str = ""
    options: tuple[Option, ...] = ()
    show_numbers: bool = True
    """Whether the participant sees the numbers (NASA-TLX marks hide them)."""

    def accepted(self) -> list[Any]:
        if self.kind == "choice":
            return [o.value for o in self.options]
        return list(range(self.minimum, self.maximum + 1, self.step))


@dataclass(frozen=True)
class ItemProblem:
    """Why one item's answer was refused."""

    item: str
    reason: str


class AnswerError(ValueError):
    """Answers that do not fit the questionnaire; ``problems`` names every item and why."""

    def __init__(self, questionnaire: str, problems: list[ItemProblem]) -> None:
        self.questionnaire = questionnaire
        self.problems = problems
        text = "; ".join(f"{p.item}: {p.reason}" for p in problems)
        super().__init__(f"invalid {questionnaire} answers: {text}")


@dataclass(frozen=True)
class Questionnaire:
    """A questionnaire definition (exact wording) with its validation."""

    name: str
    title: str
    instructions: str
    items: tuple[Item, ...]
    reference: str = ""
    extra_choice_items: tuple[Item, ...] = field(default=())
    language: str = "en"
    """Language of the wording (:data:`LANGUAGES`)."""
    wording_source: str = ""
    """Where this wording comes from: a published translation, or ours."""

    def all_items(self) -> tuple[Item, ...]:
        return self.items + self.extra_choice_items

    def public(self) -> dict[str, Any]:
        """The definition as JSON-ready data (what a tablet renders)."""
        return asdict(self)

    def validate(self, answers: Mapping[str, Any]) -> dict[str, Any]:
        """Check every item; return the answers unchanged or raise :class:`AnswerError`."""
        if not isinstance(answers, Mapping):
            raise AnswerError(self.name, [ItemProblem("answers", "must be an object")])
        problems: list[ItemProblem] = []
        items = {item.name: item for item in self.all_items()}
        for name in answers:
            if name not in items:
                problems.append(ItemProblem(str(name), "is not an item of this questionnaire"))
        for item in self.all_items():
            if item.name not in answers:
                problems.append(ItemProblem(item.name, "is missing"))
                continue
            value = answers[item.name]
            accepted = item.accepted()
            if isinstance(value, bool) or not isinstance(value, int):
                problems.append(ItemProblem(item.name, f"must be an integer ({_describe(item)})"))
            elif value not in accepted:
                if item.kind == "scale" and item.minimum <= value <= item.maximum:
                    problems.append(
                        ItemProblem(item.name, f"{value} is not a multiple of {item.step}")
                    )
                else:
                    problems.append(
                        ItemProblem(item.name, f"{value!r} is out of range ({_describe(item)})")
                    )
        if problems:
            raise AnswerError(self.name, problems)
        return dict(answers)


def _describe(item: Item) -> str:
    if item.kind == "choice":
        return ", ".join(repr(o.value) for o in item.options)
    return f"integers {item.minimum}..{item.maximum} in steps of {item.step}"
