"""Questionnaires of the study: exact definitions, validation of answers, pure scoring.

``definition(name, weighted=..., language=..., wordings=...)`` returns the wording a tablet
renders (in English, Dutch or German: ``translations``, steerlab's bundled wording files
with where each wording comes from, or a lab's own wording file, ``wordings``);
``validate(name, answers, ...)`` checks answers as a whole (raises
:class:`~backend.questionnaires.base.AnswerError` naming each item and why);
``score(name, answers, ...)`` computes scores from validated raw answers.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from backend.questionnaires import nasa_tlx, nausea, van_der_laan
from backend.questionnaires.base import LANGUAGES, AnswerError, Item, ItemProblem, Questionnaire
from backend.questionnaires.translations import translate
from backend.questionnaires.wordings import Wordings, apply_wording, wording

__all__ = [
    "LANGUAGES",
    "NAMES",
    "AnswerError",
    "Item",
    "ItemProblem",
    "Questionnaire",
    "Wordings",
    "definition",
    "english_definition",
    "score",
    "validate",
    "wording",
]

NAMES = ("nasa_tlx", "nausea", "van_der_laan")


def english_definition(name: str, *, weighted: bool = False) -> Questionnaire:
    """Questionnaire ``name`` as defined, in English (``weighted``: NASA-TLX only)."""
    if name == "nasa_tlx":
        return nasa_tlx.definition(weighted=weighted)
    if name == "nausea":
        return nausea.definition()
    if name == "van_der_laan":
        return van_der_laan.definition()
    raise ValueError(f"unknown questionnaire {name!r}; known: {', '.join(NAMES)}")


def definition(
    name: str, *, weighted: bool = False, language: str = "en", wordings: Wordings | None = None
) -> Questionnaire:
    """The definition of questionnaire ``name`` in ``language`` (``weighted`` applies to
    NASA-TLX only): in the lab's wording file for it if ``wordings`` has one, else in the
    wording steerlab bundles."""
    english = english_definition(name, weighted=weighted)
    if wordings and (name, language) in wordings:
        return apply_wording(english, wordings[(name, language)], language)
    return translate(english, language)


def validate(name: str, answers: Mapping[str, Any], *, weighted: bool = False) -> dict[str, Any]:
    """Validated copy of ``answers`` or :class:`AnswerError`."""
    return definition(name, weighted=weighted).validate(answers)


def score(name: str, answers: Mapping[str, Any], *, weighted: bool = False) -> dict[str, float]:
    """Scores of validated answers."""
    validated = validate(name, answers, weighted=weighted)
    if name == "nasa_tlx":
        return nasa_tlx.score(validated, weighted=weighted)
    if name == "nausea":
        return nausea.score(validated)
    return van_der_laan.score(validated)
