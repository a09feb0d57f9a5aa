"""Telemetry files: one Parquet file per trial at 100 Hz, with the trial's metadata inside.

The columns are the architecture's telemetry table plus ``steering_wheel_rate``,
``safety_flags`` and ``section`` (:data:`TELEMETRY_COLUMNS`, units in :data:`TELEMETRY_UNITS`).
``safety_flags`` is the `controller.messages.GuidanceFlags` bit field of every guidance torque
the sim applied since the previous row (OR-ed), plus ``STALE_TORQUE`` for steps it applied
none: what the safety layer did to the guidance, row by row (0 in the in-silico study,
which has no rig safety layer). The trial
metadata (participant, condition, lane width, kind, protocol, seed, vehicle width, software
version, ...) is stored as JSON under the key ``steerlab`` of the file's key-value metadata.

- :func:`write_telemetry` / :func:`read_telemetry`: a whole trial at once (the in-silico
  study, exports).
- :class:`TelemetryStreamWriter`: appends rows while a trial runs (the backend recorder).
  Rows go to an Arrow IPC stream next to the target (``<file>.parquet.arrows``), flushed
  batch by batch, so a crash loses at most the last batch; :meth:`finalize` turns the
  stream into the Parquet file, and :func:`recover` does the same for a half-written
  stream left behind by a crash.

Files are deterministic: the same frame and metadata give byte-identical files.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.ipc as ipc
import pyarrow.parquet as pq

METADATA_KEY = b"steerlab"
"""Key of the file metadata that holds the trial metadata as JSON."""

STREAM_SUFFIX = ".arrows"
"""Suffix added to the Parquet path for the Arrow IPC stream of a running trial."""

TELEMETRY_UNITS: dict[str, str] = {
    "t": "s",
    "s": "m",
    "x": "m",
    "y": "m",
    "yaw": "rad",
    "lateral_offset": "m",
    "heading_error": "rad",
    "course_error": "rad",
    "lateral_velocity": "m/s",
    "speed": "m/s",
    "yaw_rate": "rad/s",
    "road_curvature": "1/m",
    "lane_width": "m",
    "steering_wheel_angle": "rad",
    "steering_wheel_rate": "rad/s",
    "driver_torque": "N·m",
    "guidance_torque": "N·m",
    "safety_flags": "-",
    "tlc": "s",
    "segment": "-",
    "section": "-",
}
"""Unit of every telemetry column (SI; angles and torques + counter-clockwise).

``heading_error`` is the body heading − road tangent; ``course_error`` the direction in
which the front-axle centre travels − road tangent (what TLC and guidance use);
``lateral_velocity`` is v_y of the centre of gravity; ``speed`` the forward speed u.
Files written before ``course_error`` existed lack the two columns:
:func:`read_telemetry` reads them as they are (see ``backend.analysis.measures``)."""

TELEMETRY_COLUMNS: tuple[str, ...] = tuple(TELEMETRY_UNITS)
"""All telemetry columns in file order."""

TELEMETRY_NUMERIC_COLUMNS: tuple[str, ...] = tuple(c for c in TELEMETRY_COLUMNS if c != "section")
"""The numeric columns, in order: a binary telemetry row (``controller.messages``) is a
tuple of these (``segment`` last); ``segment`` and ``safety_flags`` are integers, every
other one a float64."""

INTEGER_COLUMNS: tuple[str, ...] = ("safety_flags", "segment")
"""The int32 columns of a telemetry file."""

SCHEMA = pa.schema(
    [
        pa.field(
            name,
            pa.int32()
            if name in INTEGER_COLUMNS
            else pa.string()
            if name == "section"
            else pa.float64(),
            nullable=False,
        )
        for name in TELEMETRY_COLUMNS
    ]
)
"""Arrow schema of a telemetry file (without the metadata)."""


def _schema_with(metadata: Mapping) -> pa.Schema:
    if not isinstance(metadata, Mapping):
        raise ValueError(f"metadata must be a mapping, got {type(metadata).__name__}")
    try:
        text = json.dumps(dict(metadata), sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"metadata must be JSON-serialisable without NaN: {exc}") from exc
    return SCHEMA.with_metadata({METADATA_KEY: text.encode("utf-8")})


def _table_from_frame(frame: pd.DataFrame, schema: pa.Schema) -> pa.Table:
    missing = [c for c in TELEMETRY_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"telemetry frame lacks columns {missing}")
    arrays = []
    for field in SCHEMA:
        values = frame[field.name]
        if field.name == "section":
            arrays.append(pa.array(values.astype(str).tolist(), type=pa.string()))
        elif field.name in INTEGER_COLUMNS:
            arrays.append(pa.array(np.asarray(values, dtype=np.int32), type=pa.int32()))
        else:
            arrays.append(pa.array(np.asarray(values, dtype=np.float64), type=pa.float64()))
    return pa.Table.from_arrays(arrays, schema=schema)


def write_telemetry(path: str | Path, frame: pd.DataFrame, metadata: Mapping) -> Path:
    """Write one trial's telemetry ``frame`` (every :data:`TELEMETRY_COLUMNS` entry) to Parquet.

    ``metadata`` (JSON-serialisable) goes into the file under :data:`METADATA_KEY`.
    Extra columns of ``frame`` are ignored. Returns the path.
    """
    path = Path(path)
    table = _table_from_frame(frame, _schema_with(metadata))
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="zstd")
    return path


def read_metadata(path: str | Path) -> dict:
    """The trial metadata of a telemetry file without reading its rows."""
    schema = pq.read_schema(path)
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise ValueError(f"{path} has no steerlab metadata (key {METADATA_KEY.decode()!r})")
    return json.loads(raw)


def read_telemetry(path: str | Path) -> tuple[pd.DataFrame, dict]:
    """``(frame, metadata)`` of a telemetry file written by this module."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no telemetry file at {path}")
    table = pq.read_table(path)
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise ValueError(f"{path} has no steerlab metadata (key {METADATA_KEY.decode()!r})")
    frame = table.replace_schema_metadata(None).to_pandas()
    return frame, json.loads(raw)


