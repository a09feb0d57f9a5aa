"""`controller.rig_trace`: off without its variable; rows into preallocated tables, the
interpreter's collections through `gc.callbacks`, and one `.npz` per node at the end."""

from __future__ import annotations

import gc

import numpy as np

from controller.rig_trace import TRACE_STATE, TRACE_VARIABLE, RigTrace, Table, rig_trace


def test_off_without_the_variable(monkeypatch):
    monkeypatch.delenv(TRACE_VARIABLE, raising=False)
    assert rig_trace("sim", state=TRACE_STATE) is None


def test_a_table_keeps_its_rows_and_ignores_those_past_capacity():
    table = Table(("seq", "t"), capacity=3)
    for seq in range(5):
        table.add(seq, seq / 10)
    assert table.rows == 3
    np.testing.assert_array_equal(table.data[: table.rows], [[0, 0.0], [1, 0.1], [2, 0.2]])


def test_the_trace_records_collections_and_writes_its_tables(tmp_path, monkeypatch):
    monkeypatch.setenv(TRACE_VARIABLE, str(tmp_path / "trace"))
    trace = rig_trace("controller", state=TRACE_STATE)
    assert isinstance(trace, RigTrace)
    try:
        trace.state.add(7, 1.0, 1.5)
        gc.collect(1)
        gc.collect()
    finally:
        path = trace.save()
    assert trace._on_collection not in gc.callbacks  # saving ends the tracing
    assert path.parent == tmp_path / "trace" and path.name.startswith("controller-")
    with np.load(path) as saved:
        np.testing.assert_array_equal(saved["state"], [[7, 1.0, 1.5]])
        assert tuple(saved["state_columns"]) == TRACE_STATE
        generations, starts, ends = saved["gc"][-2:].T
        np.testing.assert_array_equal(generations, [1, 2])
        assert (ends >= starts).all()
