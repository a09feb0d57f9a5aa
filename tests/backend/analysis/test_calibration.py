"""Table 1 against the paper (comparison.md's numbers) and the calibration's pieces."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import f_oneway, rankdata

from backend.analysis.calibration import (
    FIT_PARAMETERS,
    _from_unit,
    _to_unit,
    bar_figures,
    comparison_markdown,
    loss,
    start_values,
    table1_comparison,
)
from backend.analysis.tables import PAPER_TABLE1
from controller.driver import MODEL_VERSION, PRIOR_COHORT, draw_cohort, load_cohort


def _measures(n=24, shift=None, seed=0):
    """A measures table drawn around the paper's Table 1 (3 m road, test drives)."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        for condition in ("MAN", "REF", "TLC"):
            row = {"participant": f"P{k:02d}", "condition": condition, "lane_width": 3.0,
                   "kind": "test"}  # fmt: skip
            for measure, cells in PAPER_TABLE1.items():
                cell = cells.get(condition)
                if cell is None:
                    row[measure] = np.nan
                    continue
                mean, sd = cell
                row[measure] = mean * (shift or 1.0) + sd * rng.standard_normal()
            rows.append(row)
    return pd.DataFrame(rows)


def test_f_and_pattern_match_an_independent_rank_anova():
    measures = _measures()
    cells, rows = table1_comparison(measures)
    assert len(cells) == 14 and len(rows) == 5
    for row in rows.itertuples(index=False):
        levels = ["REF", "TLC"] if row.measure == "mean_abs_guidance_torque" else [
            "MAN", "REF", "TLC"]  # fmt: skip
        data = measures[measures["condition"].isin(levels)]
        ranks = rankdata(data[row.measure].to_numpy())
        groups = [ranks[(data["condition"] == c).to_numpy()] for c in levels]
        expected = f_oneway(*groups)
        f_value = row.F
        assert f_value == pytest.approx(expected.statistic, rel=1e-6)
        assert row.p == pytest.approx(expected.pvalue, rel=1e-6)


def test_cells_are_marked_off_by_the_bar():
    on_target = table1_comparison(_measures())[0]
    # cells drawn around the paper's means with its SDs: means within 10 % (24 people)
    assert on_target["mean_ok"].sum() >= 12
    off = table1_comparison(_measures(shift=1.3))[0]
    assert not off["mean_ok"].any()
    figures = bar_figures(*table1_comparison(_measures(shift=1.3)))
    assert figures["means_ok"] == 0 and figures["means_total"] == 14


def test_comparison_markdown_lists_every_cell_and_row():
    cells, rows = table1_comparison(_measures())
    text = comparison_markdown(cells, rows, title="test")
    assert text.startswith("# test")
    assert text.count("| MAN |") == 4 and text.count("| REF |") == 5
    for paper in PAPER_TABLE1.values():
        assert paper["anova"] in text
    assert "Means within 10%:" in text


def test_loss_is_zero_on_the_paper_and_grows_off_it():
    cells, rows = table1_comparison(_measures())
    exact = cells.assign(pool_mean=cells["paper_mean"], sd_ratio=1.0)
    right = rows.assign(pairs=[PAPER_TABLE1[m]["pairs"] for m in rows["measure"]])
    assert loss(exact, right) == pytest.approx(0.0)
    worse = exact.assign(pool_mean=exact["paper_mean"] * 1.1)
    assert loss(worse, right) == pytest.approx(12 * 1.0)  # the torque means are not fitted
    far = exact.assign(pool_mean=exact["paper_mean"] * 2.0, sd_ratio=1.5)
    assert loss(far, right) == pytest.approx(12 * 4.0 + 14 * 1.0)  # capped; SDs at ×1.5
    wrong = right.assign(pairs="–")
    assert loss(exact, wrong) == pytest.approx(0.5 * 7)  # 7 pairs the paper found


def test_fit_parameters_round_trip_the_unit_cube():
    keys = [key for key, _, _ in FIT_PARAMETERS]
    values = [(lo * hi) ** 0.5 for _, lo, hi in FIT_PARAMETERS]
    unit = _to_unit(values, keys)
    assert np.allclose(unit, 0.5)
    assert list(_from_unit(unit, keys).values()) == pytest.approx(values)
    some = keys[::3]
    assert list(_from_unit(_to_unit(values[::3], some), some)) == some
    with pytest.raises(ValueError, match="not fit parameters"):
        _to_unit([1.0], ["limb_damping.location"])


