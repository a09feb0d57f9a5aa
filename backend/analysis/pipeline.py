"""The statistics pipeline of a measures table: tests, Table 1, plots and settings files.

One implementation for `steerlab analyze` (``backend.commands.analyze``, a thin CLI) and the
export bundle (``backend.analysis.export``). Reads a measures table (`measures.csv` of
`steerlab simulate` or of an export bundle) and writes into the output folder:
- `anova.csv` and `pairwise.csv`: the paper's rank ANOVA + Tukey HSD and the within-subject
  analyses, per measure, road width and section (`backend.analysis.stats.analyze_measures`),
  over every condition in the table (`stats.condition_levels`);
- `table1.{csv,md,tex}`: Table 1 for the 3 m road (the paper's), and
  `table1_<width>m_<section>.{csv,md,tex}` for every other road width and section;
- `figures/measures_<width>m_<section>.{svg,pdf,png}`: box plots per measure and condition
  with each participant's values joined;
- `analysis_settings.json`: the settings recorded in the measures and the software
  environment (`backend.core.environment`);
- `measures_by_section.csv`: when `sections` asks for filters the table lacks, the table
  with those rows added (measured from `trials.csv` and `telemetry/` beside the CSV).
"""

from __future__ import annotations

from pathlib import Path


def analyze_folder(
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
    settings["tlc_basis"] = (
        sorted(set(measures["tlc_basis"].dropna())) if "tlc_basis" in measures else ["body_heading"]
    )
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
