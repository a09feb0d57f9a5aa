"""`steerlab power` on the real simulation: the same seed gives the same report whatever the
number of processes, the effect factor reaches the simulated guidance, the report says
what it rests on."""

from __future__ import annotations

import pandas as pd
import pytest

from backend.analysis.power import PowerSettings
from backend.commands.power import main as power
from controller.driver import load_cohort

pytestmark = pytest.mark.slow
TINY = {"participants": (6, 12), "cohorts": 30, "per_sequence": 1, "window": (10.0, 20.0),
        "measures": ("median_tlc", "mean_abs_guidance_torque")}  # fmt: skip


def test_same_seed_same_numbers_for_any_number_of_processes(tmp_path) -> None:
    settings = PowerSettings(**TINY)
    one = power("oudshoorn2018", tmp_path / "one", settings, jobs=1)
    two = power("oudshoorn2018", tmp_path / "two", settings, jobs=2)
    pd.testing.assert_frame_equal(one.pool, two.pool)
    pd.testing.assert_frame_equal(one.power, two.power)
    for name in ("power.csv", "sample_size.csv", "effect_sizes.csv", "pool_measures.csv"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    report = (tmp_path / "one" / "power_report.md").read_text()
    assert "only as good as the simulated cohort" in report
    assert "Seed 2018" in report and "cell means within 10 %" in report
    # the cohort's model version and its calibration file, or that there is none
    assert f"model `{load_cohort().model_version}`" in report
    for ext in ("svg", "pdf", "png"):
        assert (tmp_path / "one" / "figures" / f"power_curves.{ext}").stat().st_size > 1000
    torque = one.pool.groupby("condition")["mean_abs_guidance_torque"].mean()
    assert torque["MAN"] == 0.0 and torque["REF"] > 0.05 and torque["TLC"] > 0.0


def test_effect_factor_zero_turns_the_guidance_off(tmp_path) -> None:
    settings = PowerSettings(**TINY, effect_factor=0.0)
    result = power("oudshoorn2018", tmp_path / "off", settings, jobs=1)
    assert (result.pool["mean_abs_guidance_torque"] == 0.0).all()
    assert "effect factor 0" in (tmp_path / "off" / "power_report.md").read_text()


OTHER_PROTOCOL = """
name: two_tlc_gains
title: "TLC guidance at two gains, one 3.5 m road"
conditions:
  - {name: MAN, law: man}
  - {name: TLC, law: tlc}
  - {name: TLC_STRONG, law: tlc, parameters: {gain: 0.6}}
lane_widths: {normal: 3.5}
block:
  trials:
    - {kind: test, lane_width: normal}
counterbalancing:
  condition_order: latin
  width_orders: [[normal]]
trial: {road: oudshoorn2018}
"""


def test_another_protocol_through_the_command_line(tmp_path, capsys) -> None:
    """Not the paper's design: three conditions (one a law with other parameters), one
    3.5 m road, one drive per block; the command line takes the YAML file, the report and
    tables follow its conditions and road, and the extra measures can be asked for."""
    from backend.cli import main as cli_main

    protocol = tmp_path / "two_tlc_gains.yaml"
    protocol.write_text(OTHER_PROTOCOL)
    out = tmp_path / "out"
    code = cli_main(
        ["power", "--protocol", str(protocol), "--participants", "3,6", "--cohorts", "20",
         "--per-sequence", "2", "--window", "10", "20", "--measure", "mean_abs_guidance_torque",
         "--measure", "steering_reversal_rate", "--method", "friedman", "--out", str(out),
         "--no-progress", "--jobs", "1"]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().out
    table = pd.read_csv(out / "power.csv")
    assert set(table["lane_width"]) == {3.5} and set(table["method"]) == {"friedman"}
    assert set(table["measure"]) == {"mean_abs_guidance_torque", "steering_reversal_rate"}
    comparisons = set(table.loc[table.measure == "steering_reversal_rate", "comparison"])
    assert comparisons == {"omnibus", "MAN–TLC", "MAN–TLC_STRONG", "TLC–TLC_STRONG"}
    torque = set(table.loc[table.measure == "mean_abs_guidance_torque", "comparison"])
    assert torque == {"omnibus", "TLC–TLC_STRONG"}  # no torque in MAN
    pool = pd.read_csv(out / "pool_measures.csv")
    assert len(pool) == 3 * 2 * 3  # 3 sequences x 2 people x 3 drives
    strength = pool.groupby("condition")["mean_abs_guidance_torque"].mean()
    assert strength["TLC_STRONG"] > strength["TLC"] > 0.0
    report = (out / "power_report.md").read_text()
    assert "TLC_STRONG (tlc, {'gain': 0.6})" in report and "3.5 m" in report
    assert "no 3 m road" in report and "6 participants (2 per sequence)" in report

    # Its pool again (--pool, no simulation): the same numbers; a pool without the measure
    # asked for is refused with the reason.
    again = tmp_path / "again"
    argv = ["power", "--protocol", str(protocol), "--participants", "3,6", "--cohorts", "20",
            "--measure", "mean_abs_guidance_torque", "--measure", "steering_reversal_rate",
            "--method", "friedman", "--no-progress",
            "--pool", str(out / "pool_measures.csv")]  # fmt: skip
    assert cli_main([*argv, "--out", str(again)]) == 0
    for name in ("power.csv", "sample_size.csv", "effect_sizes.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes()
    assert "(2 per sequence)" in (again / "power_report.md").read_text()  # the pool's own
    pool.drop(columns="steering_reversal_rate").to_csv(tmp_path / "old_pool.csv", index=False)
    capsys.readouterr()
    assert cli_main([*argv[:-1], str(tmp_path / "old_pool.csv"), "--out", str(again)]) == 2
    assert "steering_reversal_rate" in capsys.readouterr().out
