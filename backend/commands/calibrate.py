"""`steerlab calibrate`: fit the simulated cohort to the paper's Table 1.

Fits the cohort parameters of ``backend.analysis.calibration.FIT_PARAMETERS`` (medians and
spreads of the drivers' curve cut, yielding to the guidance cue, arm stiffness, motor noise,
remnant, preview and preferred offset, and how much remnant and motor noise vary from drive
to drive) so that the
3 m test drives of studies on the calibration seeds match Table 1 — cell means,
between-participant SDs and the significance pattern — and writes the versioned
calibration file the simulator reads by default (``data/calibration/drivers-v2.json``,
with the driver-model version, seeds, settings and the fit). Report on other seeds
(``benchmarks/bench_drivers.py``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", default="11,12", help="calibration seeds, comma-separated")
    parser.add_argument("--participants", type=int, default=12, help="participants per seed")
    parser.add_argument("--evaluations", type=int, default=40, help="most reduced studies run")
    parser.add_argument("--dt", type=float, default=0.002, help="integration step [s]")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument("--protocol", default="oudshoorn2018", help="protocol name or YAML path")
    parser.add_argument("--out", type=Path, default=None,
                        help="calibration file (default: the simulator's own)")  # fmt: skip
    parser.add_argument("--from-priors", action="store_true",
                        help="start from the literature priors, not the current file")  # fmt: skip
    parser.add_argument("--fit", default="",
                        help="search only these fit parameters (comma-separated keys of "
                             "FIT_PARAMETERS); the others keep their start values")  # fmt: skip
    parser.add_argument("--start", type=Path, default=None,
                        help="start from the fit in this calibration file (any model version: "
                             "the values of the parameters it shares)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from backend.analysis.calibration import (
        FIT_PARAMETERS,
        MissingParameterError,
        calibrate,
        warm_start,
        write_calibration,
    )
    from controller.driver import DEFAULT_CALIBRATION, PRIOR_COHORT
    from protocols import load_protocol

    try:
        seeds = [int(part) for part in args.seeds.split(",") if part.strip()]
    except ValueError:
        raise SystemExit(f"steerlab calibrate: bad --seeds {args.seeds!r}") from None
    if not seeds or args.participants < 2 or args.evaluations < 1 or args.jobs < 1:
        raise SystemExit("steerlab calibrate: needs seeds, >= 2 participants and >= 1 run")
    if not 0.0 < args.dt <= 0.01:
        raise SystemExit(f"steerlab calibrate: --dt must be in (0, 0.01] s, got {args.dt}")
    searched = [key.strip() for key in args.fit.split(",") if key.strip()]
    unknown = sorted(set(searched) - {key for key, _, _ in FIT_PARAMETERS})
    if unknown:
        raise SystemExit(f"steerlab calibrate: --fit names no fit parameter {', '.join(unknown)}")
    if args.start and not args.start.is_file():
        raise SystemExit(f"steerlab calibrate: no calibration file {args.start}")
    start = None
    if args.start:
        start = warm_start(args.start)
    elif args.from_priors:
        start = PRIOR_COHORT
    try:
        record = calibrate(
            load_protocol(args.protocol),
            seeds=seeds,
            n_participants=args.participants,
            dt=args.dt,
            evaluations=args.evaluations,
            jobs=args.jobs,
            start=start,
            checkpoint=args.out or DEFAULT_CALIBRATION,
            parameters=searched or None,
            log=lambda line: print(line, flush=True),
        )
    except MissingParameterError as error:  # checked before the first simulation
        raise SystemExit(f"steerlab calibrate: {error}") from None
    path = write_calibration(record, args.out or DEFAULT_CALIBRATION)
    figures = record["figures_on_calibration_seeds"]
    print(
        f"wrote {path}: loss {record['loss']:.4f}; on the calibration seeds means "
        f"{figures['means_ok']}/14, SDs {figures['sds_ok']}/14, patterns {figures['patterns_ok']}/5"
    )
    return 0
