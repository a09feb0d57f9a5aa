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

``--identical`` makes every participant the cohort's median driver in every drive (every
between-participant spread, the drive-to-drive variation and the practice effect off: the
drives differ only in their noise realisations) and prints, per analysis window of
``--windows`` (START-END [s], of the same drives), the between-participant SD of median TLC
(as measured and with the yaw rate at 1 Hz), SD steering-wheel angle, SD and mean |lateral
position|, each as a multiple of the paper's: the floor the measures' own sampling noise sets.

Usage: ``.venv/bin/python benchmarks/bench_tlc_parts.py [--seeds 31,32] [--participants 24]
[--identical --windows 10-150,10-290]``
"""

from __future__ import annotations

import argparse

import numpy as np


def yaw_at_1hz(window):
    """A copy of a drive's window with its yaw rate low-pass filtered at 1 Hz (2nd-order
    Butterworth, forward and backward)."""
    from scipy.signal import butter, filtfilt

    rate = 1.0 / float(np.median(np.diff(window["t"].to_numpy())))
    b, a = butter(2, 1.0 / (rate / 2.0))
    filtered = window.copy()
    filtered["yaw_rate"] = filtfilt(b, a, window["yaw_rate"].to_numpy())
    return filtered


def median_tlc(window, width: float, span: tuple[float, float]) -> float:
    """Median TLC of a window, capped, as `steerlab analyse` measures it (trial_measures)."""
    from backend.analysis.measures import trial_measures

    return trial_measures(window, window=span, vehicle_width=width)["median_tlc"]


def pooled_sd(values, seeds) -> float:
    """Between-participant SD within each seed, pooled over the seeds (variances averaged)."""
    return float(np.sqrt(np.mean([values[seeds == s].var(ddof=1) for s in np.unique(seeds)])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="31,32")
    parser.add_argument("--participants", type=int, default=24)
    parser.add_argument("--dt", type=float, default=0.002)
    parser.add_argument("--identical", action="store_true", help="every driver the median one")
    parser.add_argument("--windows", default="10-150", help="START-END,... [s]; --identical")
    args = parser.parse_args()
    if args.identical:
        windows = [tuple(float(t) for t in w.split("-")) for w in args.windows.split(",")]
        if any(len(w) != 2 or not 0.0 <= w[0] < w[1] for w in windows):
            parser.error("--windows must be START-END,... with 0 <= START < END")
        identical_floor(args.seeds, args.participants, args.dt, windows)
        return

    from backend.analysis.calibration import table1_plan
    from backend.analysis.measures import DEFAULT_WINDOW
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
            filtered = yaw_at_1hz(window)
            bend = window.copy()
            bend["yaw_rate"] = window["speed"] * window["road_curvature"]
            medians = [median_tlc(w, width, DEFAULT_WINDOW) for w in (window, filtered, bend)]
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
            sd = pooled_sd(data[:, k], data[:, 5])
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


def identical_cohort():
    """The simulator's cohort with every participant its median driver in every drive."""
    from controller.driver import load_cohort

    cohort = load_cohort()
    fit = {f"{name}.scale": 0.0 for name in cohort.distributions}
    fit.update({f"drive.{name}": 0.0 for name in cohort.drive_variation})
    return cohort.with_fit({**fit, "practice.gain": 0.0})


def identical_floor(seeds: str, participants: int, dt: float, windows: list) -> None:
    """Between-participant SDs of identical drivers per window (``--identical``, above)."""
    from backend.analysis.calibration import table1_plan
    from backend.analysis.measures import trial_measures
    from backend.analysis.tables import PAPER_TABLE1
    from controller.simulation import ModelParams, simulate_batch
    from protocols import load_protocol

    protocol = load_protocol("oudshoorn2018")
    width = ModelParams().vehicle.front_track
    cohort = identical_cohort()
    measures = ("median_tlc", "median_tlc_1hz", "sd_steering_wheel_angle_deg",
                "sd_lateral_position", "mean_abs_lateral_position")  # fmt: skip
    rows = []  # (seed, condition, window index, *measures)
    for seed in (int(s) for s in seeds.split(",")):
        plan = table1_plan(participants, seed, protocol, cohort)
        end = max(w[1] for w in windows) + 0.5
        frames = simulate_batch([it.spec for it in plan], dt=dt, duration=end)
        for item, frame in zip(plan, frames, strict=True):
            t = frame["t"].to_numpy()
            for k, (start, stop) in enumerate(windows):
                window = frame[(t >= start) & (t <= stop)].reset_index(drop=True)
                values = trial_measures(window, window=(start, stop), vehicle_width=width)
                values["median_tlc_1hz"] = median_tlc(yaw_at_1hz(window), width, (start, stop))
                rows.append((seed, item.spec.condition, k, *(values[m] for m in measures)))
    data = np.array([(r[0], ("MAN", "REF", "TLC").index(r[1]), *r[2:]) for r in rows])
    print(f"identical drivers (the cohort's median driver, no drive-to-drive variation, no "
          f"practice), seeds {seeds}, {participants} participants each, dt {dt * 1e3:g} ms; "
          "between-participant SD (within seed, pooled) as a multiple of the paper's, "
          "MAN / REF / TLC, and the mean")  # fmt: skip
    for k, (start, stop) in enumerate(windows):
        print(f"  window {start:g}-{stop:g} s:")
        for j, name in enumerate(measures):
            paper = PAPER_TABLE1[name.removesuffix("_1hz")]
            parts = []
            for c, condition in enumerate(("MAN", "REF", "TLC")):
                cell = data[(data[:, 1] == c) & (data[:, 2] == k)]
                sd = pooled_sd(cell[:, 3 + j], cell[:, 0])
                parts.append(f"x{sd / paper[condition][1]:.2f} (SD {sd:.3f}, mean "
                             f"{cell[:, 3 + j].mean():.3f})")  # fmt: skip
            print(f"    {name:28s} " + " / ".join(parts))


if __name__ == "__main__":
    main()
