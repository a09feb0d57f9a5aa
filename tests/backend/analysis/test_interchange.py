"""Wide table, SPSS files, codebook and data package of the export bundle, read back with
the real readers: pyreadstat for the .sav files and frictionless for the data package."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pyreadstat
import pytest

from backend.analysis.export import load_simulation_dir
from backend.analysis.interchange import long_tables, wide_column, write_interchange
from backend.analysis.measures import MEASURE_COLUMNS


@pytest.fixture(scope="module")
def bundle(small_study, tmp_path_factory):
    """The interchange files of the small study, written as the export bundle writes them
    (the whole bundle, statistics included, is test_analysis_cli_export's)."""
    from backend.analysis.questionnaires import score_questionnaires

    out = tmp_path_factory.mktemp("bundle") / "study"
    out.mkdir()
    study = load_simulation_dir(small_study)
    measures = pd.read_csv(small_study / "measures.csv")
    scored = score_questionnaires(study.questionnaires)
    measures.to_csv(out / "measures.csv", index=False)
    study.trials.to_csv(out / "trials.csv", index=False)
    study.participants.to_csv(out / "participants.csv", index=False)
    study.questionnaires.to_csv(out / "questionnaires_raw.csv", index=False)
    scored.to_csv(out / "questionnaires_scored.csv", index=False)
    write_interchange(
        out,
        "study",
        measures=measures,
        tables=long_tables(out),
        scored=scored,
        participants=study.participants,
        version="test",
    )
    return out


def test_wide_values_equal_the_long_table(bundle):
    wide = pd.read_csv(bundle / "wide.csv")
    measures = pd.read_csv(bundle / "measures.csv")
    tests = measures[measures.kind == "test"]
    assert list(wide.participant) == sorted(tests.participant.unique())
    checked = 0
    for row in tests.itertuples(index=False):
        for measure in MEASURE_COLUMNS:
            column = wide_column(measure, row.condition, row.lane_width, row.section)
            cell = wide.loc[wide.participant == row.participant, column].item()
            expected = getattr(row, measure)
            assert cell == pytest.approx(expected, rel=1e-12, nan_ok=True), column
            checked += 1
    assert checked == len(tests) * len(MEASURE_COLUMNS)
    # one column per measure x condition x width x section, nothing else from the measures
    sections = tests.section.unique()
    assert {"median_tlc_TLC_3m", "median_tlc_MAN_5m", "median_tlc_REF_3m_straight"} <= set(
        wide.columns
    )
    assert not any(c.startswith("median_tlc_") and "training" in c for c in wide.columns)
    design = [
        c for c in wide.columns if c.split("_")[0] in {m.split("_")[0] for m in MEASURE_COLUMNS}
    ]
    assert len(design) >= len(MEASURE_COLUMNS) * 3 * 2 * len(sections)


def test_wide_questionnaire_scales_equal_the_scored_answers(bundle):
    wide = pd.read_csv(bundle / "wide.csv")
    scored = pd.read_csv(bundle / "questionnaires_scored.csv")
    for scale in ("raw_tlx", "usefulness", "level"):
        rows = scored[(scored.kind == "test") & (scored.scale == scale)]
        assert len(rows)
        for row in rows.itertuples(index=False):
            cell = wide.loc[
                wide.participant == row.participant,
                wide_column(scale, row.condition, row.lane_width),
            ].item()
            assert cell == pytest.approx(row.score)
    assert "usefulness_MAN_3m" not in wide.columns  # not asked after manual drives


def test_sav_round_trips_with_labels(bundle):
    wide_csv = pd.read_csv(bundle / "wide.csv")
    data, meta = pyreadstat.read_sav(str(bundle / "spss" / "wide.sav"))
    assert list(data.columns) == list(wide_csv.columns)
    numeric = [c for c in wide_csv.columns if c != "participant"]
    np.testing.assert_allclose(
        data[numeric].to_numpy(float), wide_csv[numeric].to_numpy(float), rtol=1e-12
    )
    assert list(data.participant) == list(wide_csv.participant)
    labels = meta.column_names_to_labels
    assert labels["median_tlc_TLC_3m"] == (
        "Median time to lane crossing (TLC, normal road (3 m)) [s]"
    )
    assert "wide road (5 m)" in labels["sd_lateral_position_MAN_5m"]
    nausea = meta.variable_value_labels["level_REF_3m"]
    assert nausea[1.0] == "No nausea, no problems" and nausea[6.0] == "Vomiting"
    assert meta.variable_value_labels["usefulness_TLC_5m"][2.0] == "very useful"
    assert meta.variable_measure["level_REF_3m"] == "ordinal"

    long, long_meta = pyreadstat.read_sav(
        str(bundle / "spss" / "measures_long.sav"), apply_value_formats=True
    )
    measures = pd.read_csv(bundle / "measures.csv")
    assert len(long) == len(measures)
    assert list(long.condition) == list(measures.condition)
    assert set(long.condition_code) == {
        "MAN: manual driving, no guidance",
        "REF: reference-based guidance (paper Eq. 20)",
        "TLC: TLC-based guidance (paper Eqs. 21-24)",
    }
    assert set(long.lane_width) == {"normal road (3 m)", "wide road (5 m)"}
    assert long_meta.column_names_to_labels["sd_lateral_position"] == "SD of lateral position [m]"
    np.testing.assert_allclose(long.median_tlc, measures.median_tlc, rtol=1e-12)


def test_codebook_describes_every_column(bundle):
    book = pd.read_csv(bundle / "codebook.csv", keep_default_na=False)
    assert list(book.columns) == [
        "table", "name", "label", "unit", "type", "allowed_values", "how_computed",
    ]  # fmt: skip
    for table in ("wide.csv", "measures.csv", "trials.csv", "participants.csv"):
        frame = pd.read_csv(bundle / table)
        assert list(book[book.table == table].name) == list(frame.columns), table
    row = book[(book.table == "measures.csv") & (book.name == "condition")].iloc[0]
    assert row.allowed_values == "MAN | REF | TLC" and row.type == "string"
    row = book[(book.table == "wide.csv") & (book.name == "median_tlc_MAN_3m")].iloc[0]
    assert row.unit == "s" and "mean over the participant's test drives" in row.how_computed
    row = book[(book.table == "wide.csv") & (book.name == "level_TLC_5m")].iloc[0]
    assert row.allowed_values == "1-6"


def test_data_package_validates_with_frictionless(bundle):
    from frictionless import Package, validate

    report = validate(bundle / "datapackage.json")
    assert report.valid, report.flatten(["rowNumber", "fieldName", "type", "note"])
    package = Package(bundle / "datapackage.json")
    names = {r.path for r in package.resources}
    assert {"wide.csv", "measures.csv", "trials.csv", "codebook.csv"} <= names
    wide = package.get_resource("wide")
    field = wide.schema.get_field("median_tlc_TLC_3m")
    assert field.type == "number" and field.title.startswith("Median time to lane crossing")
    # the data are checked against the schema too: a wrong condition is caught
    broken = bundle.parent / "broken"
    shutil.copytree(bundle, broken)
    measures = pd.read_csv(broken / "measures.csv")
    measures.loc[0, "condition"] = "XYZ"
    measures.to_csv(broken / "measures.csv", index=False)
    assert not validate(broken / "datapackage.json").valid


def test_psych_ds_description_and_layout(bundle):
    description = json.loads((bundle / "dataset_description.json").read_text())
    assert description["@type"] == "Dataset" and description["@context"] == "https://schema.org/"
    measured = {v["name"]: v for v in description["variableMeasured"]}
    assert measured["median_tlc"]["unitText"] == "s"
    assert "median_tlc_TLC_3m" in measured
    files = sorted(p.name for p in (bundle / "data").iterdir())
    assert files == ["study-study_table-measures_data.csv", "study-study_table-wide_data.csv"]
    assert (bundle / "data" / files[1]).read_text() == (bundle / "wide.csv").read_text()
