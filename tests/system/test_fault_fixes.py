"""Fast, focused checks of the fixes the fault tests led to (one per failure path):

- the recorder refuses telemetry batches whose times cannot continue the recording;
- the live readout stays strict JSON when a health report carries NaN/inf at any depth;
- a lost rig node raises an alert and marks the run (a lost sim ends it at once);
- an id beyond SQLite's 64-bit integers gets a 422 with a reason, not a 500;
- `steerlab run --connect` hands the endpoints to the backend as well as to the nodes.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from system_harness import wait_for

from backend.commands import run as run_command
from backend.core.config import ServerSettings, Settings
from backend.db import make_engine, make_session_factory, session_scope, upgrade_database
from backend.lab import Lab
from backend.main import create_app
from backend.models import Alert, Participant, ParticipantSession, Study, Trial, TrialRun
from backend.recorder import Recorder
from backend.run_monitor import NODE_TIMEOUT, RunMonitor
from controller.messages import Health, Telemetry, TrialStatus
from controller.telemetry_io import TELEMETRY_COLUMNS, read_telemetry

PASSWORD = "fault-fixes-password"


def _batch(t0: float, n: int, columns=TELEMETRY_COLUMNS) -> Telemetry:
    rows = tuple(
        tuple(
            t0 + i * 0.01 if c == "t" else ("curve" if c == "section" else float(i))
            for c in columns
        )
        for i in range(n)
    )
    return Telemetry(columns, rows)


def test_recorder_rejects_batches_that_cannot_continue_the_recording(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path)
    recorder.open("telemetry/P01/trial01", {"participant": "P01"})
    assert recorder.write(_batch(0.0, 10)) == 10
    no_t = Telemetry(("s", "speed"), ((1.0, 2.0),))
    assert recorder.write(no_t) == 0
    assert recorder.write(_batch(math.nan, 3)) == 0
    assert recorder.write(_batch(0.05, 10)) == 0  # overlaps what is recorded
    assert recorder.write(_batch(-1.0, 10)) == 0
    repeats_itself = Telemetry(TELEMETRY_COLUMNS, (*_batch(0.1, 2).rows, *_batch(0.1, 1).rows))
    assert recorder.write(repeats_itself) == 0  # rejected whole, not in part
    assert recorder.rejected_batches == 5
    assert recorder.write(_batch(0.1, 10)) == 10
    result = recorder.close({"end_state": "finished"})
    frame, _ = read_telemetry(result.path)
    assert result.rows == len(frame) == 20
    assert np.allclose(frame["t"].to_numpy(), np.arange(20) * 0.01)


def _factory(tmp_path: Path):
    engine = make_engine(f"sqlite:///{tmp_path / 'lab.sqlite'}")
    upgrade_database(engine)
    return make_session_factory(engine)


def test_live_readout_is_strict_json_despite_nan_in_health(tmp_path: Path) -> None:
    lab = Lab(Settings(data_dir=tmp_path), _factory(tmp_path), connect_rig=False)
    payload = (
        b'{"type":"Health","v":1,"node":"intruder","t":NaN,'
        b'"values":{"x":Infinity,"nested":{"y":NaN},"list":[NaN,1.5]}}'
    )
    lab.on_health(Health.from_bytes(payload))
    live = json.loads(json.dumps(lab.live(), allow_nan=False))
    entry = live["health"]["intruder"]
    assert entry["t"] is None
    assert entry["values"] == {"x": None, "nested": {"y": None}, "list": [None, 1.5]}


def _lab_with_running_run(tmp_path: Path) -> tuple[Lab, RunMonitor]:
    from protocols import load_protocol

    factory = _factory(tmp_path)
    protocol = load_protocol("oudshoorn2018")
    with session_scope(factory) as db:
        study = Study(
            name="s",
            protocol_name=protocol.name,
            protocol_snapshot=protocol.model_dump(mode="json"),
            created_by="admin",
        )
        participant = Participant(study=study, code="P01", sequence_index=0)
        ps = ParticipantSession(participant=participant, step=2)
        trial = Trial(
            session=ps,
            index=0,
            block=0,
            condition="REF",
            kind="training",
            lane_width=3.0,
            status="running",
        )
        run = TrialRun(
            trial=trial,
            rig_trial_id="R1",
            rig="rig1",
            seed=1,
            duration=9.0,
            status="running",
            started_by="test",
        )
        db.add_all([study, participant, ps, trial, run])
        db.flush()
        ids = (run.id, ps.id)
    lab = Lab(Settings(data_dir=tmp_path), factory, connect_rig=False)
    lab.recorder.open("telemetry/P01/r1", {"participant": "P01"})
    started = time.monotonic() - NODE_TIMEOUT - 1.0
    active = RunMonitor(ids[0], "R1", ids[1], started, confirmed=True)
    lab._active = active
    lab.on_status(TrialStatus("R1", "running", t=2.5))
    return lab, active


def test_lost_controller_alerts_and_marks_the_run(tmp_path: Path) -> None:
    lab, active = _lab_with_running_run(tmp_path)
    active.guided = True
    lab.health["sim"] = (Health("sim", 5.0, {}), time.monotonic())  # the sim still reports
    lab._check_nodes()
    assert set(active.lost) == {"controller"} and not active.ending
    with session_scope(lab.factory) as db:
        kinds = [a.kind for a in db.query(Alert)]
    assert kinds == ["controller_lost"]
    lab._check_nodes()  # once per run
    lab.settings.server.trial_grace = 0.0
    finished = TrialStatus("R1", "finished", t=9.0, message="duration 9 s", unguided_time=6.5)
    lab.on_status(finished)
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert (run.status, run.end_state) == ("ended_early", "controller_lost")
        assert "t = 2.5 s" in run.end_message
        assert sorted(a.kind for a in db.query(Alert)) == ["controller_lost", "trial_ended_early"]


def test_controller_lost_too_late_for_the_health_timeout_still_marks_the_run(
    tmp_path: Path,
) -> None:
    # The controller dies in the last second: its health is still fresh at the end, but
    # the sim's final status says how long the guided drive went without guidance.
    lab, active = _lab_with_running_run(tmp_path)
    active.guided = True
    now = time.monotonic()
    lab.health["sim"] = (Health("sim", 5.0, {}), now)
    lab.health["controller"] = (Health("controller", 5.0, {}), now)
    lab._check_nodes()
    assert not active.lost
    lab.settings.server.trial_grace = 0.0
    lab.on_status(TrialStatus("R1", "finished", t=9.0, message="done", unguided_time=1.8))
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert (run.status, run.end_state) == ("ended_early", "controller_lost")
        assert "1.80 s of the drive had no guidance torque" in run.end_message


def test_a_short_unguided_start_is_not_a_lost_controller(tmp_path: Path) -> None:
    lab, active = _lab_with_running_run(tmp_path)
    active.guided = True
    now = time.monotonic()
    lab.health["sim"] = (Health("sim", 5.0, {}), now)
    lab.health["controller"] = (Health("controller", 5.0, {}), now)
    lab.settings.server.trial_grace = 0.0
    lab.on_status(TrialStatus("R1", "finished", t=9.0, unguided_time=0.002))
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        assert db.get(TrialRun, active.run_id).status == "finished"


def test_a_guided_drive_forced_to_zero_is_never_completed(tmp_path: Path) -> None:
    # The controller answered every state, but its safety layer held the torque at zero
    # (a latched e-stop): a distinct outcome, ended early, and the live alarm said so.
    lab, active = _lab_with_running_run(tmp_path)
    active.guided = True
    now = time.monotonic()
    lab.health["sim"] = (Health("sim", 5.0, {}), now)
    lab.health["controller"] = (Health("controller", 5.0, {"estop": True}), now)
    lab.on_status(TrialStatus("R1", "running", t=3.0, forced_zero_time=3.0))
    lab.on_status(TrialStatus("R1", "running", t=3.5, forced_zero_time=3.5))
    alarm = lab.live()["guidance_alarm"]
    assert alarm["cause"] == "safety" and "press Stop" in alarm["message"]
    assert "controller node reports an emergency stop" in lab.live()["start_blocked"]
    lab.settings.server.trial_grace = 0.0
    lab.on_status(TrialStatus("R1", "finished", t=9.0, forced_zero_time=9.0))
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert (run.status, run.end_state) == ("ended_early", "guidance_zeroed")
        assert "9.00 s" in run.end_message
        assert run.trial.status == "ended_early"
    assert lab.live()["guidance_alarm"] is None  # no drive, no alarm


def test_a_manual_drive_under_an_estop_stands(tmp_path: Path) -> None:
    lab, active = _lab_with_running_run(tmp_path)  # guided is False: a MAN drive
    lab.settings.server.trial_grace = 0.0
    lab.on_status(TrialStatus("R1", "running", t=3.0, forced_zero_time=3.0))
    lab.on_status(TrialStatus("R1", "running", t=3.5, forced_zero_time=3.5))
    assert lab.live()["guidance_alarm"] is None
    lab.on_status(TrialStatus("R1", "finished", t=9.0, forced_zero_time=9.0))
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        assert db.get(TrialRun, active.run_id).status == "finished"


def test_a_stale_estop_report_of_a_lost_node_does_not_block(tmp_path: Path) -> None:
    lab = Lab(Settings(data_dir=tmp_path), _factory(tmp_path), connect_rig=False)
    old = time.monotonic() - NODE_TIMEOUT - 1.0
    lab.health["controller"] = (Health("controller", 5.0, {"estop": True}), old)
    assert lab.start_blocker() is None
    lab.health["controller"] = (Health("controller", 6.0, {"estop": True}), time.monotonic())
    assert "press Reset rig" in lab.start_blocker()


def test_lost_sim_ends_the_run_at_once(tmp_path: Path) -> None:
    lab, active = _lab_with_running_run(tmp_path)
    lab.health["controller"] = (Health("controller", 5.0, {}), time.monotonic())
    lab._check_nodes()
    assert lab.active_run_id() is None
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert (run.status, run.end_state) == ("ended_early", "sim_lost")
        assert run.trial.status == "ended_early"
        assert {a.kind for a in db.query(Alert)} == {"sim_lost", "trial_ended_early"}


def test_out_of_range_id_is_a_422_with_a_reason(tmp_path: Path) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", admin_password=PASSWORD, server=ServerSettings(rig_link=False)
    )
    with TestClient(create_app(settings)) as client:
        login = client.post("/api/auth/login", json={"username": "admin", "password": PASSWORD})
        csrf = login.json()["csrf_token"]
        for method, path in (
            ("GET", "/api/sessions/99999999999999999999"),
            ("GET", "/api/studies/18446744073709551616/participants"),
            ("POST", "/api/alerts/99999999999999999999/ack"),
        ):
            response = client.request(method, path, headers={"X-CSRF-Token": csrf})
            assert response.status_code == 422, (path, response.text)
            assert "out of range" in response.json()["detail"]


def test_run_hands_the_zenoh_endpoints_to_the_backend_too() -> None:
    parser = argparse.ArgumentParser()
    run_command.add_arguments(parser)
    args = parser.parse_args(["--connect", "tcp/10.0.0.2:7447", "--no-demo"])
    specs = {s.name: s for s in run_command.build_services(args, Settings(), "pw")}
    for name in ("backend", "sim", "controller"):
        argv = list(specs[name].argv)
        assert argv[argv.index("--connect") + 1] == "tcp/10.0.0.2:7447", name
        assert argv[argv.index("--rig") + 1] == "rig1", name


def test_a_run_ends_once_its_recording_reaches_the_final_status(tmp_path: Path) -> None:
    # A server short of CPU works off its telemetry after the final status (they come on
    # different threads): the run waits for the rows still coming and records all of them.
    lab, active = _lab_with_running_run(tmp_path)
    lab.settings.server.trial_grace = 0.0
    lab.on_telemetry(_batch(0.0, 500))  # t 0 .. 4.99
    lab.on_status(TrialStatus("R1", "finished", t=9.0))
    for start in range(500, 900, 100):  # the rest, late, while the run is ending
        time.sleep(0.15)
        assert lab.active_run_id() == active.run_id
        lab.on_telemetry(_batch(start * 0.01, 100))  # the last row at 8.99 s
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert (run.status, run.rows) == ("finished", 900)
        assert math.isclose(run.health["counters"]["missing_end_s"], 0.01)
        assert "missing_end_s" not in {p["counter"] for p in run.health["problems"]}
    frame, _ = read_telemetry(tmp_path / run.telemetry_path)
    assert np.allclose(frame["t"].to_numpy(), np.arange(900) * 0.01)


def test_a_recording_that_stops_short_is_marked_in_the_runs_health(
    tmp_path: Path, monkeypatch
) -> None:
    import backend.lab as lab_module

    monkeypatch.setattr(lab_module, "TELEMETRY_STALLED", 0.5)
    lab, active = _lab_with_running_run(tmp_path)
    lab.settings.server.trial_grace = 0.0
    lab.on_telemetry(_batch(0.0, 500))
    lab.on_status(TrialStatus("R1", "finished", t=9.0))  # rows after 4.99 s never come
    wait_for(lambda: lab.active_run_id() is None, 5, "the run to end", period=0.01)
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert run.rows == 500
        assert math.isclose(run.health["counters"]["missing_end_s"], 4.01)
        problems = {p["counter"]: p for p in run.health["problems"]}
        assert problems["missing_end_s"]["level"] == "bad"
