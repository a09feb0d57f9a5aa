"""A lab's own questionnaire wordings: published translations steerlab cannot bundle.

steerlab bundles English and its own Dutch and German wordings (``translations``: files of
this same format in ``bundled/``, marked as ours). A lab that holds a published translation
(the authors' Dutch Van der Laan scale, Pfendler's German NASA-TLX) puts it in a YAML file
in the wordings folder (``server.wordings_dir``, default ``<data_dir>/wordings``); the
tablet and the paper forms then show that text for that language, and every answer stores
it with the source the file names. ``steerlab wordings template NAME LANGUAGE`` writes the
file to start from.

A wording file has the shape of the wording stored with each answer
(:func:`wording`): the questionnaire, the language, the source, the title, the
instructions and, per item, its prompt, its two anchors and its options' labels. Items,
answers and coding never change: a file that names other items, drops one or gives an
anchor where there is none is refused, naming the file, the item and what is wrong.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from backend.questionnaires.base import LANGUAGES, Questionnaire

__all__ = [
    "WordingError",
    "Wordings",
    "apply_wording",
    "load_wordings",
    "template",
    "wording",
    "wording_problems",
]

Wordings = dict[tuple[str, str], dict[str, Any]]
"""(questionnaire, language) → a checked wording file's contents."""


class WordingError(ValueError):
    """A wording file that cannot be used; the message names the file and the problem."""


def wording(questionnaire: Questionnaire) -> dict[str, Any]:
    """What a participant read: language, source, title, instructions and every item's
    prompt, anchors and option labels (stored with each answer; a wording file's shape)."""
    return {
        "language": questionnaire.language,
        "source": questionnaire.wording_source,
        "title": questionnaire.title,
        "instructions": questionnaire.instructions,
        "items": {
            item.name: {
                "prompt": item.prompt,
                **(
                    {"anchors": [item.left_anchor, item.right_anchor]}
                    if item.left_anchor or item.right_anchor
                    else {}
                ),
                **({"options": {o.value: o.label for o in item.options}} if item.options else {}),
            }
            for item in questionnaire.all_items()
        },
    }


def _text(value: Any, where: str, problems: list[str]) -> None:
    if not isinstance(value, str) or not value.strip():
        problems.append(f"{where}: must be a non-empty text")


def wording_problems(english: Questionnaire, data: dict[str, Any]) -> list[str]:
    """What keeps ``data`` from being a wording of ``english`` (the weighted definition for
    the NASA-TLX, so that its pairwise items are covered too), one line each."""
    problems: list[str] = []
    for key in ("source", "title", "instructions"):
        _text(data.get(key), key, problems)
    items = data.get("items")
    if not isinstance(items, dict):
        return [*problems, "items: must map each item's name to its texts"]
    expected = {item.name: item for item in english.all_items()}
    for name in sorted(set(expected) - set(items)):
        problems.append(f"items: {name} is missing")
    for name in sorted(set(items) - set(expected)):
        problems.append(f"items: {name} is not an item of {english.name}")
    for name, item in expected.items():
        if name not in items:
            continue  # said above
        texts = items[name]
        if not isinstance(texts, dict):
            problems.append(f"items.{name}: must have a prompt (and anchors or options)")
            continue
        _text(texts.get("prompt"), f"items.{name}.prompt", problems)
        has_anchors = bool(item.left_anchor or item.right_anchor)
        anchors = texts.get("anchors")
        if has_anchors:
            if not (isinstance(anchors, list) and len(anchors) == 2):
                problems.append(f"items.{name}.anchors: must be [left, right]")
            else:
                for side, anchor in zip(("left", "right"), anchors, strict=True):
                    _text(anchor, f"items.{name}.anchors ({side})", problems)
        elif anchors is not None:
            problems.append(f"items.{name}.anchors: this item has no anchors")
        options = texts.get("options")
        values = [str(o.value) for o in item.options]
        if values:
            if not isinstance(options, dict):
                problems.append(f"items.{name}.options: must give a label per answer {values}")
                continue
            given = {str(value): label for value, label in options.items()}
            if sorted(given) != sorted(values):
                problems.append(
                    f"items.{name}.options: the answers are {values}, the file has {sorted(given)}"
                )
            for value in values:
                if value in given:
                    _text(given[value], f"items.{name}.options.{value}", problems)
        elif options is not None:
            problems.append(f"items.{name}.options: this item has no options")
    return problems


