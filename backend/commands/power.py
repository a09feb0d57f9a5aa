"""`steerlab power`: power and sample size of a protocol from its simulated cohort.

    steerlab power --protocol protocols/oudshoorn2018.yaml --participants 8:48:4 \\
        --cohorts 200 [--measure M ...] [--method paper|rm_anova|friedman|lmm ...] \\
        [--alpha 0.05] [--effect-factor 1.0] [--seed 2018] --out DIR

Simulates a pool of participants on the protocol (any protocol steerlab can run), then
draws ``--cohorts`` studies of each N from it and counts how often each test finds each
effect (`backend.analysis.power`). Writes into DIR the report (`power_report.md`), the
tables (`power.csv`, `sample_size.csv`, `effect_sizes.csv`, `pool_measures.csv`,
`pool_vs_paper.csv`), the settings (`power_settings.json`) and the power curves
(`figures/power_curves.{svg,pdf,png}`). ``--pool FILE`` reuses a `pool_measures.csv` of an
earlier run with the same protocol. ``--progress-file`` writes the progress as JSON (for
the console's background job). The same arguments give the same numbers, whatever
``--jobs`` is.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import ClassVar

from backend.analysis.measures import MEASURE_COLUMNS, PAPER_MEASURES


def driver_model() -> str:
    """Where the pool's drivers come from, as the report states it: the driver model's
    version and the calibration file its cohort was fitted in (with the file's SHA-256),
    or that there is none and the literature priors were used."""
    import hashlib
    from pathlib import Path

    from controller.driver import load_cohort

    cohort = load_cohort()
    if cohort.source == "priors":
        return f"model `{cohort.model_version}`, literature priors: no calibration file"
    path = Path(cohort.source)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    try:
        shown = path.resolve().relative_to(Path(__file__).resolve().parents[2]).as_posix()
    except ValueError:
        shown = str(path)
    return f"model `{cohort.model_version}`, calibration file `{shown}` (sha256 {digest}…)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--protocol", default="oudshoorn2018", help="protocol name or YAML path")
    parser.add_argument(
        "--participants", default="8:48:4", help="study sizes: START:STOP:STEP or N,N,..."
    )
    parser.add_argument("--cohorts", type=int, default=200, help="simulated studies per N")
    parser.add_argument(
        "--measure",
        action="append",
        choices=MEASURE_COLUMNS,
        help="measure (repeatable; default: the paper's five)",
    )
    parser.add_argument(
        "--method",
        action="append",
        choices=("paper", "rm_anova", "friedman", "lmm"),
        help="test (repeatable; default: paper and rm_anova)",
    )
    parser.add_argument("--alpha", type=float, default=0.05, help="significance level")
    parser.add_argument(
        "--effect-factor",
        type=float,
        default=1.0,
        help="what-if: multiply every guided condition's gain (0 = no guidance)",
    )
    parser.add_argument("--seed", type=int, default=2018, help="seed of pool and draws")
    parser.add_argument(
        "--per-sequence", type=int, default=None, help="pool participants per sequence"
    )
    parser.add_argument(
        "--lane-width", type=float, action="append", metavar="M", help="road width (repeatable)"
    )
    parser.add_argument(
        "--window", type=float, nargs=2, default=(10.0, 150.0), metavar=("START", "END"),
        help="analysis window [s]",
    )  # fmt: skip
    parser.add_argument("--tlc-cap", type=float, default=20.0, help="cap of infinite TLC [s]")
    parser.add_argument("--pool", type=Path, default=None, help="reuse this pool_measures.csv")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default 2)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--progress-file", type=Path, default=None, help=argparse.SUPPRESS)


class Progress:
    """Progress over two stages (pool 0-80 %, cohorts 80-100 %): a bar and/or a JSON file."""

    STAGES: ClassVar[dict[str, tuple[float, float]]] = {"pool": (0.0, 0.8), "cohorts": (0.8, 1.0)}

    def __init__(self, bar: bool, path: Path | None) -> None:
        self.path = path
        self.bar = None
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=1000, desc="steerlab power", unit="‰", leave=True)
        self.write("pool", 0.0)

    def stage(self, name: str):
        start, end = self.STAGES[name]
        return lambda fraction: self.write(name, start + (end - start) * fraction)

    def write(self, stage: str, fraction: float, **extra) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(stage)
            self.bar.update(round(1000 * fraction) - self.bar.n)
        if self.path is not None:
            text = json.dumps({"stage": stage, "fraction": round(fraction, 4), **extra})
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.path)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main(
    protocol_name: str,
    out_dir: Path,
    settings,
    *,
    pool_csv: Path | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
):
    """Run the power analysis and write its report; returns the `PowerResult`."""
    import pandas as pd

    from backend.analysis import power
    from backend.core.environment import environment
    from protocols import load_protocol

    protocol = load_protocol(protocol_name)
    jobs = jobs if jobs is not None else min(2, os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    stage = progress.stage if progress else (lambda _name: None)
    if pool_csv is not None:
        if not pool_csv.is_file():
            raise ValueError(f"pool file {str(pool_csv)!r} does not exist")
        pool = pd.read_csv(pool_csv)
        needed = {"participant", "sequence", "condition", "lane_width", *settings.measures}
        missing = needed - set(pool.columns)
        if missing:
            raise ValueError(f"pool file lacks column(s) {sorted(missing)}")
    else:
        pool = power.simulate_pool(protocol, settings, jobs=jobs, progress=stage("pool"))
    result = power.power_analysis(pool, protocol, settings, progress=stage("cohorts"))
    result.context = {
        "protocol": protocol.name,
        "pool_participants": int(pool["participant"].nunique()),
        "pool_file": str(pool_csv) if pool_csv else None,
        "driver_model": driver_model(),
        "environment": environment(),
    }
    power.write_report(result, protocol, out_dir)
    if progress:
        progress.write("done", 1.0)
    return result


def run(args: argparse.Namespace) -> int:
    from backend.analysis.power import PowerSettings, parse_range

    try:
        settings = PowerSettings(
            participants=parse_range(args.participants),
            cohorts=args.cohorts,
            measures=tuple(args.measure or PAPER_MEASURES),
            methods=tuple(args.method or ("paper", "rm_anova")),
            alpha=args.alpha,
            seed=args.seed,
            per_sequence=args.per_sequence,
            effect_factor=args.effect_factor,
            window=tuple(args.window),
            tlc_cap=args.tlc_cap,
            lane_widths=tuple(args.lane_width) if args.lane_width else None,
        )
        progress = Progress(bar=not args.no_progress, path=args.progress_file)
        try:
            result = main(
                args.protocol,
                args.out,
                settings,
                pool_csv=args.pool,
                jobs=args.jobs,
                progress=progress,
            )
        finally:
            progress.close()
    except ValueError as error:
        if args.progress_file is not None:
            args.progress_file.write_text(
                json.dumps({"stage": "failed", "fraction": 0.0, "error": str(error)})
            )
        print(f"steerlab power: {error}")
        return 2
    table = result.sample_size
    print("smallest N for 80 % power ('nan': not within the grid):")
    for method, part in table.groupby("method", sort=False):
        print(f"  {method}:")
        for row in part.itertuples(index=False):
            print(
                f"    {row.measure:<28} {row.lane_width:g} m  {row.comparison:<10} "
                f"N80 = {row.n_80:g}  N90 = {row.n_90:g}"
            )
    print(f"wrote the report to {args.out / 'power_report.md'}")
    return 0
