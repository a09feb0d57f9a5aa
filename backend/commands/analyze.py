"""`steerlab analyze --measures CSV --out DIR`: the statistics, Table 1 and plots of a study.

Reads a measures table (`measures.csv` of `steerlab simulate` or of an export bundle) and
writes into DIR:
- `anova.csv` and `pairwise.csv`: the paper's rank ANOVA + Tukey HSD and the within-subject
  analyses, per measure, road width and section (`backend.analysis.stats.analyze_measures`);
- `table1.{csv,md,tex}`: Table 1 for the 3 m road (the paper's), and
  `table1_<width>m_<section>.{csv,md,tex}` for every other road width and section;
- `figures/measures_<width>m_<section>.{svg,pdf,png}`: box plots per measure and condition
  with each participant's values joined;
- `analysis_settings.json`: the settings recorded in the measures and the software
  environment (`backend.core.environment`);
- `measures_by_section.csv`: when `--section` asks for filters the table lacks, the table
  with those rows added (measured from `trials.csv` and `telemetry/` beside the CSV).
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
    parser.add_argument("--measures", required=True, type=Path, help="measures table (CSV)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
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


def main(
    measures_csv: Path,
    out_dir: Path,
    *,
    paper_values: bool = False,
    lane_widths: list[float] | None = None,
    sections: list[str] | None = None,
    methods: list[str] | None = None,
    alpha: float = 0.05,
    drop_incomplete: bool = False,
    figures: bool = True,
) -> dict:
    """Run the analysis; returns {"anova": DataFrame, "pairwise": DataFrame, "files": [...]}."""
    import json

    import numpy as np
    import pandas as pd

    from backend.analysis import stats, tables
    from backend.analysis.measures import MEASURE_COLUMNS
    from backend.core.environment import (
        environment,
        environment_differences,
        recorded_environment,
    )
    from backend.core.version import software_version

    if not measures_csv.is_file():
        raise ValueError(f"measures table {str(measures_csv)!r} does not exist")
    recorded = recorded_environment(measures_csv.parent)
    differences = environment_differences(recorded) if recorded else []
    measures = pd.read_csv(measures_csv)
    if "section" not in measures.columns:
        measures["section"] = "all"
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    wanted = [s for s in (sections or []) if s not in set(measures["section"])]
    if wanted:
        # Section filters the table lacks are measured from the telemetry beside it (a
        # `steerlab simulate` folder or an export bundle), with the recorded settings.
        from backend.analysis.measures import add_sections

        trials_csv = measures_csv.parent / "trials.csv"
        if not trials_csv.is_file():
            raise ValueError(
                f"the measures table has no section(s) {wanted} and there is no trials.csv "
                f"beside it to measure them from"
            )
        telemetry_dir = measures_csv.parent / "telemetry"
        if not telemetry_dir.is_dir():
            telemetry_dir = measures_csv.parent
        measures = add_sections(
            measures, pd.read_csv(trials_csv), telemetry_dir=telemetry_dir, sections=wanted
        )
        path = out_dir / "measures_by_section.csv"
        measures.to_csv(path, index=False)
        files.append(path)
    anova, pairwise = stats.analyze_measures(
        measures,
        lane_widths=lane_widths,
        sections=sections,
        methods=tuple(methods) if methods else stats.OMNIBUS_METHODS,
        alpha=alpha,
        drop_incomplete=drop_incomplete,
    )
    anova_path, pairwise_path = out_dir / "anova.csv", out_dir / "pairwise.csv"
    anova.to_csv(anova_path, index=False)
    pairwise.to_csv(pairwise_path, index=False)
    files += [anova_path, pairwise_path]

    method = (
        "paper_rank_anova"
        if "paper_rank_anova" in set(anova["method"])
        else anova["method"].iloc[0]
    )
    subsets = anova[["lane_width", "section"]].drop_duplicates().itertuples(index=False)
    main_table = None
    for lane_width, section in subsets:
        is_paper = np.isclose(lane_width, 3.0) and section == "all"
        table = tables.table1(
            measures,
            anova,
            pairwise,
            lane_width=lane_width,
            section=section,
            method=method,
            paper_values=paper_values and is_paper,
        )
        stem = "table1" if is_paper else f"table1_{lane_width:g}m_{section}"
        files += tables.write_table1(table, out_dir, stem)
        if is_paper or main_table is None:
            main_table = table

    if figures:
        from backend.analysis import figures as figs

        dvs = sorted(set(anova["measure"]), key=list(MEASURE_COLUMNS).index)
        for lane_width, section in (
            anova[["lane_width", "section"]].drop_duplicates().itertuples(index=False)
        ):
            figure = figs.measures_grid_figure(
                measures, dvs, lane_width=lane_width, section=section
            )
            stem = f"measures_{lane_width:g}m_{section}"
            files += figs.save_figure(figure, out_dir / "figures", stem)

    settings = {
        "software_version": software_version(),
        "environment": environment(),
        "recorded_environment_differences": differences,
        "measures_file": str(measures_csv),
        "alpha": alpha,
        "methods": sorted(set(anova["method"])),
        "drop_incomplete": drop_incomplete,
    }
    for column in ("window_start", "window_end", "tlc_cap", "vehicle_width",
                   "reversal_gap_deg", "reversal_cutoff"):  # fmt: skip
        if column in measures.columns:
            values = sorted(set(measures[column].dropna().astype(float)))
            settings[column] = values[0] if len(values) == 1 else values
    settings["sections"] = sorted(set(anova["section"]))
    settings["lane_widths"] = sorted(set(anova["lane_width"].astype(float)))
    path = out_dir / "analysis_settings.json"
    path.write_text(json.dumps(settings, indent=2), encoding="utf-8")
    files.append(path)
    return {
        "anova": anova,
        "pairwise": pairwise,
        "table1": main_table,
        "files": files,
        "environment_differences": differences,
    }


def run(args: argparse.Namespace) -> int:
    from backend.analysis.tables import to_markdown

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
