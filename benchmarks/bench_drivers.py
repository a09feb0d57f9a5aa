"""Does the simulated cohort behave like the paper's 24 people? Issue 12's bar, per seed.

For each seed (default: three seeds the calibration never used), simulates a 24-participant
study's Table-1 drives (the 3 m test drives, 10-150 s, at 1 kHz, through the same planner,
simulation and measures as `steerlab simulate`) with the cohort of the calibration file,
and prints the three figures: cell means within 10 % of Table 1 (of 14), between-participant
SDs within ×1.5 (of 14), significance rows with the paper's pattern (of 5), then the
comparison table of the last seed. With ``--misses``, also each seed's cells and rows that
miss (mean off in %, SD as a multiple of the paper's, pairs found). With ``--full``, also
runs the whole study (`steerlab simulate --participants 24`, every drive) once and prints its
wall time.

Usage: ``.venv/bin/python benchmarks/bench_drivers.py [--seeds 101,202,303] [--misses]
[--full] [--calibration FILE]`` (``--calibration``: check a candidate cohort file, not the
simulator's own; a file fitted to another driver-model version is refused; the
whole study of ``--full`` always uses the simulator's own).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="101,202,303")
    parser.add_argument("--participants", type=int, default=24)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--dt", type=float, default=0.001)
    parser.add_argument("--full", action="store_true", help="also time the whole study")
    parser.add_argument("--misses", action="store_true", help="list each seed's misses")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="cohort file to check (default: the simulator's own)")  # fmt: skip
    args = parser.parse_args()

    from backend.analysis.calibration import (
        bar_figures,
        comparison_markdown,
        simulate_table1_pool,
        table1_comparison,
    )
    from controller.driver import load_cohort
    from protocols import load_protocol

    cohort = load_cohort(args.calibration) if args.calibration else load_cohort()
    protocol = load_protocol("oudshoorn2018")
    calibration_seeds = []
    if Path(cohort.source).is_file():
        calibration_seeds = json.loads(Path(cohort.source).read_text())["settings"]["seeds"]
    print(f"cohort: {cohort.source} (calibration seeds {calibration_seeds or 'none'})")
    markdown = ""
    for seed in (int(s) for s in args.seeds.split(",")):
        if seed in calibration_seeds:
            print(f"seed {seed}: a calibration seed, skipped")
            continue
        started = time.perf_counter()
        pool = simulate_table1_pool(args.participants, seed, protocol, cohort, dt=args.dt,
                                    jobs=args.jobs)  # fmt: skip
        wall = time.perf_counter() - started
        cells, rows = table1_comparison(pool)
        f = bar_figures(cells, rows)
        print(
            f"seed {seed}: means within 10 % {f['means_ok']}/{f['means_total']}, "
            f"SDs within x1.5 {f['sds_ok']}/{f['sds_total']}, "
            f"significance rows {f['patterns_ok']}/{f['patterns_total']} "
            f"({wall:.0f} s for {len(pool)} drives)"
        )
        if args.misses:
            print("  " + misses(cells, rows))
        markdown = comparison_markdown(cells, rows, title=f"seed {seed}")
    print()
    print(markdown)
    if args.full:
        from backend.commands.simulate import main as simulate

        with tempfile.TemporaryDirectory() as tmp:
            started = time.perf_counter()
            simulate(args.participants, Path(tmp), seed=int(args.seeds.split(",")[0]),
                     jobs=args.jobs, progress=False)  # fmt: skip
            print(f"whole study, {args.participants} participants: "
                  f"{time.perf_counter() - started:.0f} s wall ({args.jobs} jobs)")  # fmt: skip


def misses(cells, rows) -> str:
    """One line: the cells whose mean or SD misses the bar, and the rows whose pattern does."""
    short = {"mean_abs_lateral_position": "|y|", "sd_lateral_position": "SD y",
             "median_tlc": "TLC", "sd_steering_wheel_angle_deg": "SD wheel",
             "mean_abs_guidance_torque": "torque"}  # fmt: skip
    parts = []
    for cell in cells.itertuples(index=False):
        name = f"{short.get(cell.measure, cell.measure)} {cell.condition}"
        if not cell.mean_ok:
            parts.append(f"{name} mean {cell.mean_off_percent:+.0f} %")
        if not cell.sd_ok:
            parts.append(f"{name} SD x{cell.sd_ratio:.2f}")
    for row in rows.itertuples(index=False):
        if not row.pattern_ok:
            parts.append(f"row {short.get(row.measure, row.measure)}: {row.pairs}")
    return "misses: " + ("; ".join(parts) or "none")


if __name__ == "__main__":
    main()
