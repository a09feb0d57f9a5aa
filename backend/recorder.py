"""Recording the rig's telemetry to one file per trial run, crash-safe.

While a run is active every ``Telemetry`` batch from zenoh is appended through
:class:`controller.telemetry_io.TelemetryStreamWriter` (an Arrow IPC stream next to the
target, flushed every 100 rows = 1 s at 100 Hz, so a crash loses at most the last second).
When the run ends the stream becomes the Parquet file, and the end (state, message, whether
it ended early) is added to the file's ``steerlab`` metadata. :meth:`Recorder.recover_all`,
run at server start, turns every stream a crashed process left into its Parquet file
(metadata ``"recovered": true``).

A batch whose times cannot belong to the recording (no ``t`` column, a non-finite ``t``, or
times that do not increase past the last recorded row) is rejected whole and counted in
``rejected_batches``: a stray or malformed publisher on the rig's key cannot corrupt a file.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from controller.messages import Telemetry
from controller.telemetry_io import METADATA_KEY, STREAM_SUFFIX, TelemetryStreamWriter, recover
from controller.telemetry_schema import INTEGER_COLUMNS, TELEMETRY_COLUMNS, missing_value

__all__ = ["Recorder", "RecordingResult"]

log = logging.getLogger(__name__)

FLUSH_ROWS = 100
"""Rows per flushed batch: 1 s of 100 Hz telemetry."""


@dataclass(frozen=True)
class RecordingResult:
    """A closed recording."""

    path: Path
    """The Parquet file."""
    rows: int
    """Rows recorded [count]."""
    t_last: float | None
    """Last telemetry time [s], None without rows."""


class Recorder:
    """One recording at a time, under ``<data_dir>/telemetry``."""

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = Path(data_dir)
        self._lock = threading.Lock()
        self._writer: TelemetryStreamWriter | None = None
        self._t_last: float | None = None
        self._interval = 0.0
        """The interval between the last two recorded rows [s]."""
        self._last_write: float | None = None
        """When rows were last appended [monotonic s]; None before the first."""
        self.missing_columns: set[str] = set()
        """Telemetry columns the rig did not send (recorded as NaN)."""
        self.rejected_batches = 0
        """Batches refused because their times do not fit the recording [count]."""

    def relative(self, path: str | Path) -> str:
        """``path`` relative to the data dir, as stored in the database."""
        path = Path(path)
        try:
            return path.resolve().relative_to(self.data_dir.resolve()).as_posix()
        except ValueError:
            return path.as_posix()

    def final_path(self, relative: str) -> Path:
        """Absolute path of a stored relative path."""
        path = Path(relative)
        return path if path.is_absolute() else self.data_dir / path

    @property
    def active(self) -> bool:
        return self._writer is not None

    def open(self, relative_stem: str, metadata: dict[str, Any]) -> Path:
        """Start recording to ``<data_dir>/<relative_stem>.parquet``; returns that path."""
        with self._lock:
            if self._writer is not None:
                raise RuntimeError(f"a recording to {self._writer.path} is still open")
            path = self.data_dir / f"{relative_stem}.parquet"
            self._writer = TelemetryStreamWriter(path, metadata, batch_rows=FLUSH_ROWS)
            self._t_last = None
            self._interval = 0.0
            self._last_write = None
            return path

    def covers(self, t: float) -> bool:
        """Whether the open recording has reached trial time ``t`` [s], to within one
        sample interval (the rig's last row of a trial may come up to one before its
        final status's time)."""
        with self._lock:
            last = self._t_last
            return last is not None and last >= t - 1.5 * self._interval

    def idle_for(self, now: float) -> float:
        """Seconds since rows were last appended at monotonic ``now`` (inf before any)."""
        with self._lock:
            return math.inf if self._last_write is None else now - self._last_write

    def write(self, batch: Telemetry) -> int:
        """Append a telemetry batch to the open recording; returns rows appended."""
        with self._lock:
            writer = self._writer
            if writer is None:
                return 0
            columns = batch.columns
            problem = self._time_problem(batch)
            if problem is not None:
                self.rejected_batches += 1
                if self.rejected_batches <= 5 or self.rejected_batches % 1000 == 0:
                    log.warning(
                        "telemetry batch rejected (%d so far): %s", self.rejected_batches, problem
                    )
                return 0
            missing = [c for c in TELEMETRY_COLUMNS if c not in columns]
            if missing and not set(missing) <= self.missing_columns:
                log.warning("telemetry lacks columns %s; recorded as NaN", missing)
                self.missing_columns.update(missing)
            for row in batch.rows:
                record = dict(zip(columns, row, strict=True))
                for name in missing:
                    record[name] = missing_value(name)
                for name in INTEGER_COLUMNS:
                    value = record.get(name)
                    if isinstance(value, float) and not math.isfinite(value):
                        record[name] = -1
                writer.append(record)
                t = record.get("t")
                if isinstance(t, float) and math.isfinite(t):
                    if self._t_last is not None:
                        self._interval = t - self._t_last
                    self._t_last = t
            self._last_write = time.monotonic()
            return len(batch.rows)

    def _time_problem(self, batch: Telemetry) -> str | None:
        """Why the batch's times do not continue the recording, or None if they do."""
        if "t" not in batch.columns:
            return "no t column"
        index = batch.columns.index("t")
        last = self._t_last
        for row in batch.rows:
            t = row[index]
            if not isinstance(t, float) or not math.isfinite(t):
                return f"t = {t!r} is not a finite number"
            if last is not None and t <= last:
                return f"t = {t!r} does not follow the last recorded t = {last!r}"
            last = t
        return None

    def close(self, extra_metadata: dict[str, Any]) -> RecordingResult:
        """Finalise the open recording to Parquet and add ``extra_metadata`` to it."""
        with self._lock:
            writer = self._writer
            if writer is None:
                raise RuntimeError("no recording is open")
            self._writer = None
            path = writer.finalize()
            rows = writer.rows_written
            t_last = self._t_last
        _add_metadata(path, {**extra_metadata, "rows": rows})
        return RecordingResult(path, rows, t_last)

    def recover_all(self) -> list[Path]:
        """Finalise every half-written stream under ``<data_dir>/telemetry``."""
        root = self.data_dir / "telemetry"
        recovered = []
        if not root.is_dir():
            return recovered
        for stream in sorted(root.rglob(f"*{STREAM_SUFFIX}")):
            try:
                path = recover(stream)
            except (ValueError, OSError) as error:
                log.error("could not recover %s: %s", stream, error)
                continue
            _add_metadata(path, {"ended_early": True, "end_state": "interrupted"})
            log.warning("recovered the half-written telemetry file %s", path)
            recovered.append(path)
        return recovered

    @staticmethod
    def describe(path: Path) -> tuple[int, float | None]:
        """(rows, last t [s]) of a Parquet telemetry file; (0, None) if it does not exist."""
        if not path.is_file():
            return 0, None
        table = pq.read_table(path, columns=["t"])
        if table.num_rows == 0:
            return 0, None
        return table.num_rows, float(table.column("t")[-1].as_py())


def _add_metadata(path: Path, extra: dict[str, Any]) -> None:
    """Merge ``extra`` into the file's steerlab metadata (rewrites the small file)."""
    table = pq.read_table(path)
    metadata = dict(table.schema.metadata or {})
    current = json.loads(metadata.get(METADATA_KEY, b"{}"))
    current.update(extra)
    metadata[METADATA_KEY] = json.dumps(current, sort_keys=True, allow_nan=False).encode()
    partial = path.with_name(path.name + ".partial")
    pq.write_table(table.replace_schema_metadata(metadata), partial, compression="zstd")
    os.replace(partial, path)  # atomic: a crash leaves the old file or the new one
