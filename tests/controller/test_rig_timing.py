"""Every state answered: `steerlab sim` and `steerlab controller` as processes, 10 s at 1 kHz.

On this (shared, busy) machine with the normal scheduler. Not a latency test: an answer
may come late (the benchmark, `benchmarks/bench_rig.py`, measures how late); what must not
happen is a state that never reaches the controller or whose answer never reaches the
sim. The sim's own accounting (`health/sim`: unanswered states minus answers that came
after the verdict) and the controller's (`states`, `answers`, seq gaps) must both say so,
and so must their traces (`controller.rig_trace`), which also show that neither process
ran a full garbage collection during the drive (start-up garbage is frozen and the hot
paths keep nothing the collector tracks).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from system_harness import free_port, wait_for

from backend.core.config import ZenohSettings
from controller.drive import DriveSpec
from controller.messages import Health, TrialCommand, TrialStatus
from controller.rig_trace import TRACE_VARIABLE
from controller.zenoh_session import TRIAL_COMMAND, TRIAL_STATUS, health_key, key, make_config

pytestmark = pytest.mark.timeout(300)

STEERLAB = [sys.executable, "-c", "from backend.cli import main; main()"]
RIG = "timingtest"
SECONDS = 10.0


def test_every_state_of_a_10_s_drive_at_1_khz_is_answered(tmp_path):
    sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
    controller_endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--rig", RIG, "--log-level", "WARNING"]
    trace = tmp_path / "trace"
    processes = [
        subprocess.Popen(
            [*STEERLAB, name, *common, "--listen", listen, "--connect", connect],
            stdout=open(tmp_path / f"{name}.log", "wb"),  # noqa: SIM115
            stderr=subprocess.STDOUT,
            env={**os.environ, TRACE_VARIABLE: str(trace)},
        )
        for name, listen, connect in (
            ("controller", controller_endpoint, sim_endpoint),
            ("sim", sim_endpoint, controller_endpoint),
        )
    ]
    health: dict[str, Health] = {}
    statuses: list[TrialStatus] = []
    lock = threading.Lock()

    def on_health(sample: zenoh.Sample) -> None:
        message = Health.from_bytes(sample.payload)
        with lock:
            health[message.node] = message

    def on_status(sample: zenoh.Sample) -> None:
        with lock:
            statuses.append(TrialStatus.from_bytes(sample.payload))

    def finished() -> TrialStatus | None:
        with lock:
            done = [s for s in statuses if s.trial_id == "timing" and s.state != "running"]
        return done[-1] if done else None

    try:
        settings = ZenohSettings(
            listen=["tcp/127.0.0.1:0"], connect=[sim_endpoint, controller_endpoint]
        )
        with zenoh.open(make_config(settings)) as session:
            session.declare_subscriber(health_key(RIG, "*"), on_health)
            session.declare_subscriber(key(RIG, TRIAL_STATUS), on_status)
            wait_for(lambda: {"sim", "controller"} <= set(health), 150, "the nodes' health")
            before = health["controller"].values
            command = TrialCommand(
                "start",
                trial_id="timing",
                participant="P99",
                drive=DriveSpec(law="tlc", lane_width=3.0, kind="test", seed=5),
                duration=SECONDS,
            )
            session.put(key(RIG, TRIAL_COMMAND), command.to_bytes())
            wait_for(lambda: finished() is not None, 4 * SECONDS + 30, "the end of the trial")
            assert finished().state == "finished"
            # health reports from after the end (the last verdicts fall 50 ms after a state)
            time.sleep(2.5)
            sim = health["sim"].values
            controller = health["controller"].values
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    states = sim["steps"] + 1  # the state at t = 0, then one per step
    assert sim["steps"] == round(SECONDS * 1000)
    lost = sim["unanswered_states"] - sim["late_answers"]
    never_reached = controller["dropped_states"] - before["dropped_states"]
    where = f"{never_reached} never reached the controller; sim {sim}; controller {controller}"
    assert lost == 0, f"{lost} states never answered ({where})"
    assert never_reached == 0, where
    assert controller["states"] - before["states"] == states, controller
    assert controller["answers"] - before["answers"] == states, controller

    # The traces, written as the nodes stopped: every state went out and was answered.
    (sim_file,) = trace.glob("sim-*.npz")
    (controller_file,) = trace.glob("controller-*.npz")
    with np.load(sim_file) as sim_trace, np.load(controller_file) as controller_trace:
        steps, torques = sim_trace["step"], sim_trace["torque"]
        np.testing.assert_array_equal(steps[:, 0], np.arange(states))
        answered = controller_trace["state"]
        assert set(answered[:, 0].astype(int)) == set(range(states))
        assert set(range(states)) <= set(torques[:, 0].astype(int))
        drive = (steps[0, 3], steps[-1, 3])  # the first state's publishing to the last's
        for node, collections in (("sim", sim_trace["gc"]), ("controller", controller_trace["gc"])):
            full = collections[(collections[:, 0] == 2) & (collections[:, 2] > drive[0])]
            full = full[full[:, 1] < drive[1]]
            assert len(full) == 0, f"the {node} ran full collections during the drive: {full}"
