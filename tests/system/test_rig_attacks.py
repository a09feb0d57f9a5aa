"""Attacks on the rig network, as someone on the lab network would try them, and what the
rig and the server actually did about them (real processes, real zenoh, loopback only)."""

from __future__ import annotations

import threading

import pytest
import zenoh
from system_harness import RigListener, free_port, steerlab, stop, wait_for

from backend.core.config import ZenohSettings
from controller.messages import GuidanceCommand, TrialCommand, VehicleState
from controller.safety import SafetyLimits
from controller.zenoh_session import GUIDANCE_TORQUE, TRIAL_COMMAND, VEHICLE_STATE, key, make_config

pytestmark = pytest.mark.timeout(120)


def start_command(trial_id: str, duration: float, **fields) -> TrialCommand:
    return TrialCommand(
        "start",
        trial_id=trial_id,
        participant="P01",
        condition="TLC",
        lane_width=3.0,
        kind="test",
        seed=3,
        duration=duration,
        **fields,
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
                torque.put(GuidanceCommand(state.seq, state.t, 25.0, "TLC").to_bytes())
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
