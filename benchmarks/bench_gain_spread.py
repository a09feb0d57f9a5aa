"""Do people who differ in how actively they steer spread SD steering-wheel angle like the
paper's people without spreading median TLC? A diagnostic of issue 12 (docs/science.md,
"How actively people steer").

Simulates the Table-1 drives (3 m test drives, 10-150 s) of ``--participants`` per seed with
the simulator's own cohort (``--fit KEY=VALUE,...`` overrides cohort parameters, keys of
``Cohort.with_fit``), and gives each participant (all its drives) a steering gain k_s (the
gain on the feedback part of its command, ``controller.driver.DriverParams.steering_gain``)
drawn log-uniformly in ``--gains LOW,HIGH``, then lets it adapt to its delay
again (``adapt_to_delay``: a driver whose loop would lose its phase margin looks further
ahead). With ``--remnant-power a`` its remnant is also multiplied by k_s^(−a) (attentive
drivers steer actively and see their course more precisely). With ``--guided-gain G`` every
driver's k_s is G times its own in guided (REF and TLC) drives: drivers who share the wheel
with a system leave it part of the work. It prints per cell the ratio of
the between-participant SD to the paper's, the mean's offset from the paper's, the figures of
the bar, and per cell the correlation across participants of log k_s with median TLC and
with SD steering-wheel angle.

Usage: ``.venv/bin/python benchmarks/bench_gain_spread.py [--seeds 31,32,33] [--gains 0.5,2]
[--remnant-power 0] [--fit remnant.scale=0.03]`` (``--gains 1,1``: the cohort as it is, the
floor to compare with, in the same run). Also prints, per quarter of the participants by
k_s, the mean median TLC, SD steering-wheel angle and SD lateral position of manual drives.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np
import pandas as pd


def gain_plan(n_participants, seed, protocol, cohort, gain_range, remnant_power, guided=1.0):
    """The Table-1 plan of one seed with each participant's steering gain drawn (above), and
    the participants' gains."""
    from backend.analysis.calibration import table1_plan
    from controller.driver import adapt_to_delay

    plan = table1_plan(n_participants, seed, protocol, cohort)
    codes = sorted({item.participant for item in plan})
    rng = np.random.default_rng([seed, 4243])
    low, high = (math.log(g) for g in gain_range)
    gains = dict(zip(codes, np.exp(rng.uniform(low, high, len(codes))), strict=True))
    changed = []
    for item in plan:
        k = float(gains[item.participant]) * (guided if item.spec.condition != "MAN" else 1.0)
        drawn = item.spec.driver
        remnant = drawn.remnant * k ** (-remnant_power)
        driver = adapt_to_delay(dataclasses.replace(drawn, steering_gain=k, remnant=remnant))
        spec = dataclasses.replace(item.spec, driver=driver)
        changed.append(dataclasses.replace(item, spec=spec))
    return changed, gains


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="31,32,33")
    parser.add_argument("--participants", type=int, default=24)
    parser.add_argument("--gains", default="0.5,2", help="LOW,HIGH of k_s (log-uniform)")
    parser.add_argument("--remnant-power", type=float, default=0.0)
    parser.add_argument("--guided-gain", type=float, default=1.0)
    parser.add_argument("--fit", default="", help="KEY=VALUE,... cohort overrides")
    parser.add_argument("--dt", type=float, default=0.002)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    gain_range = tuple(float(g) for g in args.gains.split(","))
    if len(gain_range) != 2 or not 0.0 < gain_range[0] <= gain_range[1]:
        parser.error("--gains must be LOW,HIGH with 0 < LOW <= HIGH")

    from bench_wheel_spread import CONDITIONS, MEASURES, measure_plan

    from backend.analysis.calibration import bar_figures, table1_comparison
    from backend.analysis.tables import PAPER_TABLE1
    from controller.driver import load_cohort
    from protocols import load_protocol

    cohort = load_cohort()
    if args.fit:
        cohort = cohort.with_fit({k: float(v) for k, v in
                                  (pair.split("=") for pair in args.fit.split(","))})  # fmt: skip
    protocol = load_protocol("oudshoorn2018")
    pools = []
    for seed in (int(s) for s in args.seeds.split(",")):
        plan, gains = gain_plan(args.participants, seed, protocol, cohort, gain_range,
                                args.remnant_power, args.guided_gain)  # fmt: skip
        pool = measure_plan(plan, args.dt, args.jobs)
        pool["log_gain"] = np.log(pool["participant"].map(gains).astype(float))
        cells, rows = table1_comparison(pool)
        f = bar_figures(cells, rows)
        print(f"seed {seed}: means {f['means_ok']}/14, SDs {f['sds_ok']}/14, rows "
              f"{f['patterns_ok']}/5; pairs: "
              + "; ".join(f"{r.measure} {r.pairs}" for r in rows.itertuples()))  # fmt: skip
        pool["participant"] = f"s{seed}-" + pool["participant"].astype(str)
        pools.append(pool)
    pool = pd.concat(pools, ignore_index=True)
    print(f"steering gain {gain_range[0]:g}-{gain_range[1]:g}, "
          f"remnant power {args.remnant_power:g}, guided × {args.guided_gain:g}, "
          f"fit {args.fit or '-'}, seeds {args.seeds}, "
          f"{len(pool)} drives; per cell MAN / REF / TLC, SDs pooled over seeds")  # fmt: skip
    for measure, label in MEASURES:
        ratio, off = [], []
        for c in CONDITIONS:
            cell = pool[pool["condition"] == c]
            seeds = cell.groupby(cell["participant"].str.split("-").str[0])
            sd = math.sqrt(seeds[measure].var(ddof=1).mean())  # within-seed SD, pooled
            ratio.append(sd / PAPER_TABLE1[measure][c][1])
            off.append(100 * (cell[measure].mean() / PAPER_TABLE1[measure][c][0] - 1))
        print(f"  {label:17s} SD x{' / '.join(f'{r:.2f}' for r in ratio)} of the paper's, "
              f"mean {' / '.join(f'{o:+.0f}' for o in off)} %")  # fmt: skip
    if gain_range[1] > gain_range[0]:
        for measure, label in MEASURES[:2]:
            cells = [pool[pool["condition"] == c] for c in CONDITIONS]
            r = [np.corrcoef(cell["log_gain"], cell[measure])[0, 1] for cell in cells]
            print(f"  r(log k_s, {label}) between people", " / ".join(f"{v:+.2f}" for v in r))
        manual = pool[pool["condition"] == "MAN"].copy()
        manual["quarter"] = pd.qcut(manual["log_gain"], 4, labels=False)
        for q, group in manual.groupby("quarter"):
            print(f"  MAN, quarter {q + 1} by k_s (k_s {np.exp(group['log_gain']).min():.2f}-"
                  f"{np.exp(group['log_gain']).max():.2f}): median TLC "
                  f"{group['median_tlc'].mean():.2f} s (SD {group['median_tlc'].std():.2f}), "
                  f"SD wheel {group['sd_steering_wheel_angle_deg'].mean():.1f} deg "
                  f"(SD {group['sd_steering_wheel_angle_deg'].std():.2f}), SD lat. pos. "
                  f"{group['sd_lateral_position'].mean():.3f} m")  # fmt: skip


if __name__ == "__main__":
    main()
