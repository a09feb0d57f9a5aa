"""An XDF recording (LabRecorder) aligned with the study's trials by steerlab's LSL markers.

The sim node's marker stream (`controller.lsl`) puts a ``start`` marker at trial time 0 and
an ``end`` / ``abort`` marker at the trial's last telemetry time, each naming the trial
(the rig's trial id, ``rig_trial_id`` in the telemetry file's metadata). `align_xdf` reads
the recording with pyxdf (clock offsets applied, so every stream is on the recorder's
clock), pairs the markers per trial, and cuts every *other* stream (eye tracker, EEG,
physiology, …) to each trial: the samples with start ≤ timestamp ≤ end, with a column ``t``
= timestamp − start [s], which is the telemetry's trial time. It writes them beside the
trial's telemetry file, as ``<telemetry stem>_lsl/<stream name>.parquet`` (one column per
channel, named by the stream's channel labels when it has them, else ``ch0, ch1, …``;
``lsl_time`` keeps the recorder's timestamp).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

MARKER_EVENTS = {"start", "end", "abort", "estop"}


@dataclass(frozen=True)
class TrialWindow:
    """One trial in the recording: its id and the recorder-clock times of its markers."""

    trial: str
    start: float
    end: float
    event: str
    """"end" or "abort"."""


def _info(stream: dict, name: str) -> str:
    value = stream["info"].get(name, [""])
    return value[0] if value else ""


def _channel_labels(stream: dict) -> list[str]:
    count = int(_info(stream, "channel_count") or 0)
    try:
        channels = stream["info"]["desc"][0]["channels"][0]["channel"]
        labels = [c["label"][0] for c in channels]
    except (KeyError, IndexError, TypeError):
        labels = []
    if len(labels) != count or len(set(labels)) != count:
        labels = [f"ch{i}" for i in range(count)]
    return labels


def trial_windows(streams: list[dict]) -> list[TrialWindow]:
    """The trials of steerlab's marker stream(s) in a loaded recording, in time order."""
    windows = []
    for stream in streams:
        if _info(stream, "type") != "Markers" or not _info(stream, "name").startswith("steerlab-"):
            continue
        opened: dict[str, float] = {}
        for value, stamp in zip(stream["time_series"], stream["time_stamps"], strict=True):
            try:
                body = json.loads(value[0])
            except (json.JSONDecodeError, TypeError, IndexError):
                continue
            if not isinstance(body, dict) or body.get("event") not in MARKER_EVENTS:
                continue
            trial = str(body.get("trial"))
            if body["event"] == "start":
                opened[trial] = float(stamp)
            elif body["event"] in ("end", "abort") and trial in opened:
                windows.append(TrialWindow(trial, opened.pop(trial), float(stamp), body["event"]))
    return sorted(windows, key=lambda w: w.start)


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "stream"


def _trial_id_of(path: Path) -> str | None:
    from controller.telemetry_io import read_telemetry

    _, metadata = read_telemetry(path)
    value = metadata.get("rig_trial_id") or metadata.get("trial_id")
    return None if value is None else str(value)


def align_xdf(
    xdf_path: str | os.PathLike,
    trials: pd.DataFrame,
    telemetry_dir: str | os.PathLike,
) -> pd.DataFrame:
    """Write each trial's slice of the recording's other streams beside its telemetry.

    Parameters
    ----------
    xdf_path : the XDF recording (with steerlab's marker stream).
    trials : the study's trials table (`file` relative to `telemetry_dir` or absolute).
    telemetry_dir : where the trials' telemetry files are.

    Returns
    -------
    DataFrame `trial, file, stream, samples, start, end, event, path`: one row per file
    written (trials of the table without markers in the recording are left out).
    """
    import pyxdf

    from backend.analysis.measures import resolve_telemetry_path

    if "file" not in trials.columns:
        raise ValueError("the trials table needs a 'file' column")
    try:
        streams, _ = pyxdf.load_xdf(str(xdf_path), synchronize_clocks=True,
                                    dejitter_timestamps=False)  # fmt: skip
    except (OSError, ValueError, EOFError) as error:
        raise ValueError(f"cannot read the XDF file: {error}") from error
    windows = {w.trial: w for w in trial_windows(streams)}
    if not windows:
        raise ValueError("the recording has no steerlab trial markers (start and end)")
    others = [s for s in streams if not _info(s, "name").startswith("steerlab-")]
    rows = []
    for file in trials["file"]:
        path = resolve_telemetry_path(file, Path(telemetry_dir))
        window = windows.get(_trial_id_of(path) or "")
        if window is None:
            continue
        folder = path.parent / f"{path.stem}_lsl"
        for stream in others:
            stamps = np.asarray(stream["time_stamps"], dtype=float)
            inside = (stamps >= window.start) & (stamps <= window.end)
            values = stream["time_series"]
            labels = _channel_labels(stream)
            if isinstance(values, np.ndarray):
                frame = pd.DataFrame(values[inside], columns=labels)
            else:
                frame = pd.DataFrame([v for v, keep in zip(values, inside, strict=True) if keep],
                                     columns=labels)  # fmt: skip
            frame.insert(0, "t", stamps[inside] - window.start)
            frame.insert(1, "lsl_time", stamps[inside])
            folder.mkdir(exist_ok=True)
            target = folder / f"{_safe_name(_info(stream, 'name'))}.parquet"
            frame.to_parquet(target, index=False)
            rows.append(
                {
                    "trial": window.trial,
                    "file": str(file),
                    "stream": _info(stream, "name"),
                    "samples": len(frame),
                    "start": window.start,
                    "end": window.end,
                    "event": window.event,
                    "path": str(target),
                }
            )
    return pd.DataFrame(
        rows, columns=["trial", "file", "stream", "samples", "start", "end", "event", "path"]
    )
