"""The simulated cohort against the paper's Table 1, and its calibration (`steerlab calibrate`).

- :func:`table1_comparison`: each Table-1 cell of a measures table (3 m road, test drives)
  beside the paper's — mean, between-participant SD, the paper-method F (rank ANOVA) and
  the pairwise pattern (Tukey HSD on ranks) — with the cells that are off marked
  (:data:`MEAN_TOLERANCE`, :data:`SD_FACTOR`); :func:`comparison_markdown` writes it as
  `simulate`'s ``comparison.md``; :func:`bar_figures` gives the three figures of issue 12's
  bar (cell means within 10 %, SDs within ×1.5, significance rows as the paper's).
- :func:`simulate_table1_pool`: the measures of a reduced study (only the 3 m test drives,
  up to the end of the analysis window) for one cohort and seed, through the same planner,
  simulation and measures as `steerlab simulate`.
- :func:`calibrate`: fits the cohort's fitted parameters (:data:`FIT_PARAMETERS`) to
  Table 1 over calibration seeds by a bounded Nelder-Mead search on a loss
  (:func:`loss`) of the relative errors of the means, the log ratios of the SDs and the
  significance pattern, with common random numbers (the same seeds for every candidate),
  and writes a versioned calibration file that the simulator reads by default
  (``controller.driver.DEFAULT_CALIBRATION``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from backend.analysis.measures import DEFAULT_TLC_CAP, DEFAULT_WINDOW
from backend.analysis.power import _pool_worker, paper_test, pool_against_paper, pool_rows
from backend.analysis.stats import TORQUE_MEASURE

CONDITIONS = ("MAN", "REF", "TLC")
MEAN_TOLERANCE = 0.10
"""A cell mean is on target within this relative difference from the paper's."""
SD_FACTOR = 1.5
"""A between-participant SD is on target within this factor of the paper's."""
ALPHA = 0.05
PAPER_PAIRS = {
    "mean_abs_lateral_position": {"MAN–REF", "MAN–TLC"},
    "sd_lateral_position": {"MAN–REF", "MAN–TLC"},
    "median_tlc": {"MAN–REF", "MAN–TLC"},
    "sd_steering_wheel_angle_deg": {"MAN–REF"},
    TORQUE_MEASURE: set(),
}
"""The pairs the paper found different (its Table 1)."""


def _levels(measure: str) -> tuple[str, ...]:
    return ("REF", "TLC") if measure == TORQUE_MEASURE else CONDITIONS


def significance(normal: pd.DataFrame, measure: str) -> dict:
    """The paper's test of one measure on the 3 m road: F, its df, p and the pairs found
    different (Tukey HSD on ranks), from rows of ``participant, condition, <measure>``."""
    from scipy.stats import f as f_dist

    levels = _levels(measure)
    wide = normal.pivot_table(index="participant", columns="condition", values=measure,
                              aggfunc="mean").reindex(columns=list(levels)).dropna()  # fmt: skip
    n, k = wide.shape
    if n < 2:
        return {"F": math.nan, "df": (k - 1, n * k - k), "p": math.nan, "pairs": set()}
    values = wide.to_numpy(dtype=float)[None]
    p, significant = paper_test(values, ALPHA)
    df1, df2 = k - 1, n * k - k
    f_value = float(f_dist.isf(p[0], df1, df2)) if np.isfinite(p[0]) else math.nan
    pairs = [(a, b) for i, a in enumerate(levels) for b in levels[i + 1 :]]
    found = {f"{a}–{b}" for (a, b), sig in zip(pairs, significant[0], strict=True) if sig}
    return {"F": f_value, "df": (df1, df2), "p": float(p[0]), "pairs": found}


