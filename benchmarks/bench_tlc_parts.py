"""How much of our drivers' median TLC is their wheel's fluctuation? A diagnostic of issue 12
(docs/science.md, "Median TLC and the wheel").

Simulates the Table-1 drives (3 m test drives, 10-150 s) of ``--participants`` per seed with
the simulator's own cohort and recomputes each drive's median TLC three ways, with the
measure's own `compute_tlc` (capped as `steerlab analyse` caps it): as measured (the front
axle's path curvature from the recorded yaw rate); with the yaw rate low-pass filtered at
1 Hz (2nd-order Butterworth, forward and backward); and with the yaw rate the road's own
bend asks, speed × road curvature (the path curvature of a car that follows the bend: TLC
from position and course alone). It prints per condition the mean and the
between-participant SD of each (as a multiple of the paper's), and the correlation across
participants of the measured median TLC with the SD of the wheel angle's part that the
road's steady steer i_s·(L + K_us·u²)·κ_road does not explain, and with SD steering-wheel
angle itself, and the slope of median TLC on that unexplained part across participants.

Usage: ``.venv/bin/python benchmarks/bench_tlc_parts.py [--seeds 31,32] [--participants 24]``
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="31,32")
    parser.add_argument("--participants", type=int, default=24)
    parser.add_argument("--dt", type=float, default=0.002)
    args = parser.parse_args()

    from scipy.signal import butter, filtfilt

    from backend.analysis.calibration import table1_plan
    from backend.analysis.measures import DEFAULT_TLC_CAP, DEFAULT_WINDOW, compute_tlc
    from backend.analysis.tables import PAPER_TABLE1
    from controller.driver import internal_model_gain
    from controller.simulation import ModelParams, simulate_batch
    from controller.vehicle import VehicleParams
    from protocols import load_protocol

    protocol = load_protocol("oudshoorn2018")
    width = ModelParams().vehicle.front_track
    vehicle = VehicleParams()
    print(f"seeds {args.seeds}, {args.participants} participants each; median TLC [s], "
          "mean (between-participant SD as a multiple of the paper's)")  # fmt: skip
    rows = {c: [] for c in ("MAN", "REF", "TLC")}
    for seed in (int(s) for s in args.seeds.split(",")):
        plan = table1_plan(args.participants, seed, protocol)
        frames = simulate_batch([it.spec for it in plan], dt=args.dt,
                                duration=DEFAULT_WINDOW[1] + 0.5)  # fmt: skip
        for item, frame in zip(plan, frames, strict=True):
            t = frame["t"].to_numpy()
            window = frame[(t >= DEFAULT_WINDOW[0]) & (t <= DEFAULT_WINDOW[1])]
            window = window.reset_index(drop=True)
            rate = 1.0 / float(np.median(np.diff(window["t"].to_numpy())))
            b, a = butter(2, 1.0 / (rate / 2.0))
            filtered = window.copy()
            filtered["yaw_rate"] = filtfilt(b, a, window["yaw_rate"].to_numpy())
            bend = window.copy()
            bend["yaw_rate"] = window["speed"] * window["road_curvature"]
            medians = [
                float(np.median(np.minimum(compute_tlc(w, width), DEFAULT_TLC_CAP)))
                for w in (window, filtered, bend)
            ]
            angle = np.degrees(window["steering_wheel_angle"].to_numpy())
            steady = np.degrees(
                internal_model_gain(vehicle, window["speed"].to_numpy())
                * window["road_curvature"].to_numpy()
            )
            row = (*medians, (angle - steady).std(), angle.std(), seed)
            rows[item.spec.condition].append(row)
    for condition, values in rows.items():
        data = np.array(values)
        paper_sd = PAPER_TABLE1["median_tlc"][condition][1]
        parts = []
        for k, label in enumerate(("as measured", "yaw 1 Hz", "road's bend")):
            sd = np.sqrt(np.mean([data[data[:, 5] == s, k].var(ddof=1)
                                  for s in np.unique(data[:, 5])]))  # fmt: skip
            parts.append(f"{label} {data[:, k].mean():.2f} (x{sd / paper_sd:.2f})")
        r_part = np.corrcoef(data[:, 0], data[:, 3])[0, 1]
        r_all = np.corrcoef(data[:, 0], data[:, 4])[0, 1]
        tlc_slope = np.polyfit(data[:, 3], data[:, 0], 1)[0]  # s per deg
        print(
            f"  {condition}: "
            + ", ".join(parts)
            + f"; SD wheel - steady steer {data[:, 3].mean():.2f} deg; r(median TLC, it) "
            f"{r_part:+.2f} (slope {tlc_slope:+.2f} s/deg), r(median TLC, SD wheel) {r_all:+.2f}"
        )


if __name__ == "__main__":
    main()
