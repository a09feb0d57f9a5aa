"""Questionnaire analysis: scored answers per trial, summaries per condition, Cronbach's α.

Raw answers are long format, one row per item answer: `participant, condition, lane_width,
kind, questionnaire` ("nasa_tlx" | "nausea" | "van_der_laan"), `item` (the item name of the
definition in `backend.questionnaires`), `value` (as given on the tablet), optionally a
`trial` column (index in the participant's schedule) that tells repeated trials apart.
Scoring is the server's: `backend.questionnaires.score` (one implementation per idea).

References
----------
Cronbach, L. J. (1951). Coefficient alpha and the internal structure of tests.
Psychometrika, 16(3), 297-334.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

RAW_COLUMNS = ("participant", "condition", "lane_width", "kind", "questionnaire", "item", "value")
"""Columns of the raw answers table (plus optional `trial`)."""
SCORED_COLUMNS = (
    "participant",
    "condition",
    "lane_width",
    "kind",
    "questionnaire",
    "scale",
    "score",
)
"""Columns of `score_questionnaires` (plus `trial` when the raw table has it)."""
SUMMARY_SCALES = {
    "nasa_tlx": ("raw_tlx", "weighted_tlx"),
    "van_der_laan": ("usefulness", "satisfying"),
    "nausea": ("level",),
}
"""Scales summarised per condition."""


def _trial_keys(raw: pd.DataFrame) -> list[str]:
    keys = ["participant", "condition", "lane_width", "kind"]
    if "trial" in raw.columns:
        keys.append("trial")
    return keys


def score_questionnaires(raw: pd.DataFrame) -> pd.DataFrame:
    """Score every questionnaire of every trial with `backend.questionnaires.score`.

    NASA-TLX is scored weighted when the 15 pairwise comparisons were collected.

    Returns
    -------
    Long DataFrame `SCORED_COLUMNS` (+ `trial`): one row per score, e.g. `raw_tlx`,
    `weighted_tlx`, `weight_<subscale>`, `usefulness`, `satisfying`, `code_<n>` (the item
    codes −2..+2), `level` (nausea).
    """
    from backend.questionnaires import score

    missing = [c for c in RAW_COLUMNS if c not in raw.columns]
    if missing:
        raise ValueError(f"raw questionnaire table lacks the columns {missing}")
    keys = [*_trial_keys(raw), "questionnaire"]
    rows = []
    for key, group in raw.groupby(keys, sort=True, dropna=False):
        record = dict(zip(keys, key, strict=True))
        answers = {str(i): int(v) for i, v in zip(group["item"], group["value"], strict=True)}
        name = record["questionnaire"]
        weighted = name == "nasa_tlx" and any("_vs_" in item for item in answers)
        for scale, value in score(name, answers, weighted=weighted).items():
            rows.append({**record, "scale": scale, "score": float(value)})
    columns = [*_trial_keys(raw), "questionnaire", "scale", "score"]
    return pd.DataFrame(rows, columns=columns)


def questionnaire_summary(
    scored: pd.DataFrame,
    scales: dict[str, Sequence[str]] | None = None,
    *,
    by: Sequence[str] = ("lane_width", "kind"),
) -> pd.DataFrame:
    """Mean, SD, median and n of each summary scale per condition (and ``by``: road width
    and trial kind by default; ``by=()`` pools them).

    Returns
    -------
    DataFrame `questionnaire, scale, condition, *by, n, mean, sd, median`, conditions in
    the order of `backend.analysis.stats.condition_levels`.
    """
    from backend.analysis.stats import condition_levels

    scales = SUMMARY_SCALES if scales is None else scales
    wanted = [(q, s) for q, names in scales.items() for s in names]
    mask = np.zeros(len(scored), dtype=bool)
    for questionnaire, scale in wanted:
        mask |= (scored["questionnaire"] == questionnaire) & (scored["scale"] == scale)
    data = scored[mask]
    by = list(by)
    summary = (
        data.groupby(["questionnaire", "scale", "condition", *by])["score"]
        .agg(n="count", mean="mean", sd="std", median="median")
        .reset_index()
    )
    order = {c: i for i, c in enumerate(condition_levels(data))}
    summary["_order"] = summary["condition"].map(order)
    return (
        summary.sort_values(["questionnaire", "scale", *by, "_order"])
        .drop(columns="_order")
        .reset_index(drop=True)
    )


def cronbach_alpha(data: pd.DataFrame, items: Sequence[str]) -> float:
    """Cronbach's α of the item columns `items` (rows = respondents, complete cases).

    Notes
    -----
    α = k / (k − 1) · (1 − Σ_i s_i² / s_T²), with s_i² the sample variance of item i and
    s_T² that of the sum score (ddof = 1).
    """
    if len(items) < 2:
        raise ValueError("Cronbach's alpha needs at least two items")
    missing = [c for c in items if c not in data.columns]
    if missing:
        raise ValueError(f"data lacks the item columns {missing}")
    values = data[list(items)].dropna().to_numpy(dtype=float)
    if values.shape[0] < 2:
        raise ValueError("Cronbach's alpha needs at least two complete respondents")
    k = values.shape[1]
    total_var = values.sum(axis=1).var(ddof=1)
    if total_var == 0:
        raise ValueError("the sum score has no variance, alpha is undefined")
    return float(k / (k - 1) * (1.0 - values.var(axis=0, ddof=1).sum() / total_var))


def van_der_laan_alpha(scored: pd.DataFrame) -> pd.DataFrame:
    """Cronbach's α of the usefulness and satisfying subscales per condition and road width.

    Uses the item codes `code_<n>` of `score_questionnaires` (mirrored items already
    turned so that +2 is favourable), respondents = participants.

    Returns
    -------
    DataFrame `condition, lane_width, kind, subscale, n_items, n, alpha` (NaN when the sum
    score has no variance).
    """
    from backend.questionnaires.van_der_laan import SATISFYING, USEFULNESS

    data = scored[
        (scored["questionnaire"] == "van_der_laan") & scored["scale"].str.startswith("code_")
    ]
    rows = []
    if data.empty:
        return pd.DataFrame(
            columns=["condition", "lane_width", "kind", "subscale", "n_items", "n", "alpha"]
        )
    keys = ["participant", *(["trial"] if "trial" in data.columns else [])]
    for (condition, lane_width, kind), group in data.groupby(["condition", "lane_width", "kind"]):
        wide = group.pivot_table(index=keys, columns="scale", values="score", aggfunc="first")
        for subscale, numbers in (("usefulness", USEFULNESS), ("satisfying", SATISFYING)):
            items = [f"code_{n}" for n in numbers]
            try:
                alpha = cronbach_alpha(wide, items)
            except ValueError:
                alpha = float("nan")
            rows.append(
                {
                    "condition": condition,
                    "lane_width": lane_width,
                    "kind": kind,
                    "subscale": subscale,
                    "n_items": len(items),
                    "n": int(wide[items].dropna().shape[0]),
                    "alpha": alpha,
                }
            )
    return pd.DataFrame(rows)


def nausea_per_trial(scored: pd.DataFrame, stop_level: int = 4) -> pd.DataFrame:
    """Nausea level of every trial and whether it reached the stop criterion (≥ 4).

    Returns
    -------
    DataFrame `participant, condition, lane_width, kind, [trial,] level, stop`.
    """
    data = scored[(scored["questionnaire"] == "nausea") & (scored["scale"] == "level")]
    keep = [c for c in ("participant", "condition", "lane_width", "kind", "trial") if c in data]
    table = data[keep].copy()
    table["level"] = data["score"].astype(int).to_numpy()
    table["stop"] = table["level"] >= stop_level
    return table.reset_index(drop=True)
