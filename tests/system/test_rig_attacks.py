"""Attacks on the rig network, as someone on the lab network would try them, and what the
rig and the server actually did about them (real processes, real zenoh, loopback only)."""

from __future__ import annotations

import signal
import threading
import time

import pytest
import zenoh
from system_harness import RigListener, free_port, steerlab, stop, wait_for

from backend.core.config import ZenohSettings
from controller.drive import DriveSpec
from controller.messages import GuidanceCommand, TrialCommand, VehicleState
from controller.safety import SafetyLimits
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TRIAL_COMMAND,
    UNNAMED_SENDER,
    VEHICLE_STATE,
    key,
    make_config,
)

pytestmark = pytest.mark.timeout(120)


def start_command(trial_id: str, duration: float) -> TrialCommand:
    return TrialCommand(
        "start",
        trial_id=trial_id,
        participant="P01",
        drive=DriveSpec(law="tlc", lane_width=3.0, kind="test", seed=3),
        duration=duration,
    )


def test_a_forged_25_newton_metre_torque_never_reaches_the_simulated_wheel(tmp_path):
    """No controller runs; a raw zenoh session answers every vehicle state with 25 N·m on
    `guidance/torque` (echoing its seq and t, so the sim takes it as fresh)."""
    rig = "clamp"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = steerlab(
        "sim", "--rig", rig, "--listen", endpoint, "--log-level", "WARNING",
        log=tmp_path / "sim.log",
    )  # fmt: skip
    settings = ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    answered = threading.Event()
    try:
        with zenoh.open(make_config(settings)) as session:
            listener = RigListener(session, rig)
            torque = session.declare_publisher(key(rig, GUIDANCE_TORQUE))

            def answer(sample) -> None:
                state = VehicleState.from_bytes(sample.payload)
                torque.put(GuidanceCommand(state.seq, state.t, 25.0, "tlc").to_bytes())
                answered.set()

            session.declare_subscriber(key(rig, VEHICLE_STATE), answer)
            wait_for(lambda: listener.health_values("sim"), 60, "the sim's health")
            session.put(key(rig, TRIAL_COMMAND), start_command("attack-1", 2.0).to_bytes())
            wait_for(
                lambda: (s := listener.status_of("attack-1")) and s.state == "finished",
                60,
                "the end of the attacked trial",
            )
            wait_for(
                lambda: listener.health_values("sim").get("clamped_torque_steps", 0) > 0,
                10,
                "the sim's count of clamped torques",
            )
            rows = listener.snapshot_rows()
            health = listener.health_values("sim")
    finally:
        stop(sim)
    assert answered.is_set()
    limit = SafetyLimits().max_torque
    applied = [row["guidance_torque"] for row in rows]
    assert len(applied) > 150  # 2 s at 100 Hz (a few may be lost on a busy machine)
    assert max(abs(t) for t in applied) <= limit
    assert sum(1 for t in applied if t == pytest.approx(limit)) > 100  # the attack did arrive
    assert health["clamped_torque_steps"] > 1000


def test_a_forged_status_or_telemetry_batch_with_a_wrong_token_changes_nothing(tmp_path):
    """The server (real SQLite, real Arrow stream and Parquet file) during a run whose start
    command carried the token "good": a forged end and forged rows, then the real ones."""
    import json as json_module

    from sqlalchemy import select
    from test_fault_fixes import _lab_with_running_run

    from backend.db import session_scope
    from backend.models import Alert, AuditEntry, TrialRun
    from controller.messages import Telemetry, TrialStatus
    from controller.telemetry_io import TELEMETRY_COLUMNS, read_telemetry

    lab, active = _lab_with_running_run(tmp_path)
    active.run_token = "good"

    def batch(t0: float, lateral: float, token: str | None) -> Telemetry:
        rows = []
        for i in range(10):
            row = {c: 0.0 for c in TELEMETRY_COLUMNS}
            row.update(t=t0 + 0.01 * i, lateral_offset=lateral, section="straight")
            rows.append(tuple(row[c] for c in TELEMETRY_COLUMNS))
        return Telemetry(tuple(TELEMETRY_COLUMNS), tuple(rows), token)

    senders = ("attacker-a", "attacker-b", "attacker-a", "attacker-a", UNNAMED_SENDER)
    tokens = ("forged", None, "forged", "forged", "forged")
    for forged_token, sender in zip(tokens, senders, strict=True):
        lab.on_status(TrialStatus("R1", "finished", t=4.6, run_token=forged_token), sender)
        lab.on_telemetry(batch(3.0, 99.0, forged_token), sender)
    lab._audit_refusals()
    assert not active.ending and lab._active is active  # the run goes on
    lab.on_telemetry(batch(3.0, 0.1, "good"))
    lab._audit_refusals()  # nothing new: no row for a quiet period
    with session_scope(lab.factory) as db:
        run = db.get(TrialRun, active.run_id)
        assert run.status == "running" and run.end_state is None
        refusals = db.scalars(select(AuditEntry).where(AuditEntry.action == "rig.refused")).all()
        counts = {
            (entry.target, entry.detail["sender"], entry.detail["count"]) for entry in refusals
        }
        alerts = db.scalars(select(Alert).where(Alert.kind == "rig_message_refused")).all()
    assert counts == {  # one row per key and sender, counted
        (name, sender, count)
        for name in ("trial/status", "telemetry")
        for sender, count in (("attacker-a", 3), ("attacker-b", 1), (UNNAMED_SENDER, 1))
    }
    assert len(alerts) == 2  # one per key and run, however many forgeries
    assert all("from attacker-a" in alert.message for alert in alerts)
    path = lab.recorder.close({"end_state": "finished"}).path
    frame, metadata = read_telemetry(path)
    assert len(frame) == 10 and (frame["lateral_offset"] == 0.1).all()
    assert "99" not in json_module.dumps(metadata)
    assert lab.live()["refused_messages"] == {
        f"{name} (wrong run token) from {sender}": count
        for name in ("telemetry", "trial/status")
        for sender, count in (("attacker-a", 3), ("attacker-b", 1), (UNNAMED_SENDER, 1))
    }