def test_a_warm_start_takes_the_shared_parameters_of_any_model_version(tmp_path):
    """A file fitted to another driver model is refused as a cohort but can start a fit:
    the values of its keys that are still cohort parameters, the rest at their priors."""
    from backend.analysis.calibration import warm_start

    path = tmp_path / "old.json"
    fit = {"curve_cut.location": 0.2, "retired_parameter.location": 1.0, "drive.remnant": 0.05,
           "drive.retired": 0.3, "practice.gain": 0.2}  # fmt: skip
    path.write_text(json.dumps({"model_version": "drivers-0", "fit": fit}))
    with pytest.raises(ValueError, match="calibrate"):
        load_cohort(path)
    cohort = warm_start(path)
    assert cohort.distributions["curve_cut"].location == 0.2
    assert cohort.distributions["compliance"] == PRIOR_COHORT.distributions["compliance"]
    assert cohort.drive_variation["remnant"] == 0.05 and "retired" not in cohort.drive_variation
    assert cohort.practice["gain"] == 0.2
    # a fit's start reads the drive-to-drive variation as it reads the distributions
    keys = ["curve_cut.location", "drive.remnant"]
    assert start_values(cohort, keys) == [0.2, 0.05]


def test_calibration_file_is_read_and_its_version_checked(tmp_path):
    fit = {"curve_cut.location": 0.4, "compliance.scale": 0.2, "drive.tolerance": 0.3}
    path = tmp_path / "drivers.json"
    path.write_text(json.dumps({"model_version": MODEL_VERSION, "fit": fit}))
    cohort = load_cohort(path)
    assert cohort.distributions["curve_cut"].location == 0.4
    assert cohort.distributions["compliance"].scale == 0.2
    assert cohort.drive_variation["tolerance"] == 0.3
    assert cohort.distributions["curve_cut"].low == PRIOR_COHORT.distributions["curve_cut"].low
    assert draw_cohort(4, 1, cohort) != draw_cohort(4, 1, PRIOR_COHORT)
    path.write_text(json.dumps({"model_version": "drivers-0", "fit": fit}))
    with pytest.raises(ValueError, match="calibrate"):
        load_cohort(path)
    with pytest.raises(ValueError, match="unknown cohort parameter"):
        PRIOR_COHORT.with_fit({"nonsense.location": 1.0})
    # fit_value reads back what with_fit wrote, for every kind of key
    for key, value in fit.items():
        assert cohort.fit_value(key) == value
    for key in ("nonsense.location", "curve_cut.low", "drive.nonsense", "practice"):
        with pytest.raises(ValueError, match="unknown cohort parameter"):
            PRIOR_COHORT.fit_value(key)


@pytest.mark.parametrize(
    "argv",
    [
        ["--seeds", "a,b"],
        ["--participants", "1"],
        ["--evaluations", "0"],
        ["--dt", "0.5"],
        ["--fit", "limb_damping.location"],
        ["--start", "no-such-file.json"],
        ["--fit", "correction_gain.location"],  # the default file is pulse-free (drivers-3)
    ],
)
def test_calibrate_refuses_bad_settings_before_simulating(argv, tmp_path):
    from backend.cli import main as cli_main

    out = tmp_path / "drivers.json"
    with pytest.raises(SystemExit, match="steerlab calibrate"):
        cli_main(["calibrate", "--out", str(out), *argv])
    assert not out.exists()


def test_a_pulse_free_cohort_is_fitted_and_written_pulse_free():
    """The default cohort (a drivers-3 file, no pulse parameters) is a valid start: its fit
    keys are those it has, and the record it gives is of its own model version."""
    from backend.analysis.calibration import calibrate, fit_keys
    from controller.driver import PULSE_FREE_VERSION
    from protocols import load_protocol

    cohort = load_cohort()
    assert cohort.model_version == PULSE_FREE_VERSION
    keys = fit_keys(cohort)
    assert "correction_gain.location" not in keys and "remnant.location" in keys
    assert set(keys) | {k for k, _, _ in FIT_PARAMETERS if k.startswith("correction_")} == {
        k for k, _, _ in FIT_PARAMETERS
    }
    assert len(start_values(cohort)) == len(keys)
    protocol = load_protocol("oudshoorn2018")
    settings = dict(seeds=[3], n_participants=2, dt=0.01, evaluations=1, log=lambda _: None)
    record = calibrate(protocol, parameters=["curve_cut.location"], **settings)
    assert record["model_version"] == PULSE_FREE_VERSION
    assert not any(key.startswith("correction_") for key in record["fit"])
    assert _cohort_of_record(record).model_version == PULSE_FREE_VERSION
    with pytest.raises(ValueError, match=r"no parameter correction_gain\.location"):
        calibrate(protocol, parameters=["correction_gain.location"], **settings)


def _cohort_of_record(record):
    import tempfile
    from pathlib import Path

    from backend.analysis.calibration import write_calibration

    with tempfile.TemporaryDirectory() as tmp:
        return load_cohort(write_calibration(record, Path(tmp) / "fit.json"))
