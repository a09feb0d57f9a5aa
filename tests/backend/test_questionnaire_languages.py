"""The questionnaires in English, Dutch and German: the same items, answers and coding in
every language, only the words differ, and each wording names its source."""

from __future__ import annotations

import dataclasses

import pytest

from backend import questionnaires
from backend.questionnaires.translations import BUNDLED_DIR, LANGUAGES, sources
from backend.questionnaires.wordings import wording_problems

TEXT_FIELDS = {"prompt", "left_anchor", "right_anchor"}


def _structure(item) -> dict:
    data = dataclasses.asdict(item)
    for name in TEXT_FIELDS:
        data.pop(name)
    data["options"] = [option["value"] for option in data["options"]]
    return data


@pytest.mark.parametrize("name", questionnaires.NAMES)
@pytest.mark.parametrize("language", [code for code in LANGUAGES if code != "en"])
def test_a_translation_keeps_every_item_and_answer_and_changes_every_text(name, language):
    english = questionnaires.definition(name, weighted=True)
    other = questionnaires.definition(name, weighted=True, language=language)
    assert [_structure(i) for i in other.all_items()] == [
        _structure(i) for i in english.all_items()
    ]
    assert other.title and other.instructions != english.instructions
    for mine, theirs in zip(other.all_items(), english.all_items(), strict=True):
        assert mine.prompt and mine.prompt != theirs.prompt
        labels = [o.label for o in mine.options]
        assert all(labels) and (not labels or labels != [o.label for o in theirs.options])
        if theirs.left_anchor:
            assert mine.left_anchor != theirs.left_anchor
    assert other.language == language and other.wording_source == sources()[(name, language)]
    # an answer means the same in every language: the scores do not depend on it
    answers = {i.name: i.accepted()[-1] for i in english.all_items()}
    assert questionnaires.score(name, answers, weighted=True) == questionnaires.score(
        name, questionnaires.validate(name, answers, weighted=True), weighted=True
    )


def test_every_questionnaire_and_language_says_where_its_wording_comes_from():
    assert set(sources()) == {(n, code) for n in questionnaires.NAMES for code in LANGUAGES}
    for (name, code), source in sources().items():
        assert source.strip(), (name, code)
        if code != "en":
            assert source.startswith("ours"), (name, code)  # no published text is bundled


def test_the_wording_record_holds_what_was_shown():
    shown = questionnaires.definition("nausea", language="de")
    record = questionnaires.wording(shown)
    assert record["language"] == "de" and record["title"] == "Wie fühlen Sie sich?"
    assert record["items"]["level"]["options"][6] == "Erbrechen"
    with pytest.raises(ValueError, match="language"):
        questionnaires.definition("nausea", language="fr")


def test_the_bundled_wordings_are_wording_files_a_lab_could_have_written():
    """steerlab's own Dutch and German texts are files of the lab wording format, one per
    questionnaire and language, each passing the check a lab's file must pass."""
    import yaml

    files = sorted(path.name for path in BUNDLED_DIR.glob("*.yaml"))
    expected = [f"{n}.{code}.yaml" for n in questionnaires.NAMES for code in LANGUAGES]
    assert files == sorted(name for name in expected if not name.endswith(".en.yaml"))
    for path in BUNDLED_DIR.glob("*.yaml"):
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        name, code = path.stem.split(".")
        assert (data["questionnaire"], data["language"]) == (name, code)
        english = questionnaires.english_definition(name, weighted=True)
        assert wording_problems(english, data) == [], path.name
        shown = questionnaires.definition(name, weighted=True, language=code)
        record = questionnaires.wording(shown)
        assert {"questionnaire": name, **record} == data
