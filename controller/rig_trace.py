"""Per-message timestamps of a rig node, for finding where a late answer waited.

Off unless `STEERLAB_RIG_TRACE` names a folder (`benchmarks/bench_rig.py` sets it for the
lab it runs). Then a node records, per message on its hot path, a few monotonic times
(`time.perf_counter`, one clock for every process of the machine) into preallocated
arrays, and each of the interpreter's garbage collections (its generation, start and end)
through `gc.callbacks`; at exit it writes `<folder>/<node>-<pid>.npz`. Recording a row is
a store into a numpy array: no allocation that the garbage collector tracks.

The sim records per step (`step`: seq, deadline, woke, published) and per torque it takes
(`torque`: seq, received); the controller and the bench's bare echo per state
(`state`: seq, received, answered).
"""

from __future__ import annotations

import gc
import os
import time
from pathlib import Path

TRACE_VARIABLE = "STEERLAB_RIG_TRACE"
"""Environment variable naming the folder a traced node writes its file to."""

TRACE_STEP = ("seq", "deadline", "woke", "published")
"""The sim's per step: when it was due, when its wait ended, when its state went out [s]."""
TRACE_TORQUE = ("seq", "received")
"""The sim's per torque it takes: the state it answers, when it came [s]."""
TRACE_STATE = ("seq", "received", "answered")
"""The controller's (and the bare echo's) per state: when it came, when its answer went out
[s]."""

CAPACITY = 1 << 21
"""Rows kept per table (about 35 minutes at 1 kHz); later rows are not recorded."""


class Table:
    """Rows of floats with named columns, preallocated; `add` ignores rows past capacity."""

    def __init__(self, columns: tuple[str, ...], capacity: int = CAPACITY) -> None:
        import numpy as np  # only when tracing: the bare echo does not load it otherwise

        self.columns = columns
        self.data = np.empty((capacity, len(columns)))  # pages taken as rows come
        self.rows = 0

    def add(self, *values: float) -> None:
        if self.rows < len(self.data):
            self.data[self.rows] = values
            self.rows += 1


class RigTrace:
    """A node's tables and its garbage collections; `save` writes them."""

    def __init__(self, node: str, folder: Path, **tables: tuple[str, ...]) -> None:
        self.node, self.folder = node, folder
        self.tables = {name: Table(columns) for name, columns in tables.items()}
        self.collections = Table(("generation", "start", "end"), capacity=1 << 16)
        self._started = 0.0
        gc.callbacks.append(self._on_collection)

    def __getattr__(self, name: str) -> Table:
        try:
            return self.__dict__["tables"][name]
        except KeyError:
            raise AttributeError(name) from None

    def _on_collection(self, phase: str, info: dict) -> None:
        now = time.perf_counter()
        if phase == "start":
            self._started = now
        else:
            self.collections.add(info["generation"], self._started, now)

    def save(self) -> Path:
        """Write `<folder>/<node>-<pid>.npz` (every table's recorded rows); stop tracing."""
        import numpy as np

        if self._on_collection in gc.callbacks:
            gc.callbacks.remove(self._on_collection)
        path = self.folder / f"{self.node}-{os.getpid()}.npz"
        tables = {"gc": self.collections, **self.tables}
        arrays = {name: table.data[: table.rows] for name, table in tables.items()}
        columns = {f"{name}_columns": np.array(table.columns) for name, table in tables.items()}
        np.savez(path, **arrays, **columns)
        return path


def rig_trace(node: str, **tables: tuple[str, ...]) -> RigTrace | None:
    """The node's trace when `STEERLAB_RIG_TRACE` is set, else None."""
    folder = os.environ.get(TRACE_VARIABLE)
    if not folder:
        return None
    Path(folder).mkdir(parents=True, exist_ok=True)
    return RigTrace(node, Path(folder), **tables)