def table1_comparison(measures: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(cells, rows) of a measures table's test drives on the 3 m road against the paper.

    ``cells``: :func:`backend.analysis.power.pool_against_paper` plus ``mean_ok`` and
    ``sd_ok``. ``rows``: per measure the F, df, p and pairs found, the paper's, and
    ``pattern_ok`` (the same pairs different as in the paper).
    """
    from backend.analysis.tables import PAPER_TABLE1

    test = measures[measures["kind"] == "test"] if "kind" in measures else measures
    cells = pool_against_paper(test)
    if not cells.empty:
        cells["mean_ok"] = cells["mean_within_10_percent"]
        cells["sd_ok"] = (cells["sd_ratio"] <= SD_FACTOR) & (cells["sd_ratio"] >= 1 / SD_FACTOR)
    normal = test[np.isclose(test["lane_width"], 3.0)]
    rows = []
    for measure in PAPER_TABLE1:
        result = significance(normal, measure)
        rows.append(
            {
                "measure": measure,
                "F": result["F"],
                "df": f"{result['df'][0]}, {result['df'][1]}",
                "p": result["p"],
                "pairs": ", ".join(sorted(result["pairs"])) or "–",
                "paper_anova": PAPER_TABLE1[measure]["anova"],
                "paper_pairs": PAPER_TABLE1[measure]["pairs"],
                "pattern_ok": result["pairs"] == PAPER_PAIRS[measure],
            }
        )
    return cells, pd.DataFrame(rows)


def bar_figures(cells: pd.DataFrame, rows: pd.DataFrame) -> dict:
    """The three figures of the bar: cell means within 10 %, SDs within ×1.5, rows whose
    significance pattern is the paper's (each with its total)."""
    return {
        "means_ok": int(cells["mean_ok"].sum()),
        "means_total": len(cells),
        "sds_ok": int(cells["sd_ok"].sum()),
        "sds_total": len(cells),
        "patterns_ok": int(rows["pattern_ok"].sum()),
        "patterns_total": len(rows),
    }


def comparison_markdown(cells: pd.DataFrame, rows: pd.DataFrame, title: str = "") -> str:
    """Table 1 side by side with the paper's, cells off marked with ✗ (Markdown)."""
    from backend.analysis.tables import PAPER_TABLE1

    lines = [f"# {title or 'Simulated cohort against the paper'}", ""]
    lines.append(
        "Test drives on the 3 m road; mean (between-participant SD); ✗ marks a mean more than "
        f"{MEAN_TOLERANCE:.0%} from the paper's or an SD outside ×{SD_FACTOR:g} of it."
    )
    lines += ["", "| measure | condition | steerlab | paper | mean off | SD ratio | |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for cell in cells.itertuples(index=False):
        marks = ("" if cell.mean_ok else "✗ mean ") + ("" if cell.sd_ok else "✗ SD")
        lines.append(
            f"| {cell.measure} | {cell.condition} | {cell.pool_mean:.3f} ({cell.pool_sd:.3f}) "
            f"| {cell.paper_mean:.3f} ({cell.paper_sd:.3f}) | {cell.mean_off_percent:+.1f} % "
            f"| {cell.sd_ratio:.2f} | {marks.strip() or 'ok'} |"
        )
    lines += ["", "| measure | steerlab F | p | pairs different | paper | paper pairs | |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in rows.itertuples(index=False):
        f_text = "–" if math.isnan(row.F) else f"F({row.df}) = {row.F:.2f}"
        p_text = "–" if math.isnan(row.p) else f"{row.p:.3g}"
        mark = "ok" if row.pattern_ok else "✗ pattern"
        lines.append(
            f"| {row.measure} | {f_text} | {p_text} | {row.pairs} | {row.paper_anova} "
            f"| {row.paper_pairs} | {mark} |"
        )
    figures = bar_figures(cells, rows)
    lines += [
        "",
        f"Means within {MEAN_TOLERANCE:.0%}: {figures['means_ok']}/{figures['means_total']}; "
        f"SDs within ×{SD_FACTOR:g}: {figures['sds_ok']}/{figures['sds_total']}; "
        f"significance rows as the paper's: {figures['patterns_ok']}/{figures['patterns_total']}.",
        "",
    ]
    assert not any(k not in PAPER_TABLE1 for k in rows["measure"])
    return "\n".join(lines)


# --- the reduced study ------------------------------------------------------------------------


def table1_plan(n_participants: int, seed: int, protocol, cohort=None) -> list:
    """The 3 m test drives of a study planned as `steerlab simulate` plans it."""
    from backend.commands.simulate import plan_study

    return [
        item
        for item in plan_study(n_participants, seed, protocol, cohort=cohort)
        if item.spec.drive.kind == "test" and math.isclose(item.spec.lane_width, 3.0)
    ]


def simulate_table1_pool(
    n_participants: int,
    seed: int,
    protocol,
    cohort=None,
    *,
    dt: float = 0.001,
    jobs: int = 1,
    window: tuple[float, float] = DEFAULT_WINDOW,
    tlc_cap: float = DEFAULT_TLC_CAP,
) -> pd.DataFrame:
    """Measures of the 3 m test drives of a study (one row per drive: ``participant,
    sequence, condition, lane_width, kind`` and the measures), each simulated only up to
    the end of the analysis window."""
    plan = table1_plan(n_participants, seed, protocol, cohort)
    rows = pool_rows(plan)
    chunk = max(1, math.ceil(len(plan) / max(1, jobs)))
    tasks = [
        ([it.spec for it in plan[i : i + chunk]], rows[i : i + chunk], window, tlc_cap, dt)
        for i in range(0, len(plan), chunk)
    ]
    if jobs <= 1 or len(tasks) == 1:
        parts = [_pool_worker(task) for task in tasks]
    else:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(min(jobs, len(tasks))) as workers:
            parts = workers.map(_pool_worker, tasks)
    return pd.DataFrame([row for part in parts for row in part])


# --- the fit --------------------------------------------------------------------------------

FIT_PARAMETERS = (
    # key, low, high: what the fit may move (searched on a log scale), within physiological
    # bounds. Few on purpose: each costs evaluations. They carry the cells the priors miss:
    # how far drivers cut and yield to the cue, how stiffly they hold the wheel, how noisy
    # their motor output and their perception of the direction of travel are, and the
    # spreads that set how people differ (docs/science.md, "Simulated drivers").
    ("curve_cut.location", 0.05, 0.5),
    ("compliance.location", 0.05, 0.6),
    ("cue_torque.location", 0.02, 0.3),
    ("cue_torque.scale", 0.05, 1.0),
    ("limb_stiffness.location", 10.0, 50.0),
    ("motor_noise.location", 0.08, 0.6),
    ("remnant.location", 0.001, 0.008),
    ("remnant.scale", 0.03, 0.5),
    ("far_time.scale", 0.05, 0.4),
    ("model_gain.scale", 0.01, 0.1),
    ("preferred_offset.scale", 0.05, 0.3),
    # How much a driver varies from drive to drive (log-SD of a factor per drive): with the
    # paper's between-subjects test on one drive per cell, this noise is part of each
    # cell's between-participant SD (docs/science.md, "How people differ").
    ("drive.remnant", 0.02, 0.3),
    ("drive.motor_noise", 0.02, 0.3),
    # drivers-4: the corrective pulses (size, its spread, trigger TLC, its spread, duration)
    ("correction_gain.location", 0.1, 1.1),
    ("correction_gain.scale", 0.05, 0.8),
    ("correction_tlc.location", 0.4, 2.5),
    ("correction_tlc.scale", 0.03, 0.5),
    ("correction_time.location", 0.3, 1.2),
)
"""The cohort parameters `steerlab calibrate` fits (key of ``Cohort.with_fit``, bounds)."""
UNFITTED_MEANS = {("mean_abs_guidance_torque", "REF"), ("mean_abs_guidance_torque", "TLC")}
"""Cells whose means the loss leaves out: the torques follow from the printed laws, and on
the drivers' own states the TLC law gives about 0.4 × the REF law's torque where the paper
reports equal torques (docs/science.md); fitting them would bend the drivers to the law."""

CELL_CAP = 4.0
"""A cell's loss term never exceeds this: an error of twice its tolerance counts as missed."""
PATTERN_WEIGHT = 0.5


def loss(cells: pd.DataFrame, rows: pd.DataFrame) -> float:
    """Σ min((relative error of a cell mean / 10 %)², 4) + Σ min((log SD ratio / log 1.5)², 4)
    + 0.5 per wrong pair (the torque means are left out, :data:`UNFITTED_MEANS`).

    Each cell's error is measured in units of its tolerance in the bar, so a mean at 10 %
    and an SD at ×1.5 weigh the same, and capped (:data:`CELL_CAP`), so that a cell the
    model cannot reach (the between-participant SD of the steering-wheel angle,
    docs/science.md) does not pull the cells it can reach off target. The significance
    pattern enters as the number of pairs (over the five rows) whose found / not-found
    differs from the paper's.
    """
    fitted = [(m, c) not in UNFITTED_MEANS for m, c in zip(cells["measure"], cells["condition"],
                                                             strict=True)]  # fmt: skip
    errors = (cells["pool_mean"] - cells["paper_mean"]) / cells["paper_mean"] / MEAN_TOLERANCE
    means = float(errors[fitted].pow(2).clip(upper=CELL_CAP).sum())
    ratios = np.log(cells["sd_ratio"].clip(lower=1e-3)) / math.log(SD_FACTOR)
    sds = float(ratios.pow(2).clip(upper=CELL_CAP).sum())
    wrong = 0
    for row in rows.itertuples(index=False):
        found = set() if row.pairs == "–" else set(row.pairs.split(", "))
        wrong += len(found ^ PAPER_PAIRS[row.measure])
    return means + sds + PATTERN_WEIGHT * wrong


def _bounds(keys: Sequence[str]) -> list[tuple[str, float, float]]:
    table = {key: (key, lo, hi) for key, lo, hi in FIT_PARAMETERS}
    unknown = [key for key in keys if key not in table]
    if unknown:
        raise ValueError(f"not fit parameters: {', '.join(unknown)} (see FIT_PARAMETERS)")
    return [table[key] for key in keys]


def _to_unit(values: Sequence[float], keys: Sequence[str]) -> np.ndarray:
    """Fit parameters to the unit cube (log scale: every bound is > 0)."""
    return np.array(
        [(math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
         for v, (_, lo, hi) in zip(values, _bounds(keys), strict=True)]
    )  # fmt: skip


def _from_unit(unit: Sequence[float], keys: Sequence[str]) -> dict:
    return {
        key: float(math.exp(math.log(lo) + min(max(u, 0.0), 1.0) * (math.log(hi) - math.log(lo))))
        for u, (key, lo, hi) in zip(unit, _bounds(keys), strict=True)
    }


class MissingParameterError(ValueError):
    """The start cohort has no such fit parameter (a pulse-free cohort has no pulse keys)."""


def fit_keys(cohort) -> list[str]:
    """The keys of :data:`FIT_PARAMETERS` that are parameters of ``cohort`` (a pulse-free
    cohort, read from a ``drivers-3`` file, has no pulse keys)."""
    keys = []
    for key, _, _ in FIT_PARAMETERS:
        try:
            cohort.fit_value(key)
        except ValueError:
            continue
        keys.append(key)
    return keys


def start_values(cohort, keys: Sequence[str] | None = None) -> list[float]:
    """The cohort's current values of ``keys`` (default: all its :func:`fit_keys`), clipped
    into their bounds."""
    keys = fit_keys(cohort) if keys is None else keys
    return [min(max(cohort.fit_value(key), lo), hi) for key, lo, hi in _bounds(keys)]


def evaluate(cohort, seeds, n_participants, protocol, *, dt, jobs) -> tuple[pd.DataFrame, ...]:
    """(cells, rows, pool) of the reduced study pooled over ``seeds`` (each seed a study of
    ``n_participants``; the cells' SDs and the tests are those of the pooled participants)."""
    pools = []
    for seed in seeds:
        pool = simulate_table1_pool(n_participants, seed, protocol, cohort, dt=dt, jobs=jobs)
        pool["participant"] = f"s{seed}-" + pool["participant"].astype(str)
        pools.append(pool)
    pool = pd.concat(pools, ignore_index=True)
    cells, rows = table1_comparison(pool)
    return cells, rows, pool


def calibrate(
    protocol,
    *,
    seeds: Sequence[int],
    n_participants: int,
    dt: float,
    evaluations: int,
    jobs: int = 1,
    start=None,
    log: Callable[[str], None] = print,
    checkpoint: Path | None = None,
    parameters: Sequence[str] | None = None,
) -> dict:
    """Fit :data:`FIT_PARAMETERS` of the cohort (default: the calibration file's) to Table 1.

    Bounded Nelder-Mead in the log-scaled unit cube, at most ``evaluations`` reduced
    studies, the same ``seeds`` for every candidate (common random numbers). Returns the
    calibration record (:func:`write_calibration` writes it; with ``checkpoint``, the best
    record so far is written there after every evaluation, so a stopped fit loses nothing).
    ``parameters``: the keys of :data:`FIT_PARAMETERS` to search (default: all the start
    cohort has, :func:`fit_keys`); the others keep their start values and are written with
    them. The record is of the start cohort's model version: a pulse-free start (the default
    ``drivers-3`` file) is fitted and written pulse-free.
    """
    from scipy.optimize import minimize

    from controller.driver import load_cohort

    base = start if start is not None else load_cohort()
    all_keys = fit_keys(base)
    keys = list(parameters) if parameters else all_keys
    missing = sorted(set(keys) - set(all_keys))
    if missing:
        raise MissingParameterError(
            f"the start cohort ({base.model_version}) has no parameter {', '.join(missing)} "
            "(a pulse-free drivers-3 file has no pulse keys: start from priors or a drivers-4 "
            "file)"
        )
    fixed = dict(zip(all_keys, start_values(base), strict=True))
    history = []
    started = time.monotonic()

    def objective(unit):
        fit = fixed | _from_unit(unit, keys)
        cells, rows, _ = evaluate(base.with_fit(fit), seeds, n_participants, protocol,
                                  dt=dt, jobs=jobs)  # fmt: skip
        value = loss(cells, rows)
        history.append({"loss": value, "fit": fit, "figures": bar_figures(cells, rows)})
        if checkpoint is not None and value <= min(h["loss"] for h in history):
            write_calibration(record(converged=False), checkpoint)
        figures = history[-1]["figures"]
        log(
            f"evaluation {len(history)}: loss {value:.4f}, means {figures['means_ok']}/14, "
            f"SDs {figures['sds_ok']}/14, patterns {figures['patterns_ok']}/5 "
            f"({time.monotonic() - started:.0f} s)"
        )
        return value

    x0 = _to_unit(start_values(base, keys), keys)
    simplex = [x0] + [np.clip(x0 + 0.15 * np.eye(len(x0))[j], 0, 1) for j in range(len(x0))]

    def record(converged: bool) -> dict:
        best = min(history, key=lambda h: h["loss"])
        return {
            "model_version": base.model_version,
            "fit": best["fit"],
            "loss": best["loss"],
            "figures_on_calibration_seeds": best["figures"],
            "settings": {
                "seeds": list(map(int, seeds)),
                "participants_per_seed": int(n_participants),
                "dt": float(dt),
                "protocol": protocol.name,
                "design": "3 m test drives, 10-150 s (the Table 1 cells)",
                "evaluations": len(history),
                "start": fixed,
                "searched": keys,
                "optimizer": "Nelder-Mead in log-scaled bounds "
                + json.dumps({k: [lo, hi] for k, lo, hi in FIT_PARAMETERS}),
                "unfitted_means": sorted(" ".join(cell) for cell in UNFITTED_MEANS),
                "converged": converged,
            },
            "history": [{"loss": h["loss"], **h["figures"]} for h in history],
        }

    result = minimize(
        objective,
        x0,
        method="Nelder-Mead",
        options={"maxfev": evaluations, "initial_simplex": np.array(simplex), "xatol": 0.02,
                 "fatol": 1e-3},
    )  # fmt: skip
    return record(converged=bool(result.success))


def warm_start(path: Path | str):
    """The prior cohort with the fitted values of a calibration file of any model version
    (those of its keys that are still cohort parameters): a start point for a new fit when
    the model changed, never a cohort to simulate with (``load_cohort`` refuses those)."""
    from controller.driver import PRIOR_COHORT

    fit = json.loads(Path(path).read_text())["fit"]
    known = {}
    for key, value in fit.items():
        try:
            PRIOR_COHORT.fit_value(key)
        except ValueError:
            continue  # no longer a parameter of the cohort
        known[key] = value
    return PRIOR_COHORT.with_fit(known)


def write_calibration(record: dict, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    return path