def apply_wording(
    questionnaire: Questionnaire, data: dict[str, Any], language: str
) -> Questionnaire:
    """``questionnaire`` (its English definition) shown in the checked wording ``data``."""
    texts = data["items"]

    def reworded(item):
        own = texts[item.name]
        changes: dict[str, Any] = {"prompt": own["prompt"]}
        if item.left_anchor or item.right_anchor:
            changes["left_anchor"], changes["right_anchor"] = own["anchors"]
        if item.options:
            labels = {str(value): label for value, label in own["options"].items()}
            changes["options"] = tuple(
                replace(option, label=labels[str(option.value)]) for option in item.options
            )
        return replace(item, **changes)

    return replace(
        questionnaire,
        title=data["title"],
        instructions=data["instructions"],
        items=tuple(reworded(item) for item in questionnaire.items),
        extra_choice_items=tuple(reworded(item) for item in questionnaire.extra_choice_items),
        language=language,
        wording_source=data["source"],
    )


def load_wordings(directory: Path) -> Wordings:
    """Every ``*.yaml`` wording file in ``directory`` (none if it does not exist), checked;
    :class:`WordingError` names the first file that cannot be used and all its problems."""
    from backend.questionnaires import NAMES, english_definition

    found: Wordings = {}
    origin: dict[tuple[str, str], Path] = {}
    if not directory.is_dir():
        return found
    for path in sorted(directory.glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as error:
            mark = getattr(error, "problem_mark", None)
            line = f" (line {mark.line + 1})" if mark is not None else ""
            raise WordingError(f"{path}{line}: not YAML: {error}") from None
        except (OSError, UnicodeDecodeError) as error:
            raise WordingError(f"{path}: cannot be read: {error}") from None
        if not isinstance(data, dict):
            raise WordingError(f"{path}: must be a mapping (questionnaire, language, source, …)")
        name, language = data.get("questionnaire"), data.get("language")
        if name not in NAMES:
            raise WordingError(f"{path}: questionnaire: one of {', '.join(NAMES)}, got {name!r}")
        if language not in LANGUAGES:
            raise WordingError(
                f"{path}: language: one of {', '.join(LANGUAGES)} (the tablet's own texts "
                f"exist in these), got {language!r}"
            )
        if (name, language) in found:
            raise WordingError(
                f"{path}: {name} in {language} is given twice (also {origin[(name, language)]})"
            )
        problems = wording_problems(english_definition(name, weighted=True), data)
        if problems:
            raise WordingError(f"{path}: " + "; ".join(problems))
        found[(name, language)] = data
        origin[(name, language)] = path
    return found


def template(name: str, language: str) -> str:
    """A wording file of questionnaire ``name`` in ``language`` to start from: the wording
    steerlab bundles, with a comment saying what to replace."""
    from backend.questionnaires import definition

    shown = wording(definition(name, weighted=True, language=language))
    body = {"questionnaire": name, **shown}
    header = (
        f"# steerlab wording file: {name} in {LANGUAGES[language]}.\n"
        "# Replace the texts with the published translation and say where it comes from in\n"
        "# `source` (authors, year, where it was published). Keep every item name, the two\n"
        "# anchors' sides and the answers' values: only the words change, never the coding.\n"
        "# Put the file in the wordings folder (server.wordings_dir, default\n"
        "# <data_dir>/wordings) and check it with `steerlab wordings check`.\n"
    )
    return header + yaml.safe_dump(body, allow_unicode=True, sort_keys=False, width=88)
