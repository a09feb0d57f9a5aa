"""`steerlab analyze --measures CSV --out DIR`: the statistics, Table 1 and plots of a study.

Reads a measures table (`measures.csv` of `steerlab simulate` or of an export bundle) and
writes the statistics, Table 1, the plots and the settings into DIR with the statistics
pipeline, `backend.analysis.pipeline.analyze_folder` (its docstring lists the files).
When the folder of the measures table records the environment it was made in
(`environment.json` of an export bundle or `simulation.json` of `steerlab simulate`) and
that differs from the running one, says so first, before any number.
Prints a summary (the paper's test and the repeated-measures ANOVA on ranks per measure,
road width and section) and Table 1; every method's numbers are in the CSV files.
"""

from __future__ import annotations

import argparse
from pathlib import Path

METHOD_CHOICES = ("paper_rank_anova", "rm_anova_ranks", "friedman", "lmm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--measures", type=Path, help="measures table (CSV)")
    parser.add_argument("--out", type=Path, help="output folder")
    parser.add_argument(
        "--xdf",
        type=Path,
        help="an XDF recording (LabRecorder) to cut per trial by steerlab's LSL markers; "
        "with --trials, writes <telemetry>_lsl/<stream>.parquet beside each telemetry file",
    )
    parser.add_argument("--trials", type=Path, help="with --xdf: the study's trials.csv")
    parser.add_argument(
        "--paper-values",
        action="store_true",
        help="add the paper's own Table 1 values beside ours",
    )
    parser.add_argument(
        "--lane-width",
        type=float,
        action="append",
        metavar="M",
        help="analyse only this road width [m] (repeatable; default: every width present)",
    )
    parser.add_argument(
        "--section",
        action="append",
        metavar="NAME",
        help="analyse only this section filter (all, straight, curve, winding, curved; "
        "repeatable; default: every one in the table). Filters the table lacks are measured "
        "from trials.csv and telemetry/ beside it",
    )
    parser.add_argument(
        "--method",
        action="append",
        choices=METHOD_CHOICES,
        help="omnibus method(s) to run (repeatable; default: all)",
    )
    parser.add_argument("--alpha", type=float, default=0.05, help="significance level")
    parser.add_argument(
        "--drop-incomplete",
        action="store_true",
        help="drop participants lacking a condition instead of stopping with an error",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the plots")


def main(measures_csv: Path, out_dir: Path, **options) -> dict:
    """`backend.analysis.pipeline.analyze_folder` (the statistics pipeline), for the CLI."""
    from backend.analysis.pipeline import analyze_folder

    return analyze_folder(measures_csv, out_dir, **options)


def run_xdf(args: argparse.Namespace) -> int:
    """`--xdf`: the recording's other streams per trial, beside the telemetry."""
    import pandas as pd

    from backend.analysis.xdf import align_xdf

    if args.trials is None:
        print("steerlab analyze: --xdf needs --trials (the study's trials.csv)")
        return 2
    try:
        trials = pd.read_csv(args.trials)
        written = align_xdf(args.xdf, trials, args.trials.parent)
    except (ValueError, OSError) as error:
        print(f"steerlab analyze: {error}")
        return 2
    for row in written.itertuples(index=False):
        print(f"{row.trial}: {row.stream}, {row.samples} samples -> {row.path}")
    print(f"{written['trial'].nunique()} trials, {len(written)} files")
    return 0


def run(args: argparse.Namespace) -> int:
    from backend.analysis.tables import to_markdown

    if args.xdf is not None:
        return run_xdf(args)
    if args.measures is None or args.out is None:
        print("steerlab analyze: give --measures and --out (or --xdf with --trials)")
        return 2
    try:
        result = main(
            args.measures,
            args.out,
            paper_values=args.paper_values,
            lane_widths=args.lane_width,
            sections=args.section,
            methods=args.method,
            alpha=args.alpha,
            drop_incomplete=args.drop_incomplete,
            figures=not args.no_figures,
        )
    except ValueError as error:
        print(f"steerlab analyze: {error}")
        return 2
    if result["environment_differences"]:
        print(
            "steerlab analyze: WARNING: these measures were made with other software than "
            "is running now, so numbers may differ from the published ones:"
        )
        for line in result["environment_differences"]:
            print(f"  - {line}")
        print()
    anova = result["anova"]
    print(f"{len(anova)} omnibus tests, {len(result['pairwise'])} pairwise comparisons")
    shown = [m for m in ("paper_rank_anova", "rm_anova_ranks") if m in set(anova["method"])]
    shown = shown or [anova["method"].iloc[0]]
    for (lane_width, section), part in anova.groupby(["lane_width", "section"], sort=False):
        print(f"\n{lane_width:g} m road, section {section}: " + "  |  ".join(shown))
        for measure, rows in part.groupby("measure", sort=False):
            texts = [rows.loc[rows["method"] == m, "apa"] for m in shown]
            line = "  |  ".join(f"{t.iloc[0]:<26}" if len(t) else f"{'–':<26}" for t in texts)
            print(f"  {measure:<28} {line}")
    if result["table1"] is not None:
        print("\nTable 1\n" + to_markdown(result["table1"]))
    print(f"wrote {len(result['files'])} files to {args.out}")
    return 0