class TelemetryStreamWriter:
    """Append telemetry rows during a trial; :meth:`finalize` makes the Parquet file.

    ``path`` is the Parquet file to produce; rows are streamed to ``path + ".arrows"``.
    ``sections`` names the section of each segment index (e.g. from the road) and fills the
    ``section`` column of rows given as numeric tuples. Use as a context manager: a clean
    exit finalizes, an exception leaves the stream for :func:`recover`.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping,
        *,
        sections: Sequence[str] | None = None,
        batch_rows: int = 100,
    ) -> None:
        if batch_rows < 1:
            raise ValueError(f"batch_rows must be >= 1, got {batch_rows}")
        self.path = Path(path)
        self.stream_path = self.path.with_name(self.path.name + STREAM_SUFFIX)
        self._schema = _schema_with(metadata)
        self._sections = tuple(sections) if sections is not None else None
        self._batch_rows = batch_rows
        self._pending: list[tuple] = []
        self.rows_written = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._sink = pa.OSFile(str(self.stream_path), "wb")
        self._writer = ipc.new_stream(self._sink, self._schema)
        self._closed = False

    def append(self, row: Mapping | Sequence) -> None:
        """Add one row: a mapping with every column, or a tuple of the numeric columns."""
        if self._closed:
            raise ValueError("telemetry stream already finalized or closed")
        if isinstance(row, Mapping):
            try:
                values = tuple(row[c] for c in TELEMETRY_COLUMNS)
            except KeyError as exc:
                raise ValueError(f"telemetry row lacks column {exc.args[0]!r}") from exc
        else:
            numeric = tuple(row)
            if len(numeric) != len(TELEMETRY_NUMERIC_COLUMNS):
                raise ValueError(
                    f"a numeric telemetry row has {len(TELEMETRY_NUMERIC_COLUMNS)} "
                    f"values, got {len(numeric)}"
                )
            segment = int(numeric[-1])
            section = ""
            if self._sections is not None and 0 <= segment < len(self._sections):
                section = self._sections[segment]
            values = (*numeric, section)
        self._pending.append(values)
        if len(self._pending) >= self._batch_rows:
            self.flush()

    def extend(self, rows: Iterable[Mapping | Sequence]) -> None:
        for row in rows:
            self.append(row)

    def flush(self) -> None:
        """Write the pending rows as one record batch and push it to disk."""
        if not self._pending:
            return
        columns = list(zip(*self._pending, strict=True))
        arrays = []
        for field, values in zip(SCHEMA, columns, strict=True):
            if field.name == "section":
                arrays.append(pa.array([str(v) for v in values], type=pa.string()))
            elif field.name in INTEGER_COLUMNS:
                arrays.append(pa.array([int(v) for v in values], type=pa.int32()))
            else:
                arrays.append(pa.array([float(v) for v in values], type=pa.float64()))
        self._writer.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self._schema))
        self._sink.flush()
        self.rows_written += len(self._pending)
        self._pending.clear()

    def close(self) -> None:
        """Flush and close the stream without making the Parquet file."""
        if self._closed:
            return
        self.flush()
        self._writer.close()
        self._sink.close()
        self._closed = True

    def finalize(self) -> Path:
        """Close the stream, write the Parquet file, delete the stream; returns the path."""
        self.close()
        return _stream_to_parquet(self.stream_path, self.path, recovered=False)

    def __enter__(self) -> TelemetryStreamWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finalize()
        else:
            self.close()


def _read_stream(stream_path: Path) -> tuple[pa.Schema, list[pa.RecordBatch]]:
    """Schema and every complete batch of a (possibly truncated) Arrow IPC stream."""
    batches = []
    with pa.OSFile(str(stream_path), "rb") as source:
        try:
            reader = ipc.open_stream(source)
        except pa.ArrowInvalid as exc:
            raise ValueError(f"{stream_path} holds no readable telemetry stream: {exc}") from exc
        schema = reader.schema
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):
                break  # a half-written last batch: keep what came before
    return schema, batches


def _stream_to_parquet(stream_path: Path, path: Path, *, recovered: bool) -> Path:
    schema, batches = _read_stream(stream_path)
    if recovered:
        metadata = json.loads((schema.metadata or {}).get(METADATA_KEY, b"{}"))
        metadata["recovered"] = True
        schema = _schema_with(metadata)
        batches = [b.replace_schema_metadata(schema.metadata) for b in batches]
    table = pa.Table.from_batches(batches, schema=schema)
    pq.write_table(table, path, compression="zstd")
    stream_path.unlink()
    return path


def recover(path: str | Path) -> Path:
    """Turn the stream a crashed trial left behind into its Parquet file.

    ``path`` is the Parquet target or the ``.arrows`` stream itself. Every complete batch
    is kept; the metadata gains ``"recovered": true``. Returns the Parquet path.
    """
    path = Path(path)
    if path.name.endswith(STREAM_SUFFIX):
        stream_path, target = path, path.with_name(path.name[: -len(STREAM_SUFFIX)])
    else:
        stream_path, target = path.with_name(path.name + STREAM_SUFFIX), path
    if not stream_path.is_file():
        raise ValueError(f"no telemetry stream at {stream_path}")
    return _stream_to_parquet(stream_path, target, recovered=True)
