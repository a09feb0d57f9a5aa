"""Can fast wheel activity that differs between people spread SD steering-wheel angle like the
paper's, without spreading median TLC? A diagnostic of issue 12 (docs/science.md, "Fast
wheel activity between participants").

Simulates the Table-1 drives (3 m test drives, 10-150 s) of ``--participants`` per seed with
the simulator's own cohort, and multiplies each participant's motor noise (all its drives)
by a factor drawn log-uniformly in [1, ``--max-factor``], with the motor-noise time constant
set to ``--noise-time`` for everyone (0: the cohort's own). It prints per cell the ratio of
the between-participant SD to the paper's and the mean's offset from the paper's, for SD
steering-wheel angle, median TLC, mean |lateral position| and SD lateral position, and the
correlation, across participants, of SD steering-wheel angle squared with median TLC. With
``--yaw-filter``, also the manual drives' median TLC recomputed with the yaw rate low-pass
filtered at 1 Hz (2nd-order Butterworth, forward and backward): how much of TLC's answer
comes through the path-curvature term.

Usage: ``.venv/bin/python benchmarks/bench_wheel_spread.py [--seeds 31,32] [--noise-time
0.01] [--max-factor 16] [--yaw-filter]`` (``--max-factor 1 --noise-time 0``: the cohort as
it is, the floor to compare with, in the same run).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np
import pandas as pd

MEASURES = (
    ("sd_steering_wheel_angle_deg", "SD wheel angle"),
    ("median_tlc", "median TLC"),
    ("mean_abs_lateral_position", "mean |lat. pos.|"),
    ("sd_lateral_position", "SD lat. pos."),
)
CONDITIONS = ("MAN", "REF", "TLC")


def noisy_plan(n_participants: int, seed: int, protocol, noise_time: float, max_factor: float):
    """The Table-1 plan of one seed with each participant's motor noise scaled (see above)."""
    from backend.analysis.calibration import table1_plan

    plan = table1_plan(n_participants, seed, protocol)
    codes = sorted({item.participant for item in plan})
    rng = np.random.default_rng([seed, 4242])
    factors = np.exp(rng.uniform(0.0, math.log(max_factor), len(codes)))
    factor = dict(zip(codes, factors, strict=True))
    scaled = []
    for item in plan:
        driver = item.spec.driver
        driver = dataclasses.replace(
            driver,
            motor_noise=driver.motor_noise * factor[item.participant],
            motor_noise_time=noise_time if noise_time > 0 else driver.motor_noise_time,
        )
        scaled.append(dataclasses.replace(item, spec=dataclasses.replace(item.spec, driver=driver)))
    return scaled


def measure_plan(plan, dt: float, jobs: int) -> pd.DataFrame:
    """The plan's drives' measures, as `steerlab calibrate` computes them."""
    import multiprocessing

    from backend.analysis.measures import DEFAULT_TLC_CAP, DEFAULT_WINDOW
    from backend.analysis.power import _pool_worker, pool_rows

    rows = pool_rows(plan)
    chunk = math.ceil(len(plan) / max(1, jobs))
    window, cap = DEFAULT_WINDOW, DEFAULT_TLC_CAP
    tasks = [
        ([it.spec for it in plan[i : i + chunk]], rows[i : i + chunk], window, cap, dt)
        for i in range(0, len(plan), chunk)
    ]
    if len(tasks) == 1:
        parts = [_pool_worker(tasks[0])]
    else:
        with multiprocessing.get_context("fork").Pool(len(tasks)) as workers:
            parts = workers.map(_pool_worker, tasks)
    return pd.DataFrame([row for part in parts for row in part])


def yaw_filtered_tlc(plan, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Median TLC of the plan's manual drives, raw and with the yaw rate filtered at 1 Hz."""
    from bench_tlc_parts import median_tlc, yaw_at_1hz

    from backend.analysis.measures import DEFAULT_WINDOW
    from controller.simulation import ModelParams, simulate_batch

    width = ModelParams().vehicle.front_track
    specs = [item.spec for item in plan if item.spec.condition == "MAN"]
    frames = simulate_batch(specs, dt=dt, duration=DEFAULT_WINDOW[1] + 0.5)
    raw, filtered = [], []
    for frame in frames:
        t = frame["t"].to_numpy()
        window = frame[(t >= DEFAULT_WINDOW[0]) & (t <= DEFAULT_WINDOW[1])].reset_index(drop=True)
        raw.append(median_tlc(window, width, DEFAULT_WINDOW))
        filtered.append(median_tlc(yaw_at_1hz(window), width, DEFAULT_WINDOW))
    return np.array(raw), np.array(filtered)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="31,32")
    parser.add_argument("--participants", type=int, default=24)
    parser.add_argument("--noise-time", type=float, default=0.01, help="[s]; 0: the cohort's")
    parser.add_argument("--max-factor", type=float, default=16.0)
    parser.add_argument("--dt", type=float, default=0.002)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--yaw-filter", action="store_true")
    args = parser.parse_args()
    if args.max_factor < 1.0:
        parser.error("--max-factor must be at least 1")

    from backend.analysis.tables import PAPER_TABLE1
    from protocols import load_protocol

    protocol = load_protocol("oudshoorn2018")
    pools, plans = [], []
    for seed in (int(s) for s in args.seeds.split(",")):
        plan = noisy_plan(args.participants, seed, protocol, args.noise_time, args.max_factor)
        pool = measure_plan(plan, args.dt, args.jobs)
        pool["participant"] = f"s{seed}-" + pool["participant"].astype(str)
        pools.append(pool)
        plans.append(plan)
    pool = pd.concat(pools, ignore_index=True)
    print(f"noise time {args.noise_time} s, factor 1-{args.max_factor:g}, seeds {args.seeds}, "
          f"{len(pool)} drives; per cell MAN / REF / TLC")  # fmt: skip
    for measure, label in MEASURES:
        cells = pool.groupby("condition")[measure]
        ratio = [cells.std()[c] / PAPER_TABLE1[measure][c][1] for c in CONDITIONS]
        off = [100 * (cells.mean()[c] / PAPER_TABLE1[measure][c][0] - 1) for c in CONDITIONS]
        print(f"  {label:17s} SD x{' / '.join(f'{r:.2f}' for r in ratio)} of the paper's, "
              f"mean {' / '.join(f'{o:+.0f}' for o in off)} %")  # fmt: skip
    r = []
    for c in CONDITIONS:
        cell = pool[pool["condition"] == c]
        r.append(np.corrcoef(cell["sd_steering_wheel_angle_deg"] ** 2, cell["median_tlc"])[0, 1])
    print("  r(SD wheel angle², median TLC) between people", " / ".join(f"{v:+.2f}" for v in r))
    if args.yaw_filter:
        pairs = [yaw_filtered_tlc(plan, args.dt) for plan in plans]
        raw = np.concatenate([pair[0] for pair in pairs])
        filtered = np.concatenate([pair[1] for pair in pairs])
        print(f"  MAN median TLC: raw {raw.mean():.3f} s (SD {raw.std(ddof=1):.3f}), yaw rate "
              f"filtered at 1 Hz {filtered.mean():.3f} s "
              f"(SD {filtered.std(ddof=1):.3f})")  # fmt: skip


if __name__ == "__main__":
    main()
