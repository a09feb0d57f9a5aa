"""Rig timing over real zenoh between processes on this machine; prints its figures.

1. State → torque round trip: this process publishes `vehicle/state` at 1 kHz and at
   2.5 kHz on absolute deadlines, `steerlab controller --condition TLC` runs in another
   process and answers each state; we print the round-trip p50/p99/max and the fraction of
   states left unanswered (no answer within 50 ms).
2. The sim node's step rate: `steerlab sim` and `steerlab controller` as processes drive
   one trial (default 60 s of simulated time; `--full-trial` for the whole road), and we
   print the achieved step rate and the late steps from `health/sim` and `trial/status`.

Usage: .venv/bin/python benchmarks/bench_rig.py [--seconds 5] [--trial-seconds 60]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from backend.core.config import ZenohSettings
from controller.drive import DriveSpec
from controller.messages import GuidanceCommand, Health, TrialCommand, TrialStatus, VehicleState
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TRIAL_COMMAND,
    TRIAL_STATUS,
    VEHICLE_STATE,
    health_key,
    key,
    make_config,
)

ROOT = Path(__file__).resolve().parents[1]
SIM_ENDPOINT = "tcp/127.0.0.1:17550"
CONTROLLER_ENDPOINT = "tcp/127.0.0.1:17551"
RIG = "benchrig"


def steerlab() -> list[str]:
    exe = ROOT / ".venv" / "bin" / "steerlab"
    return [str(exe)] if exe.exists() else [shutil.which("steerlab") or "steerlab"]


REALTIME: list[str] = []
"""Extra node arguments, e.g. ["--realtime-priority", "10"] (set by --realtime)."""


def start_controller() -> subprocess.Popen:
    argv = [
        *steerlab(),
        "controller",
        "--rig",
        RIG,
        "--condition",
        "tlc",
        "--listen",
        CONTROLLER_ENDPOINT,
        "--connect",
        SIM_ENDPOINT,
        "--log-level",
        "WARNING",
        *REALTIME,
    ]
    return subprocess.Popen(argv, cwd=ROOT)


def start_sim() -> subprocess.Popen:
    argv = [
        *steerlab(),
        "sim",
        "--rig",
        RIG,
        "--listen",
        SIM_ENDPOINT,
        "--connect",
        CONTROLLER_ENDPOINT,
        "--log-level",
        "WARNING",
        *REALTIME,
    ]
    return subprocess.Popen(argv, cwd=ROOT)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def bench_session() -> zenoh.Session:
    settings = ZenohSettings(
        listen=["tcp/127.0.0.1:0"], connect=[SIM_ENDPOINT, CONTROLLER_ENDPOINT]
    )
    return zenoh.open(make_config(settings))


def state_bytes(seq: int, t: float) -> bytes:
    # A car 0.4 m left of centre on a gentle left bend at 130 km/h: TLC guidance is active.
    return VehicleState(seq, t, 36.1 * t, 0.4, 0.005, 36.1, 0.02, 0.001, 3.0, 0.05).to_bytes()


def round_trip(session: zenoh.Session, rate: float, seconds: float) -> dict[str, float]:
    n = int(rate * seconds)
    sent = np.full(n, np.nan)
    answered = np.full(n, np.nan)
    clock = time.perf_counter

    def on_torque(sample: zenoh.Sample) -> None:
        now = clock()
        command = GuidanceCommand.from_bytes(sample.payload)
        if command.seq < n and math.isnan(answered[command.seq]) and command.flags & 4 == 0:
            answered[command.seq] = now

    subscriber = session.declare_subscriber(key(RIG, GUIDANCE_TORQUE), on_torque)
    publisher = session.declare_publisher(
        key(RIG, VEHICLE_STATE),
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )
    # Warm up until the controller answers (subscriptions propagate, JIT warm).
    deadline = clock() + 15.0
    warm = threading.Event()
    probe = session.declare_subscriber(key(RIG, GUIDANCE_TORQUE), lambda s: warm.set())
    while not warm.is_set() and clock() < deadline:
        publisher.put(state_bytes(2**40, 0.0))
        time.sleep(0.01)
    probe.undeclare()
    if not warm.is_set():
        raise RuntimeError("the controller never answered")
    time.sleep(0.5)

    period = 1.0 / rate
    start = clock() + 0.01
    late = 0
    for seq in range(n):
        target = start + seq * period
        remaining = target - clock()
        if remaining > 0.0003:
            time.sleep(remaining - 0.0003)
        while clock() < target:
            time.sleep(0)
        if clock() - target > 0.5 * period:
            late += 1
        sent[seq] = clock()
        publisher.put(state_bytes(seq, seq * period))
    time.sleep(0.1)
    subscriber.undeclare()
    rtt = (answered - sent) * 1e3
    unanswered = np.isnan(rtt) | (rtt > 50.0)
    good = rtt[~unanswered]
    return {
        "rate_hz": rate,
        "states": n,
        "p50_ms": float(np.percentile(good, 50)) if good.size else math.nan,
        "p99_ms": float(np.percentile(good, 99)) if good.size else math.nan,
        "max_ms": float(good.max()) if good.size else math.nan,
        "unanswered_pct": 100.0 * float(unanswered.mean()),
        "publisher_late_pct": 100.0 * late / n,
    }


def sim_trial(trial_seconds: float | None) -> dict[str, float]:
    sim, controller = start_sim(), start_controller()
    health: list[Health] = []
    statuses: list[TrialStatus] = []
    done = threading.Event()
    try:
        with bench_session() as session:

            def on_status(sample: zenoh.Sample) -> None:
                status = TrialStatus.from_bytes(sample.payload)
                statuses.append(status)
                if status.trial_id == "bench" and status.state != "running":
                    done.set()

            session.declare_subscriber(key(RIG, TRIAL_STATUS), on_status)
            session.declare_subscriber(
                health_key(RIG, "sim"), lambda s: health.append(Health.from_bytes(s.payload))
            )
            ctl_health: list[Health] = []
            session.declare_subscriber(
                health_key(RIG, "controller"),
                lambda s: ctl_health.append(Health.from_bytes(s.payload)),
            )
            deadline = time.monotonic() + 20
            while not (health and ctl_health) and time.monotonic() < deadline:
                time.sleep(0.1)
            command = TrialCommand(
                "start",
                trial_id="bench",
                participant="bench",
                drive=DriveSpec(law="tlc", lane_width=3.0, kind="test"),
                duration=trial_seconds,
            )
            session.put(key(RIG, TRIAL_COMMAND), command.to_bytes())
            started = time.monotonic()
            done.wait(timeout=(trial_seconds or 400.0) * 1.5 + 10)
            wall = time.monotonic() - started
            time.sleep(1.2)  # one more health report after the trial
    finally:
        stop(controller)
        stop(sim)
    final = [s for s in statuses if s.trial_id == "bench"][-1]
    running = [h for h in health if h.values.get("trial_state") == "running"]
    last = health[-1].values
    rates = [h.values["step_rate_hz"] for h in running[1:]]  # the first window is partial
    steps = last["steps"]
    return {
        "simulated_s": final.t,
        "wall_s": wall,
        "final_state": final.state,
        "steps": steps,
        "mean_rate_hz": steps / wall,
        "min_window_rate_hz": min(rates) if rates else math.nan,
        "late_steps": last["late_steps"],
        "late_pct": 100.0 * last["late_steps"] / max(steps, 1),
        "resyncs": last["resyncs"],
        "fresh_torque_pct": 100.0 * last["fresh_torque_steps"] / max(steps, 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per round-trip rate")
    parser.add_argument("--trial-seconds", type=float, default=60.0)
    parser.add_argument("--full-trial", action="store_true", help="drive the whole road")
    parser.add_argument("--skip-trial", action="store_true", help="round trips only")
    parser.add_argument(
        "--realtime", type=int, metavar="N", help="SCHED_FIFO priority N for all processes"
    )
    args = parser.parse_args()
    if args.realtime is not None:
        REALTIME.extend(["--realtime-priority", str(args.realtime)])
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
    load = os.getloadavg()[0]
    print(
        f"bench_rig: {os.cpu_count()} CPUs, load average {load:.2f}, "
        f"python {sys.version.split()[0]}, SCHED_FIFO {args.realtime or 'off'}"
    )

    controller = start_controller()
    try:
        with bench_session() as session:
            for rate in (1000.0, 2500.0):
                r = round_trip(session, rate, args.seconds)
                print(
                    f"state->torque round trip at {r['rate_hz']:.0f} Hz ({r['states']} states): "
                    f"p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, "
                    f"max {r['max_ms']:.3f} ms, unanswered {r['unanswered_pct']:.3f} %, "
                    f"publisher late {r['publisher_late_pct']:.2f} %"
                )
    finally:
        stop(controller)

    if args.skip_trial:
        return 0
    trial = sim_trial(None if args.full_trial else args.trial_seconds)
    print(
        f"sim node over a {trial['simulated_s']:.1f} s trial ({trial['final_state']}, "
        f"{trial['wall_s']:.1f} s wall): {trial['steps']} steps, "
        f"achieved {trial['mean_rate_hz']:.1f} Hz (worst 1 s window "
        f"{trial['min_window_rate_hz']:.1f} Hz), late steps {trial['late_steps']} "
        f"({trial['late_pct']:.3f} %), resyncs {trial['resyncs']}, "
        f"fresh torque on {trial['fresh_torque_pct']:.2f} % of steps"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
