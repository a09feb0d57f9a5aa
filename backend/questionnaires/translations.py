"""The questionnaires' bundled wordings in Dutch and German, with where each comes from.

English is the wording of the questionnaire modules themselves (its source is
:data:`ENGLISH_SOURCES`). Every other language's wording steerlab bundles is a wording file in
``bundled/`` (``nasa_tlx.nl.yaml`` …), in the same format as a lab's own wording files and
checked and applied by the same code (``wordings``); each file's ``source`` says whether the
wording is a published translation or **ours**, and which published translation exists. The
wording shown and its source are stored with every answer (``QuestionnaireResponse.language``
/ ``.wording``), so a change of wording here never blurs what a participant read.
``docs/science.md`` has the same table with the reasoning.

Scoring never depends on the language: the items, their order, their answers and their
coding are the same in every language (a 5-box Van der Laan line keeps its left pole left).
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path

from backend.questionnaires.base import LANGUAGES, Questionnaire
from backend.questionnaires.wordings import Wordings, apply_wording, load_wordings

__all__ = ["BUNDLED_DIR", "ENGLISH_SOURCES", "LANGUAGES", "bundled", "sources", "translate"]

BUNDLED_DIR = Path(__file__).with_name("bundled")
"""steerlab's own wording files, one per questionnaire and language other than English."""

ENGLISH_SOURCES: dict[str, str] = {
    "nasa_tlx": "Hart & Staveland (1988), the NASA-TLX rating-scale wording.",
    "van_der_laan": "Van der Laan, Heino & De Waard (1997), the English item pairs.",
    "nausea": (
        "Oudshoorn et al. (2018) levels 1 and 6; levels 2-5 ours after the MISC (Bos et al. 2005)."
    ),
}


@cache
def bundled() -> Wordings:
    """The bundled wording files, checked (a broken or missing one is steerlab's own bug)."""
    from backend.questionnaires import NAMES

    found = load_wordings(BUNDLED_DIR)
    missing = [
        f"{name}.{code}"
        for name in NAMES
        for code in LANGUAGES
        if code != "en" and (name, code) not in found
    ]
    if missing:
        lacking = ", ".join(missing)
        raise RuntimeError(f"steerlab's bundled wordings lack {lacking} in {BUNDLED_DIR}")
    return found


def sources() -> dict[tuple[str, str], str]:
    """(questionnaire, language) → where steerlab's bundled wording of it comes from."""
    found = {(name, "en"): source for name, source in ENGLISH_SOURCES.items()}
    found.update({key: data["source"] for key, data in bundled().items()})
    return found


def translate(questionnaire: Questionnaire, language: str) -> Questionnaire:
    """``questionnaire`` (its English definition) in steerlab's wording in ``language``."""
    if language not in LANGUAGES:
        raise ValueError(f"language must be one of {', '.join(LANGUAGES)}, got {language!r}")
    if language == "en":
        return replace(
            questionnaire, language="en", wording_source=ENGLISH_SOURCES[questionnaire.name]
        )
    return apply_wording(questionnaire, bundled()[(questionnaire.name, language)], language)
