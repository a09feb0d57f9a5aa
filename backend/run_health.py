"""The rig's health during one drive, recorded with its run and shown in the drive list.

Three sources, each as exact as it can be:

- the drive's own telemetry file: the rows whose ``safety_flags`` carry each
  ``controller.messages.GuidanceFlags`` bit (saturated, rate-limited, watchdog, e-stop,
  invalid input, stale torque, width mismatch), the gaps in its 100 Hz time line and the
  time from its last row to the drive's end (the final status);
- the sim's final status of the drive: the time without a fresh guidance torque
  (``unguided_time``) and the time the safety layer forced it to zero (``forced_zero_time``);
- the nodes' cumulative counters (late steps, resyncs, dropped or malformed messages,
  watchdog trips, ...): the difference between their last health reports before the start
  and at the end of the drive (reported once a second, so the last second may be missing;
  a counter that went down means its node restarted, and its value at the end is taken).

:data:`THRESHOLDS` give each counter a "warn" and a "bad" level; :func:`drive_health` lists
the counters above them, worst first, in words for the console.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from controller.messages import GuidanceFlags

__all__ = ["NODE_COUNTERS", "THRESHOLDS", "drive_health", "node_counters", "telemetry_counters"]

NODE_COUNTERS: dict[str, tuple[str, ...]] = {
    "sim": ("late_steps", "resyncs", "malformed", "unanswered_states", "late_answers"),
    "controller": (
        "dropped_states",
        "malformed",
        "watchdog_trips",
        "invalid_inputs",
        "law_errors",
        "width_mismatches",
    ),
}
"""The cumulative counters of each node's health report that a drive records."""

FLAG_COUNTERS: dict[str, GuidanceFlags] = {
    "rows_saturated": GuidanceFlags.SATURATED,
    "rows_rate_limited": GuidanceFlags.RATE_LIMITED,
    "rows_watchdog": GuidanceFlags.WATCHDOG,
    "rows_estop": GuidanceFlags.ESTOP,
    "rows_invalid_input": GuidanceFlags.INVALID_INPUT,
    "rows_stale_torque": GuidanceFlags.STALE_TORQUE,
    "rows_width_mismatch": GuidanceFlags.WIDTH_MISMATCH,
}

THRESHOLDS: dict[str, tuple[float, float]] = {
    # counter: (warn above, bad above); per drive
    "unguided_time_s": (0.1, 1.0),
    "forced_zero_time_s": (0.1, 1.0),
    "longest_gap_s": (0.05, 0.5),
    "missing_end_s": (0.05, 0.5),
    "gaps": (0, 10),
    "rows_stale_torque": (10, 100),
    "rows_watchdog": (0, 10),
    "rows_estop": (0, 0),
    "rows_invalid_input": (0, 0),
    "rows_width_mismatch": (0, 0),
    "rows_saturated": (100, 1000),
    "rows_rate_limited": (100, 1000),
    "sim.late_steps": (100, 1000),
    "sim.resyncs": (0, 5),
    "sim.malformed": (0, 10),
    "sim.unanswered_states": (100, 1000),
    "sim.late_answers": (100, 1000),
    "controller.dropped_states": (100, 1000),
    "controller.malformed": (0, 10),
    "controller.watchdog_trips": (1, 5),  # one when the states stop at the drive's end
    "controller.invalid_inputs": (0, 0),
    "controller.law_errors": (0, 0),
    "controller.width_mismatches": (0, 0),
    "refused_messages": (0, 0),
}
"""Per drive: above the first figure a counter is "warn", above the second "bad". A guided
drive longer than 1 s without guidance ends early anyway (``server.unguided_limit``); the
others mark a drive to look at, never end it."""

WORDS: dict[str, str] = {
    "unguided_time_s": "s without a fresh guidance torque",
    "forced_zero_time_s": "s of torque forced to zero by the safety layer",
    "longest_gap_s": "s longest gap in the recording",
    "missing_end_s": "s of the drive's end missing from the recording",
    "gaps": "gaps in the recording",
    "rows_stale_torque": "rows with a stale torque",
    "rows_watchdog": "rows with the watchdog ramping the torque down",
    "rows_estop": "rows under emergency stop",
    "rows_invalid_input": "rows with invalid input",
    "rows_width_mismatch": "rows with the wrong lane width",
    "rows_saturated": "rows with the torque at its limit",
    "rows_rate_limited": "rows with the torque rate-limited",
    "sim.late_steps": "late sim steps",
    "sim.resyncs": "sim schedule resyncs",
    "sim.malformed": "malformed messages at the sim",
    "sim.unanswered_states": "vehicle states the controller never answered",
    "sim.late_answers": "late controller answers",
    "controller.dropped_states": "vehicle states the controller dropped",
    "controller.malformed": "malformed messages at the controller",
    "controller.watchdog_trips": "controller watchdog trips",
    "controller.invalid_inputs": "invalid inputs at the controller",
    "controller.law_errors": "guidance-law errors",
    "controller.width_mismatches": "lane-width mismatches at the controller",
    "refused_messages": "rig messages refused (wrong run token)",
}


