"""A protocol with a fourth condition — TLC with K_cbg doubled — at 100 km/h, in silico:
`steerlab simulate` drives each condition's law with its parameters at the protocol's
speed, and `steerlab analyze`, Table 1 and the figures have all four levels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from frames import law_inputs, law_sideslip

from backend.analysis import figures, measures, stats, tables
from backend.cli import main as cli_main
from controller.guidance import TlcGuidanceParams, guidance_torque
from controller.telemetry_io import read_telemetry
from protocols import load_protocol

PROTOCOL = Path(__file__).parents[1] / "protocols" / "four_laws.yaml"
LEVELS = ["MAN", "REF", "TLC", "TLC2"]
SPEED = 100 / 3.6


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("four")
    args = ["simulate", "--participants", "3", "--out", str(out), "--protocol", str(PROTOCOL),
            "--road", "test_short", "--seed", "11", "--jobs", "1", "--no-progress"]  # fmt: skip
    assert cli_main(args) == 0
    return out


def test_the_protocol_resolves_each_condition_to_its_drive():
    protocol = load_protocol(PROTOCOL)
    drive = protocol.drive("TLC2", "test", 3.0, seed=4)
    assert (drive.law, dict(drive.parameters), drive.speed) == ("tlc", {"gain": 0.6}, SPEED)
    assert drive.tlc_params == TlcGuidanceParams(gain=0.6)
    assert protocol.laws == {"MAN": "man", "REF": "ref", "TLC": "tlc", "TLC2": "tlc"}
    bad = PROTOCOL.read_text().replace("gain: 0.6", "K_cbg: 0.6")
    with pytest.raises(ValueError, match="no parameter 'K_cbg'"):
        from protocols import protocol_from_text

        protocol_from_text(bad)


def test_simulate_drives_each_law_with_its_parameters_at_the_protocol_speed(study):
    trials = pd.read_csv(study / "trials.csv")
    assert sorted(set(trials["condition"])) == LEVELS
    assert dict(zip(trials["condition"], trials["law"], strict=True))["TLC2"] == "tlc"
    for row in trials.itertuples():
        frame, meta = read_telemetry(study / "telemetry" / row.file)
        assert meta["condition"] == row.condition and meta["drive"]["law"] == row.law
        assert frame["speed"].max() == pytest.approx(SPEED, rel=1e-3)
        moving = frame[frame["speed"] > 1.0]
        state = law_inputs(moving, 3.0)
        gain = meta["drive"]["parameters"].get("gain", 0.3)
        expected = guidance_torque(
            row.law, *state, tlc_params=TlcGuidanceParams(gain=gain), sideslip=law_sideslip(moving)
        )
        np.testing.assert_allclose(moving["guidance_torque"], expected, rtol=1e-12, atol=1e-12)
        if row.condition == "TLC2":
            plain = guidance_torque("tlc", *state, sideslip=law_sideslip(moving))
            np.testing.assert_allclose(expected, 2.0 * plain, rtol=1e-12, atol=1e-15)
            assert np.abs(expected).max() > 0.05


def test_analyze_has_four_levels_in_every_table_and_figure(study, tmp_path):
    out = tmp_path / "analysis"
    assert cli_main(["analyze", "--measures", str(study / "measures.csv"), "--out", str(out)]) == 0
    anova = pd.read_csv(out / "anova.csv")
    torque = anova["measure"] == stats.TORQUE_MEASURE
    assert set(anova.loc[~torque, "conditions"]) == {"MAN,REF,TLC,TLC2"}
    assert set(anova.loc[torque, "conditions"]) == {"REF,TLC,TLC2"}
    pairwise = pd.read_csv(out / "pairwise.csv")
    assert "TLC2" in set(pairwise["group2"])
    table = pd.read_csv(out / "table1.csv", keep_default_na=False)
    assert list(table.columns) == list(tables.table1_columns(LEVELS))
    assert (table["TLC2"] != tables.DASH).all()
    assert (table.loc[table["measure"] == stats.TORQUE_MEASURE, "MAN"] == tables.DASH).all()

    measured = pd.read_csv(study / "measures.csv")
    assert stats.condition_levels(measured) == LEVELS
    assert stats.measure_conditions(stats.TORQUE_MEASURE, measured) == ["REF", "TLC", "TLC2"]
    test = pd.read_csv(study / "trials.csv")
    samples = measures.samples_table(test, telemetry_dir=study / "telemetry", window=(5.0, 30.0))
    density = figures.figure4_data(samples, tlc_cap=20.0)
    assert list(pd.unique(density["condition"])) == LEVELS
    bins = figures.figure5_data(samples, tlc_cap=20.0, min_samples=5)
    assert list(pd.unique(bins["condition"])) == ["REF", "TLC", "TLC2"]
    colours = {figures.condition_color(c, LEVELS) for c in LEVELS}
    assert len(colours) == 4


def test_a_trials_table_that_disagrees_with_its_files_is_refused(study):
    trials = pd.read_csv(study / "trials.csv")
    trials.loc[0, "lane_width"] = 5.0
    with pytest.raises(ValueError, match="lane width 5 m, its telemetry 3 m"):
        measures.measures_table(trials, telemetry_dir=study / "telemetry", use_cache=False)
    trials = pd.read_csv(study / "trials.csv")
    trials.loc[trials["condition"] == "TLC2", "law"] = "ref"
    with pytest.raises(ValueError, match="law 'ref', the file 'tlc'"):
        measures.measures_table(trials, telemetry_dir=study / "telemetry", use_cache=False)