@pytest.mark.slow
@pytest.mark.timeout(300)  # most of it is the lab's start-up, slow on a loaded machine
def test_the_lab_behind_its_router_keeps_an_attacker_out(tmp_path):
    """`steerlab run --router tls/…` as a lab runs it (the router, the server, the sim and
    the controller as processes; the 3D view off), a guided drive started over HTTP, and an
    attacker on loopback. With no password, and with a wrong one, it cannot connect. With
    the viewer's valid credentials (the wrong role) it reads the run's token from the trial
    command and, for as long as the drive runs, publishes an e-stop and a trial of its own,
    25 N·m torques, a forged "finished" status and telemetry rows of 99 m, all with that
    token. Then the SQLite file, the Parquet file and the sim's health show none of it."""
    import sqlite3

    import httpx
    from server_harness import PASSWORD, Api
    from system_harness import guided_participant, rig_ready

    from controller.messages import Health, Telemetry, TrialStatus
    from controller.rig_security import role_files
    from controller.telemetry_io import TELEMETRY_COLUMNS, read_telemetry
    from controller.zenoh_session import TELEMETRY, TRIAL_STATUS, health_key

    data_dir, port = tmp_path / "data", free_port()
    router = f"tls/127.0.0.1:{free_port()}"
    env = {
        "STEERLAB_DATA_DIR": str(data_dir),
        "STEERLAB_ADMIN_PASSWORD": PASSWORD,
        "STEERLAB_VIEWER__ENABLED": "false",
    }
    lab = steerlab(
        "run", "--rig", "rig1", "--router", router, "--port", str(port), "--no-demo",
        env=env, log=tmp_path / "run.log",
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    credentials = data_dir / "zenoh"

    def attacker(role: str, directory, *, auth: bool = True) -> zenoh.Session:
        settings = ZenohSettings(
            mode="client", connect=[router], auth=auth, credentials_dir=directory
        )
        config = make_config(settings, node=role)
        config.insert_json5("connect/timeout_ms", "1000")
        return zenoh.open(config)

    def server_up() -> bool:
        try:
            return httpx.get(f"{url}/api/health", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    started = time.monotonic()
    try:
        try:  # the lab's start-up; its server runs at the background niceness
            wait_for(server_up, 200, "the server of steerlab run")
        except AssertionError as error:
            log = (tmp_path / "run.log").read_text(errors="replace")[-3000:]
            raise AssertionError(f"{error}; steerlab run's log ends:\n{log}") from None
        api = Api(url)
        wait_for(lambda: rig_ready(api), 60, "the rig's health through the router")
        up = time.monotonic() - started
        # No password (TLS with the lab's own certificates passes), then a wrong one.
        guessed = tmp_path / "guessed"
        (guessed / "viewer").mkdir(parents=True, mode=0o700)
        for path in role_files(credentials, "viewer").folder.iterdir():
            (guessed / "viewer" / path.name).write_bytes(path.read_bytes())
            (guessed / "viewer" / path.name).chmod(0o600)
        (guessed / "viewer" / "password").write_text("guessed-password\n")
        for directory, auth in ((credentials, False), (guessed, True)):
            with pytest.raises(zenoh.ZError):
                attacker("viewer", directory, auth=auth)

        study = api.ok("POST", "/api/studies", {"name": "attacked"})["id"]
        participant, step = guided_participant(api, study)
        trial_id = step["trial_id"]
        lock = threading.Lock()
        commands: list[TrialCommand] = []
        sim_health: dict = {}

        def on_command(sample):
            with lock:
                commands.append(TrialCommand.from_bytes(sample.payload))

        def on_health(sample):
            with lock:
                sim_health.update(Health.from_bytes(sample.payload).values)

        duration = 2.0
        attempts = 0
        with attacker("viewer", credentials) as session:  # valid, but the viewer's
            session.declare_subscriber(key("rig1", TRIAL_COMMAND), on_command)
            session.declare_subscriber(health_key("rig1", "sim"), on_health)
            torque = session.declare_publisher(key("rig1", GUIDANCE_TORQUE))

            def answer(sample) -> None:  # 25 N·m as the answer to every state, as fresh
                state = VehicleState.from_bytes(sample.payload)
                torque.put(GuidanceCommand(state.seq, state.t, 25.0, "tlc").to_bytes())

            session.declare_subscriber(key("rig1", VEHICLE_STATE), answer)
            # The sim's health through the router: the attacker's subscriptions are in place.
            wait_for(lambda: sim_health, 30, "the sim's health, as the viewer may read it")
            run = api.ok("POST", f"/api/trials/{trial_id}/start", {"duration": duration})
            rig_trial = run["rig_trial_id"]
            wait_for(lambda: commands, 20, "the trial command, as the viewer may read it")
            token = commands[-1].drive.run_token
            assert token  # the viewer reads it: only the access rules keep it harmless
            forged_rows = []
            for i in range(10):
                row = {c: 0.0 for c in TELEMETRY_COLUMNS}
                row.update(t=1.0 + 0.01 * i, lateral_offset=99.0, section="straight")
                forged_rows.append(tuple(row[c] for c in TELEMETRY_COLUMNS))
            forged = {
                TRIAL_STATUS: TrialStatus(rig_trial, "finished", t=1.0, run_token=token).to_bytes(),
                TELEMETRY: Telemetry(
                    tuple(TELEMETRY_COLUMNS), tuple(forged_rows), token
                ).to_bytes(),
                TRIAL_COMMAND: TrialCommand("estop").to_bytes(),
            }
            own_trial = start_command("attacker-1", 30.0).to_bytes()
            deadline = time.monotonic() + duration + 20
            while attempts < 2000 and time.monotonic() < deadline:  # bounded: count and time
                for name, payload in forged.items():
                    session.put(key("rig1", name), payload)
                if attempts % 50 == 0:
                    session.put(key("rig1", TRIAL_COMMAND), own_trial)
                attempts += 1
                ended = api.ok("GET", f"/api/trials/{trial_id}/runs")[-1]
                if ended["status"] not in ("starting", "running"):
                    break
                time.sleep(0.01)
            with lock:
                clamped = sim_health.get("clamped_torque_steps")
        attacked = time.monotonic() - started - up
        assert attempts > 10  # the attack went on during the drive
        assert (ended["status"], ended["end_state"]) == ("finished", "finished"), ended
        assert clamped == 0  # no forged torque reached the sim at all
        frame, metadata = read_telemetry(data_dir / ended["telemetry_path"])
        assert len(frame) == ended["rows"] >= 0.9 * duration * 100  # the whole drive is there
        assert frame["t"].max() > duration - 0.1
        assert frame["lateral_offset"].abs().max() < 2.0  # none of the 99 m rows
        assert frame["guidance_torque"].abs().max() <= SafetyLimits().max_torque
        assert frame["guidance_torque"].abs().max() > 0  # a guided drive, and guidance came
        assert metadata["participant"] == participant["code"]
        live = api.ok("GET", "/api/rig/live")
        assert live["refused_messages"] == {}  # the router dropped it all before the server
        assert (live["status"] or {}).get("trial_id") != "attacker-1"
    finally:
        stop(lab, signal.SIGINT, timeout=30)
    with sqlite3.connect(data_dir / "steerlab.sqlite") as db:
        runs = db.execute("SELECT rig_trial_id, status FROM trial_runs").fetchall()
        refusals = db.execute("SELECT count(*) FROM audit_log WHERE action = 'rig.refused'")
        alerts = db.execute("SELECT kind FROM alerts").fetchall()
        assert runs == [(rig_trial, "finished")]
        assert refusals.fetchone()[0] == 0
        assert ("rig_message_refused",) not in alerts
    print(
        f"\nmeasured (lab behind its router): up in {up:.1f} s, "
        f"the attacks during the drive {attacked:.1f} s"
    )