def node_counters(health: Mapping[str, tuple[Any, float]]) -> dict[str, float]:
    """The cumulative counters of the nodes' latest health reports (``Lab.health``: node →
    (Health, received at)), as ``"node.counter"`` → value."""
    out: dict[str, float] = {}
    for node, names in NODE_COUNTERS.items():
        report = health.get(node)
        if report is None:
            continue
        values = report[0].values
        for name in names:
            value = values.get(name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                out[f"{node}.{name}"] = float(value)
    return out


def telemetry_counters(
    t: np.ndarray, flags: np.ndarray | None, end_time: float | None = None
) -> dict[str, float]:
    """Rows per safety flag, and the recording's gaps: intervals longer than 1.5 times the
    median sample interval (``gaps``), the longest interval [s] (``longest_gap_s``) and,
    given the drive's ``end_time`` (its final status's time [s]), how much of its end the
    recording lacks (``missing_end_s``: from the last row to the end; up to one sample
    interval is normal)."""
    out: dict[str, float] = {"rows": float(len(t))}
    if end_time is not None and math.isfinite(end_time):
        last = float(t[-1]) if len(t) else 0.0
        out["missing_end_s"] = max(0.0, end_time - last)
    if flags is not None and len(flags):
        bits = np.asarray(flags, dtype=np.int64)
        for name, flag in FLAG_COUNTERS.items():
            out[name] = float(np.count_nonzero(bits & int(flag)))
    if len(t) >= 3:
        steps = np.diff(np.asarray(t, dtype=float))
        typical = float(np.median(steps))
        out["gaps"] = float(np.count_nonzero(steps > 1.5 * typical)) if typical > 0 else 0.0
        out["longest_gap_s"] = float(steps.max())
    return out


def drive_health(
    before: Mapping[str, float],
    after: Mapping[str, float],
    telemetry: Mapping[str, float],
    *,
    unguided_time: float | None = None,
    forced_zero_time: float | None = None,
    refused_messages: int = 0,
) -> dict[str, Any]:
    """The health record of one run: ``counters`` (name → value per drive), ``level`` (ok,
    warn or bad: the worst counter) and ``problems`` (counters above their warn level,
    worst first: name, value, level and a line in words)."""
    counters: dict[str, float] = dict(telemetry)
    for name, end in after.items():
        start = before.get(name, 0.0)
        counters[name] = end - start if end >= start else end
    if unguided_time is not None:
        counters["unguided_time_s"] = float(unguided_time)
    if forced_zero_time is not None:
        counters["forced_zero_time_s"] = float(forced_zero_time)
    counters["refused_messages"] = float(refused_messages)
    # durations to the microsecond (telemetry time stamps differ by 0.010000000000000675 s),
    # counts as whole numbers: the record and the export say what was measured, not float noise
    counters = {name: _tidy(name, value) for name, value in counters.items()}
    problems = []
    for name, value in counters.items():
        level = counter_level(name, value)
        if level in ("warn", "bad"):
            shown = f"{value:.2f}" if name.endswith("_s") else f"{value:.0f}"
            problems.append(
                {"counter": name, "value": value, "level": level, "text": f"{shown} {WORDS[name]}"}
            )
    problems.sort(key=lambda p: (p["level"] != "bad", p["counter"]))
    worst = "bad" if any(p["level"] == "bad" for p in problems) else "warn" if problems else "ok"
    return {"counters": counters, "level": worst, "problems": problems}


def _tidy(name: str, value: float) -> float | int:
    if not math.isfinite(value):
        return value
    return round(value, 6) if name.endswith("_s") else round(value)


def counter_level(name: str, value: float) -> str | None:
    """ "ok", "warn" or "bad" for a counter with a threshold; None for the others."""
    limits = THRESHOLDS.get(name)
    if limits is None:
        return None
    return "bad" if value > limits[1] else "warn" if value > limits[0] else "ok"
