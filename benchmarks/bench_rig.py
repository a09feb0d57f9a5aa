"""Rig timing over real zenoh between processes on this machine; prints its figures.

1. State → torque round trip, against its floor in the same run: this process publishes
   `vehicle/state` on absolute deadlines (`--rate`, default 1000 and 2500 Hz), answered
   either by `steerlab controller --condition TLC` or by a bare zenoh echo process
   (`benchmarks/zenoh_echo.py`: same payload, same publisher settings, no law). Both run
   side by side the whole time (on two rig names); the runs alternate echo / controller,
   `--reps` times per rate, so load from other work on the machine hits both alike. We
   print p50/p99/max and the unanswered states (no answer within 50 ms: split into never
   answered and answered late; for the controller also the states that never reached it)
   per run, then the spread over the runs and the controller/echo p99 ratio of each pair.
2. The sim node's step rate: `steerlab sim` and `steerlab controller` as processes drive
   one trial (default 60 s of simulated time; `--full-trial` for the whole road), and we
   print the achieved step rate and the late steps from `health/sim`.

`--tls` adds the secured multi-PC network to the round trips, measured in the same run as
plain TCP: a `steerlab router` (user/password login and the access rules) with a TCP and a
mutual-TLS listener on loopback, and behind it, in client mode, an echo and a controller
per listener (`echo-rtcp`/`steerlab-rtcp` and `echo-tls`/`steerlab-tls`), this process in
the sim's role. Each responder's p99 is set against the echo of its own network, so TLS
vs TCP through the router and the router vs the direct peer link read off one table.

`--with-lab` runs the lab beside all of it: `steerlab run` (server, 3D view, its own sim
and controller) recording a drive, with the console's session page (3D view embedded)
open in headless Chromium, and prints the lab drive's own late steps and lost states.
`--lab-responder echo` drives the same lab with the bare echo answering its states in the
controller's place (`--lab-responder steerlab --lab-responder echo` alternates them: the
drive's same-run floor). The lab's sim and responder record every state's times
(`controller.rig_trace`), so each drive also prints its round trips from the traces (the
states answered after 50 ms, p99), its stalls (runs of late states) with the leg that held
each up, the garbage collections and what the machine did meanwhile (steal, idle,
runnable threads: `MachineSampler`); `BENCH_RIG_KEEP_TRACE=DIR` keeps the trace files.

Usage: .venv/bin/python benchmarks/bench_rig.py [--seconds 5] [--reps 3] [--rate 1000]
       [--trial-seconds 60] [--skip-trial] [--tls] [--with-lab] [--realtime N]
       [--nice N] [--compare-with DIR] [--lab-only --lab-seconds 300
       --lab-responder steerlab --lab-responder echo]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from processes import free_port, start_process, steerlab, stop

from backend.core.config import ZenohSettings
from controller.drive import DriveSpec
from controller.health import quiet_interpreter
from controller.messages import GuidanceCommand, Health, TrialCommand, TrialStatus, VehicleState
from controller.rig_trace import TRACE_VARIABLE
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TRIAL_COMMAND,
    TRIAL_STATUS,
    VEHICLE_STATE,
    health_key,
    key,
    make_config,
    real_time_publisher,
)

ROOT = Path(__file__).resolve().parents[1]
PORTS = int(os.environ.get("BENCH_RIG_PORTS", "17550"))
"""The first of the 7 loopback ports the bench's own processes listen on (environment
`BENCH_RIG_PORTS`: two benches at once need two ranges)."""
SIM_ENDPOINT = f"tcp/127.0.0.1:{PORTS}"
CONTROLLER_ENDPOINT = f"tcp/127.0.0.1:{PORTS + 1}"
ECHO_ENDPOINT = f"tcp/127.0.0.1:{PORTS + 2}"
RIG = "benchrig"
ECHO_RIG = "benchecho"
BEFORE_ENDPOINT = f"tcp/127.0.0.1:{PORTS + 3}"
BEFORE_RIG = "benchbefore"
DIRECT_ECHO_ENDPOINT = f"tcp/127.0.0.1:{PORTS + 4}"
DIRECT_ECHO_RIG = "benchechodirect"
ROUTER_ENDPOINTS = {"rtcp": f"tcp/127.0.0.1:{PORTS + 5}", "tls": f"tls/127.0.0.1:{PORTS + 6}"}
"""The `--tls` router's listeners: TCP and mutual TLS, both with user/password login."""
UNANSWERED_AFTER_MS = 50.0
"""An answer later than this counts as unanswered (the sim would long have moved on)."""


REALTIME: list[str] = []
"""Extra node arguments, e.g. ["--realtime-priority", "10"] (set by --realtime)."""


def start_controller(
    rig: str = RIG,
    endpoint: str = CONTROLLER_ENDPOINT,
    root: Path | None = None,
    behind: SecuredNetwork | None = None,
    router: str = "",
) -> subprocess.Popen:
    """`steerlab controller` of this checkout, or of the checkout at `root` (its code first
    on the path, run by this venv's Python) to compare two versions in the same run; with
    `behind`, a client of that network's `router` endpoint instead."""
    network = ["--listen", endpoint, "--connect", SIM_ENDPOINT]
    if behind is not None:
        network = ["--connect", router]
    options = [
        "controller",
        "--rig",
        rig,
        "--condition",
        "tlc",
        *network,
        "--log-level",
        "WARNING",
        *REALTIME,
    ]
    if behind is not None:
        return subprocess.Popen([*steerlab(), *options], cwd=ROOT, env=behind.client_env)
    if root is None:
        return subprocess.Popen([*steerlab(), *options], cwd=ROOT)
    env = {**os.environ, "PYTHONPATH": str(root)}
    argv = [sys.executable, "-c", "from backend.cli import main; main()", *options]
    return subprocess.Popen(argv, cwd=root, env=env)


def start_echo(
    direct: bool = False, behind: SecuredNetwork | None = None, router: str = "", rig: str = ""
) -> subprocess.Popen:
    echo = [sys.executable, str(ROOT / "benchmarks" / "zenoh_echo.py")]
    if behind is not None:
        argv = [*echo, "--rig", rig, "--connect", router, "--role", "controller"]
        return subprocess.Popen(argv, cwd=ROOT, env=behind.client_env)
    # Its own endpoints only, as the bench's controllers: without `--connect` it would dial
    # the default rig ports (7450, 7451) and join a lab running beside the bench (and, by
    # zenoh's gossip, every other bench's echo there).
    argv = [
        *echo,
        "--rig",
        DIRECT_ECHO_RIG if direct else ECHO_RIG,
        "--listen",
        DIRECT_ECHO_ENDPOINT if direct else ECHO_ENDPOINT,
        "--connect",
        SIM_ENDPOINT,
        *(["--direct"] if direct else []),
    ]
    return subprocess.Popen(argv, cwd=ROOT)


class SecuredNetwork:
    """`steerlab router` on `ROUTER_ENDPOINTS` (login and access rules on every link, the
    lab's credentials made in a temporary data folder), and how its clients join it."""

    def __init__(self) -> None:
        self.folder = tempfile.TemporaryDirectory(prefix="bench_rig_tls_")
        self.credentials = Path(self.folder.name) / "zenoh"
        self.client_env = {
            **os.environ,
            "STEERLAB_DATA_DIR": self.folder.name,
            "STEERLAB_ZENOH__MODE": "client",
            "STEERLAB_ZENOH__AUTH": "true",
        }
        self.router: subprocess.Popen | None = None

    def __enter__(self) -> SecuredNetwork:
        listen = [option for e in ROUTER_ENDPOINTS.values() for option in ("--listen", e)]
        env = {**self.client_env, "STEERLAB_ZENOH__MODE": "router"}
        self.router = subprocess.Popen([*steerlab(), "router", *listen], cwd=ROOT, env=env)
        deadline = time.monotonic() + 120
        port = int(ROUTER_ENDPOINTS["tls"].rsplit(":", 1)[1])
        while time.monotonic() < deadline:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", port)) == 0:
                    return self
            if self.router.poll() is not None:
                break
            time.sleep(0.2)
        self.__exit__()
        raise RuntimeError("steerlab router did not come up")

    def session(self, name: str) -> zenoh.Session:
        """This process as the sim, a client of the router's `name` listener."""
        settings = ZenohSettings(
            mode="client",
            connect=[ROUTER_ENDPOINTS[name]],
            auth=True,
            credentials_dir=self.credentials,
        )
        return zenoh.open(make_config(settings, node="sim"))

    def __exit__(self, *exc) -> None:
        if self.router is not None:
            stop(self.router)
        self.folder.cleanup()


def start_sim(root: Path | None = None) -> subprocess.Popen:
    options = [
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
    if root is None:
        return subprocess.Popen([*steerlab(), *options], cwd=ROOT)
    env = {**os.environ, "PYTHONPATH": str(root)}
    argv = [sys.executable, "-c", "from backend.cli import main; main()", *options]
    return subprocess.Popen(argv, cwd=root, env=env)


def start_floor(seconds: float) -> subprocess.Popen:
    """`benchmarks/deadline_floor.py` for `seconds`."""
    argv = [sys.executable, str(ROOT / "benchmarks" / "deadline_floor.py"), "--seconds"]
    argv += [str(seconds)]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True)


def descendants(name: str) -> list[int]:
    """The processes under this one whose command is `name` (Linux /proc)."""
    parents: dict[int, int] = {}
    commands: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError, ValueError, IndexError):
                stat = (entry / "stat").read_text()
                commands[int(entry.name)] = stat[stat.index("(") + 1 : stat.rindex(")")]
                parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, mine = [], {os.getpid()}
    for pid in sorted(parents):  # a child's pid is (nearly always) above its parent's
        if parents[pid] in mine:
            mine.add(pid)
            if commands[pid] == name:
                found.append(pid)
    return found


def bench_session(*endpoints: str) -> zenoh.Session:
    settings = ZenohSettings(
        listen=["tcp/127.0.0.1:0"], connect=list(endpoints or (SIM_ENDPOINT, CONTROLLER_ENDPOINT))
    )
    return zenoh.open(make_config(settings))


def state_bytes(seq: int, t: float) -> bytes:
    # A car 0.4 m left of centre on a gentle left bend at 130 km/h: TLC guidance is active.
    return VehicleState(
        seq=seq,
        t=t,
        s=36.1 * t,
        lateral_offset=0.4,
        heading_error=0.005,
        speed=36.1,
        yaw_rate=0.02,
        road_curvature=0.001,
        lane_width=3.0,
        steering_wheel_angle=0.05,
        lateral_velocity=0.0,
        course_error=0.005,
    ).to_bytes()


def process_usage(pid: int, main_thread_only: bool = False) -> tuple[float, int]:
    """(CPU time [s], context switches) of all threads of process `pid` so far, or of its
    main thread only (Linux)."""
    cpu, switches = 0.0, 0
    tick = os.sysconf("SC_CLK_TCK")
    tasks = Path(f"/proc/{pid}/task")
    for task in [tasks / str(pid)] if main_thread_only else tasks.iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            cpu += (int(fields[11]) + int(fields[12])) / tick
            for line in (task / "status").read_text().splitlines():
                if line.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")):
                    switches += int(line.split()[1])
        except (FileNotFoundError, ProcessLookupError):
            continue  # a thread that just ended
    return cpu, switches


class Responder:
    """One answering process as the bench sees it: its rig's publisher and answers."""

    def __init__(self, session: zenoh.Session, name: str, rig: str, pid: int) -> None:
        self.name, self.rig, self.pid = name, rig, pid
        self.answered: np.ndarray = np.zeros(0)
        self.health: list[Health] = []
        self.publisher = real_time_publisher(session, key(rig, VEHICLE_STATE))
        session.declare_subscriber(key(rig, GUIDANCE_TORQUE), self._on_torque)
        session.declare_subscriber(
            health_key(rig, "controller"),
            lambda s: self.health.append(Health.from_bytes(s.payload)),
        )

    def _on_torque(self, sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        command = GuidanceCommand.from_bytes(sample.payload)
        answered = self.answered
        seq = command.seq
        if seq < answered.size and command.flags & 4 == 0 and math.isnan(answered[seq]):
            answered[seq] = now

    def warm_up(self, timeout: float = 180.0) -> None:
        """Publish until answers come back (subscriptions propagated, kernels compiled)."""
        self.answered = np.full(1, np.nan)
        deadline = time.perf_counter() + timeout
        while math.isnan(self.answered[0]) and time.perf_counter() < deadline:
            self.publisher.put(state_bytes(0, 0.0))
            time.sleep(0.01)
        if math.isnan(self.answered[0]):
            raise RuntimeError(f"{self.name} never answered")

    def states_seen(self) -> float:
        """`states` of the controller's latest health report (NaN for the echo)."""
        return float(self.health[-1].values["states"]) if self.health else math.nan


def round_trip(
    responder: Responder, rate: float, seconds: float, publisher: str = "spin"
) -> dict[str, float]:
    """Publish `rate` Hz for `seconds`; the round-trip figures of that run.

    `publisher` "spin" (the default, as in every figure of docs/rig.md): sleep to 0.3 ms
    before each deadline, then `sleep(0)` until it (at 2.5 kHz three quarters of a core);
    "sleep": a plain sleep to it with the timer slack at 1 µs, the sim node's way."""
    n = int(rate * seconds)
    sent = np.full(n, np.nan)
    responder.answered = np.full(n, np.nan)
    clock = time.perf_counter
    time.sleep(1.2)  # a fresh health report: `states` before the run
    seen_before = responder.states_seen()
    usage_before = process_usage(responder.pid)
    period = 1.0 / rate
    spin = publisher == "spin"
    start = clock() + 0.01
    late = 0
    for seq in range(n):
        target = start + seq * period
        remaining = target - clock()
        if not spin:
            if remaining > 0.0:
                time.sleep(remaining)
        else:
            if remaining > 0.0003:
                time.sleep(remaining - 0.0003)
            while clock() < target:
                time.sleep(0)
        if clock() - target > 0.5 * period:
            late += 1
        sent[seq] = clock()
        responder.publisher.put(state_bytes(seq, seq * period))
    time.sleep(0.2)
    cpu, switches = np.subtract(process_usage(responder.pid), usage_before)
    rtt = (responder.answered - sent) * 1e3
    never = np.isnan(rtt)
    too_late = ~never & (rtt > UNANSWERED_AFTER_MS)
    good = rtt[~(never | too_late)]
    time.sleep(1.2)
    reached = responder.states_seen() - seen_before
    return {
        "responder": responder.name + ("" if publisher == "spin" else f"/{publisher}"),
        "rate_hz": rate,
        "states": n,
        "p50_ms": float(np.percentile(good, 50)) if good.size else math.nan,
        "p99_ms": float(np.percentile(good, 99)) if good.size else math.nan,
        "max_ms": float(good.max()) if good.size else math.nan,
        "unanswered": int(never.sum() + too_late.sum()),
        "never_answered": int(never.sum()),
        "answered_late": int(too_late.sum()),
        "never_reached": n - reached if math.isfinite(reached) else math.nan,
        "publisher_late_pct": 100.0 * late / n,
        "cpu_us_per_state": 1e6 * cpu / n,
        "switches_per_state": switches / n,
    }


def print_run(r: dict[str, float]) -> None:
    reached = (
        f", never reached it {r['never_reached']:.0f}" if math.isfinite(r["never_reached"]) else ""
    )
    print(
        f"  {r['responder']:13s} {r['rate_hz']:5.0f} Hz: p50 {r['p50_ms']:6.3f} ms, "
        f"p99 {r['p99_ms']:7.3f} ms, max {r['max_ms']:7.3f} ms, unanswered {r['unanswered']} "
        f"of {r['states']} ({100.0 * r['unanswered'] / r['states']:.3f} %: "
        f"never {r['never_answered']}, late {r['answered_late']}{reached}), "
        f"publisher late {r['publisher_late_pct']:.2f} %; its CPU {r['cpu_us_per_state']:.0f} µs "
        f"and {r['switches_per_state']:.2f} context switches per state",
        flush=True,
    )


def spread(values: list[float]) -> str:
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return "n/a"
    return f"{np.median(values):.3f} [{min(values):.3f}–{max(values):.3f}]"


def echo_of(name: str) -> str:
    """The floor of a responder: the bare echo on the same network (and publisher)."""
    name, slash, publisher = name.partition("/")
    network = name.partition("-")[2]
    echo = f"echo-{network}" if network in ROUTER_ENDPOINTS else "echo"
    return echo + slash + publisher


def print_summary(runs: list[dict[str, float]], rates: list[float]) -> None:
    print(
        "summary: median [min–max] over the runs; ratio = p99 / the p99 of the echo on the "
        "same network (direct, rtcp = router + TCP, tls = router + mutual TLS) in the same rep"
    )
    names = list(dict.fromkeys(r["responder"] for r in runs))
    for rate in rates:
        by_name = {
            name: [r for r in runs if r["rate_hz"] == rate and r["responder"] == name]
            for name in names
        }
        for name, rs in by_name.items():
            states = sum(r["states"] for r in rs)
            lost = sum(r["unanswered"] for r in rs)
            per_run = ", ".join(f"{100.0 * r['unanswered'] / r['states']:.2f}" for r in rs)
            floor = echo_of(name)
            ratios = [r["p99_ms"] / e["p99_ms"] for e, r in zip(by_name[floor], rs, strict=True)]
            ratio = "" if name.startswith("echo") else f", p99/{floor} {spread(ratios)}"
            print(
                f"  {name:13s} {rate:5.0f} Hz: p50 {spread([r['p50_ms'] for r in rs])} ms, "
                f"p99 {spread([r['p99_ms'] for r in rs])} ms{ratio}, unanswered {lost} of "
                f"{states} ({100.0 * lost / max(states, 1):.3f} %; per run {per_run} %), "
                f"CPU {spread([r['cpu_us_per_state'] for r in rs])} µs/state, "
                f"switches {spread([r['switches_per_state'] for r in rs])}/state",
                flush=True,
            )


def sim_trial(trial_seconds: float | None, root: Path | None = None) -> dict[str, float]:
    """One trial on `steerlab sim` + `steerlab controller` (of the checkout at `root`),
    beside the bare deadline loop (`deadline_floor.py`) as its floor."""
    sim, controller = start_sim(root), start_controller(root=root)
    floor = None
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
            deadline = time.monotonic() + 120
            while not (health and ctl_health) and time.monotonic() < deadline:
                time.sleep(0.1)
            if not (health and ctl_health):
                raise RuntimeError("the sim and controller did not report health in 120 s")
            command = TrialCommand(
                "start",
                trial_id="bench",
                participant="bench",
                drive=DriveSpec(law="tlc", lane_width=3.0, kind="test"),
                duration=trial_seconds,
            )
            usage = process_usage(sim.pid), process_usage(sim.pid, main_thread_only=True)
            floor = start_floor(trial_seconds or 300.0)
            session.put(key(RIG, TRIAL_COMMAND), command.to_bytes())
            started = time.monotonic()
            done.wait(timeout=(trial_seconds or 400.0) * 1.5 + 10)
            wall = time.monotonic() - started
            sim_cpu = process_usage(sim.pid)[0] - usage[0][0]
            step_cpu = process_usage(sim.pid, main_thread_only=True)[0] - usage[1][0]
            time.sleep(1.2)  # one more health report after the trial
            floor_figures = json.loads(floor.communicate(timeout=120)[0])
    finally:
        stop(controller)
        stop(sim)
        if floor is not None and floor.poll() is None:
            stop(floor)
    final = [s for s in statuses if s.trial_id == "bench"][-1]
    running = [h for h in health if h.values.get("trial_state") == "running"]
    last = health[-1].values
    rates = [h.values["step_rate_hz"] for h in running[1:]]  # the first window is partial
    steps = last["steps"]
    controller_last = ctl_health[-1].values if ctl_health else {}
    window_p99 = [h.values.get("round_trip_p99_ms") for h in running]
    window_p99 = [v for v in window_p99 if isinstance(v, float) and math.isfinite(v)]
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
        "controller_dropped": controller_last.get("dropped_states", math.nan),
        "unanswered": last.get("unanswered_states", math.nan),
        "late_answers": last.get("late_answers", math.nan),
        "round_trip_p99_ms": float(np.median(window_p99)) if window_p99 else math.nan,
        "floor_late_pct": 100.0 * floor_figures["late_steps"] / floor_figures["steps"],
        "sim_cpu_us_per_step": 1e6 * sim_cpu / max(steps, 1),
        "stepping_cpu_us_per_step": 1e6 * step_cpu / max(steps, 1),
        "load": os.getloadavg()[0],
    }


class MachineSampler:
    """Every `period` seconds, from /proc/stat: the time [perf_counter s], the CPU time
    the hypervisor took from this machine's virtual CPUs so far (steal [s]), the idle time
    so far [s] and the runnable threads at that moment (`procs_running`); to tell a stall
    of the whole machine from one of the lab's processes."""

    def __init__(self, period: float = 0.05) -> None:
        self.period = period
        self.samples: list[tuple[float, float, float, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="machine-sampler", daemon=True)
        self._tick = os.sysconf("SC_CLK_TCK")

    def __enter__(self) -> MachineSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            with contextlib.suppress(OSError, ValueError):
                text = Path("/proc/stat").read_text().splitlines()
                cpu = [int(x) for x in text[0].split()[1:]]
                running = next(int(line.split()[1]) for line in text if line.startswith("procs_r"))
                steal, idle = cpu[7] / self._tick, (cpu[3] + cpu[4]) / self._tick
                self.samples.append((time.perf_counter(), steal, idle, running))


class LabBeside:
    """`steerlab run` in a temporary data folder recording one drive, with the console's
    session page (3D view embedded) open in headless Chromium; closes it all on exit."""

    RIG = "benchlab"
    PASSWORD = "bench-lab-password"

    def __init__(
        self,
        drive_seconds: float,
        background_nice: int | None = None,
        browser_nice: int = 0,
        browser_plain_nice: bool = False,
        view_paused: bool = False,
        background_session: bool | None = None,
        responder: str = "steerlab",
        root: Path | None = None,
    ) -> None:
        self.drive_seconds = drive_seconds
        self.responder = responder
        self.root = root
        """The steerlab checkout the lab runs from (None: this one), for a before/after."""
        """Who answers the lab's states: "steerlab" (its `steerlab controller`) or "echo"
        (the bare zenoh echo in its place: the drive's floor)."""

        self.background_nice = background_nice
        """`lab.background_nice` of this lab (None: the setting's default)."""
        self.background_session = background_session
        """`lab.background_session` of this lab (None: the setting's default)."""
        self.browser_nice = browser_nice
        """The niceness the console's browser is started at: its session's autogroup and
        its threads (`backend.background_session`), or its threads only (`nice -n N`) with
        `browser_plain_nice`."""
        self.browser_plain_nice = browser_plain_nice
        self.view_paused = view_paused
        """Whether the console's 3D view is paused (its Pause button) during the drive."""
        self.floor: subprocess.Popen | None = None
        self.folder = tempfile.TemporaryDirectory(prefix="bench_rig_lab_")
        self.port, self.viewer_port = free_port(), free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: subprocess.Popen | None = None
        self.browser = None
        self.playwright = None
        self.session: zenoh.Session | None = None
        self.health: dict[str, Health] = {}
        self.first_health: dict[str, Health] = {}
        self.trace = Path(self.folder.name) / "trace"
        """Where the lab's sim and its responder write their `controller.rig_trace`."""
        self.trace_figures: dict = {}
        """What the trace says, once the lab has stopped (`trace_figures`)."""
        self.echo_pid: int | None = None
        self.machine = MachineSampler()

    def __enter__(self) -> LabBeside:
        try:
            return self._start()
        except BaseException:
            self.__exit__(None, None, None)  # a lab that did not come up is stopped too
            raise

    def _start(self) -> LabBeside:
        import httpx

        env = {
            **os.environ,
            "STEERLAB_DATA_DIR": self.folder.name,
            "STEERLAB_ADMIN_PASSWORD": self.PASSWORD,
            "STEERLAB_VIEWER__PORT": str(self.viewer_port),
            TRACE_VARIABLE: str(self.trace),
        }
        if self.background_nice is not None:
            env["STEERLAB_LAB__BACKGROUND_NICE"] = str(self.background_nice)
        if self.background_session is not None:
            env["STEERLAB_LAB__BACKGROUND_SESSION"] = str(self.background_session).lower()

        argv = [*steerlab(), "run", "--rig", self.RIG, "--port", str(self.port), "--no-demo"]
        if self.root is not None:  # its services run `python -m backend.cli` from there too
            env["PYTHONPATH"] = str(self.root)
            argv[: len(steerlab())] = [sys.executable, "-c", "from backend.cli import main; main()"]
        rig_nodes = {"sim", "controller"}
        if self.responder == "echo":
            # The echo in the controller's place, started as the supervisor would start the
            # controller: in the lab's session (so in its autogroup), at its niceness.
            argv += ["--services", "backend,viewer,sim"]
            echo = [sys.executable, str(ROOT / "benchmarks" / "zenoh_echo.py"), "--rig", self.RIG]
            pid_file = Path(self.folder.name) / "echo.pid"
            script = f"{shlex.join(echo)} & echo $! > {pid_file}; exec {shlex.join(argv)}"
            argv = ["/bin/sh", "-c", script]
            rig_nodes = {"sim"}
        log = Path(self.folder.name) / "lab.log"
        self.process = start_process(argv, env=env, log=log, cwd=self.root or ROOT)
        # the lab's rig nodes listen on the default loopback ports (7450, 7451)
        self.session = bench_session("tcp/127.0.0.1:7450", "tcp/127.0.0.1:7451")

        def on_health(sample: zenoh.Sample) -> None:
            health = Health.from_bytes(sample.payload)
            self.health[health.node] = health

        self.session.declare_subscriber(health_key(self.RIG, "*"), on_health)
        client = httpx.Client(base_url=self.url, timeout=30.0)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                login = client.post(
                    "/api/auth/login", json={"username": "admin", "password": self.PASSWORD}
                )
                if login.status_code == 200 and rig_nodes <= set(self.health):
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        else:
            raise RuntimeError(f"the lab did not come up; see {self.folder.name}/lab.log")
        if self.responder == "echo":
            self.echo_pid = int(pid_file.read_text())
        csrf = {"X-CSRF-Token": login.json()["csrf_token"]}

        def ok(path: str, body: dict | None = None) -> dict:
            response = client.post(path, json=body, headers=csrf)
            response.raise_for_status()
            return response.json()

        study = ok("/api/studies", {"name": "bench"})["id"]
        participant = ok(f"/api/studies/{study}/participants", {"code": "B01"})
        sid = participant["session_id"]
        ok(f"/api/sessions/{sid}/consent")
        ok(
            f"/api/sessions/{sid}/demographics",
            {"age": 30, "gender": "prefer_not_to_say", "licence_years": 5},
        )
        trial = client.get(f"/api/sessions/{sid}").json()["current_step"]["trial_id"]
        self.client, self.trial = client, trial
        self._open_console(client, sid)
        time.sleep(1.5)
        self.first_health = dict(self.health)
        self.machine.__enter__()
        ok(f"/api/trials/{trial}/start", {"duration": self.drive_seconds})
        self.floor = start_floor(self.drive_seconds)  # the lab's sim node's floor
        self.cpu_at_start = (time.monotonic(), self.service_cpu())
        return self

    def service_cpu(self) -> dict[str, float]:
        """CPU time [s] so far of each service `steerlab run` started, by its command, and
        of the console's browser (all its processes)."""
        browser = 0.0
        for pid in descendants("chromium"):
            with contextlib.suppress(OSError):
                browser += process_usage(pid)[0]
        cpu = {"browser": browser}
        for task in Path(f"/proc/{self.process.pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                with contextlib.suppress(FileNotFoundError):
                    words = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
                    words = [w.decode() for w in words if w]
                    if "backend.cli" in words:
                        name = words[words.index("backend.cli") + 1]
                        cpu[name] = process_usage(int(child))[0]
        return cpu

    def _user_chromium(self) -> str:
        """Chromium as a lab PC's user runs it: run as root (this machine's tests are),
        Chromium raises its GPU process to nice -8, which a user cannot; without the right
        to raise priorities (CAP_SYS_NICE, dropped by `setpriv`) it stays at the bench's
        (plus `browser_nice`)."""
        command = "/usr/bin/chromium"
        setpriv = shutil.which("setpriv")
        if os.geteuid() == 0 and setpriv is not None:
            command = f"{setpriv} --bounding-set -sys_nice --inh-caps -sys_nice {command}"
        if self.browser_nice and self.browser_plain_nice:
            command = f"nice -n {self.browser_nice} {command}"
        elif self.browser_nice:  # the session's autogroup too: what weighs between sessions
            command = (
                f"{sys.executable} -m backend.background_session {self.browser_nice} {command}"
            )
        wrapper = Path(self.folder.name) / "chromium-as-user"
        wrapper.write_text(f'#!/bin/sh\nexec {command} "$@"\n')
        wrapper.chmod(0o755)
        return str(wrapper)

    def _open_console(self, client, sid: int) -> None:
        from playwright.sync_api import sync_playwright

        self.playwright = sync_playwright().start()
        self.browser = self.playwright.chromium.launch(executable_path=self._user_chromium())
        page = self.browser.new_context(viewport={"width": 1440, "height": 900}).new_page()
        page.context.add_cookies(
            [{"name": c.name, "value": c.value, "url": self.url} for c in client.cookies.jar]
        )
        if self.view_paused:  # as the Pause button leaves it for this browser's next pages
            page.add_init_script("localStorage.setItem('steerlab.viewerPaused', 'true')")
        page.goto(f"{self.url}/console/sessions/{sid}")
        if self.view_paused:
            page.locator("#viewer-paused").wait_for(timeout=60000)
        else:
            page.frame_locator("#viewer-frame").locator("canvas").first.wait_for(timeout=60000)

    def report(self) -> dict:
        """The lab drive's figures, once it has ended (at most its length + 60 s from now)."""
        deadline = time.monotonic() + self.drive_seconds + 60
        while time.monotonic() < deadline:
            runs = self.client.get(f"/api/trials/{self.trial}/runs").json()
            if runs and runs[-1].get("status") in ("finished", "ended_early"):
                break
            time.sleep(2)
        time.sleep(1.2)  # the nodes' health after the drive
        sim = self.health.get("sim")
        ctl, ctl0 = self.health.get("controller"), self.first_health.get("controller")
        runs = self.client.get(f"/api/trials/{self.trial}/runs").json()
        run = runs[-1] if runs else {}
        floor = json.loads(self.floor.communicate(timeout=120)[0]) if self.floor else {}
        started, cpu_before = self.cpu_at_start
        wall = time.monotonic() - started
        cpu = {
            name: 100.0 * (used - cpu_before.get(name, 0.0)) / wall
            for name, used in self.service_cpu().items()
        }
        if sim is None or (self.responder == "steerlab" and (ctl is None or ctl0 is None)):
            return {"error": "lab drive: no health from the lab's rig"}
        s = sim.values
        nan = {"dropped_states": math.nan, "answers": math.nan, "states": math.nan}
        c, c0 = (ctl.values, ctl0.values) if self.responder == "steerlab" else (nan, nan)
        steps = max(s["steps"], 1)
        return {
            "responder": self.responder,
            "status": run.get("status"),
            "rows": run.get("rows"),
            "steps": s["steps"],
            "late_steps": s["late_steps"],
            "late_pct": 100.0 * s["late_steps"] / steps,
            "floor_late_pct": 100.0 * floor.get("late_steps", math.nan) / floor.get("steps", 1),
            "floor_lateness_ms": [
                floor.get(f"lateness_p{q}_ms", math.nan) for q in ("50", "99", "99.9")
            ]
            + [floor.get("max_lateness_ms", math.nan)],
            "floor_late_runs": (floor.get("late_runs"), floor.get("longest_late_run")),
            "stale_pct": 100.0 * s["stale_torque_steps"] / steps,
            "unanswered": s.get("unanswered_states", math.nan),
            "late_answers": s.get("late_answers", math.nan),
            "dropped": c["dropped_states"] - c0["dropped_states"],
            "answered": c["answers"] - c0["answers"],
            "states": c["states"] - c0["states"],
            "load": os.getloadavg()[0],
            "cpu_pct": cpu,
        }

    def __exit__(self, *exc) -> None:
        if self.floor is not None and self.floor.poll() is None:
            stop(self.floor)
        if self.browser is not None:
            self.browser.close()
            self.playwright.stop()
        if self.session is not None:
            self.session.close()
        if self.machine._thread.is_alive():
            self.machine.__exit__()
        if self.echo_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.echo_pid, signal.SIGTERM)
        if self.process is not None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        if self.echo_pid is not None:  # its trace is written once it has stopped
            deadline = time.monotonic() + 30
            while Path(f"/proc/{self.echo_pid}").exists() and time.monotonic() < deadline:
                time.sleep(0.2)
        self.trace_figures = trace_figures(self.trace, np.array(self.machine.samples))
        if keep := os.environ.get("BENCH_RIG_KEEP_TRACE"):
            shutil.copytree(self.trace, Path(keep) / f"{self.responder}-{int(time.time())}")
        self.folder.cleanup()


def _first_per_seq(seq: np.ndarray, times: np.ndarray, size: int) -> np.ndarray:
    """The earliest of `times` for each seq in 0..size-1 (NaN where there is none)."""
    out = np.full(size, np.nan)
    order = np.argsort(times, kind="stable")[::-1]  # the earliest written last
    seq = seq[order].astype(np.int64)
    keep = (seq >= 0) & (seq < size)
    out[seq[keep]] = times[order][keep]
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True in `mask`."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _overlapping(collections: np.ndarray, start: float, end: float) -> str:
    """The garbage collections (rows generation, start, end) that overlap [start, end]."""
    hits = collections[(collections[:, 1] < end) & (collections[:, 2] > start)]
    return ",".join(f"gen{int(g)} {1e3 * (b - a):.1f} ms" for g, a, b in hits)


def _machine_during(machine: np.ndarray, start: float, end: float) -> dict:
    """Steal and idle time [ms] between the samples around [start, end], and the most
    runnable threads sampled in it."""
    if len(machine) < 2 or not np.isfinite(end):
        return {}
    a = max(0, int(np.searchsorted(machine[:, 0], start)) - 1)
    b = min(len(machine) - 1, int(np.searchsorted(machine[:, 0], end)))
    return {
        "steal_ms": round(float(1e3 * (machine[b, 1] - machine[a, 1])), 1),
        "idle_ms": round(float(1e3 * (machine[b, 2] - machine[a, 2])), 1),
        "sampled_ms": round(float(1e3 * (machine[b, 0] - machine[a, 0])), 1),
        "runnable_max": int(machine[a : b + 1, 3].max()),
    }


def trace_figures(
    folder: Path, machine: np.ndarray, late_after: float = UNANSWERED_AFTER_MS / 1e3
) -> dict:
    """What the lab drive's `controller.rig_trace` files say: the round trip of every state
    of its last trial (the sim's publish to the first answer it took), the states answered
    more than `late_after` late, split by leg (sim → responder, in the responder, responder
    → sim) and grouped into stalls (consecutive late states), the garbage collections of
    both processes that overlap them, what the machine did meanwhile (`MachineSampler`
    rows: steal, idle, runnable threads), and the sim's late steps."""
    sims = sorted(folder.glob("sim-*.npz"))
    responders = sorted(folder.glob("controller-*.npz")) + sorted(folder.glob("echo-*.npz"))
    if len(sims) != 1 or len(responders) != 1:
        return {"trace_error": f"trace files {[p.name for p in folder.glob('*')]}"}
    sim, responder = np.load(sims[0]), np.load(responders[0])
    step = sim["step"]  # seq, deadline, woke, published
    first = np.flatnonzero(step[:, 0] == 0)
    if first.size == 0:
        return {"trace_error": "no trial in the sim's trace"}
    step = step[first[-1] :]
    n = len(step)
    published, start = step[:, 3], step[0, 3]
    torque = sim["torque"]
    torque = torque[torque[:, 1] >= start]
    answer = _first_per_seq(torque[:, 0], torque[:, 1], n)
    state = responder["state"]
    state = state[state[:, 1] >= start - 1.0]
    received = _first_per_seq(state[:, 0], state[:, 1], n)
    answered = _first_per_seq(state[:, 0], state[:, 2], n)
    round_trip = answer - published
    answered_ok = np.isfinite(round_trip)
    late = ~answered_ok | (round_trip > late_after)
    legs = np.stack([received - published, answered - received, answer - answered])
    leg_names = ("to the responder", "in the responder", "back to the sim")
    stalls = []
    for a, b in _runs(late):
        worst = a + int(np.nanargmax(round_trip[a:b])) if answered_ok[a:b].any() else a
        leg = legs[:, worst]
        stalls.append(
            {
                "at_s": round(float(published[a] - start), 2),
                "states": int(b - a),
                "worst_ms": round(float(1e3 * round_trip[worst]), 1),
                "leg": leg_names[int(np.nanargmax(leg))] if np.isfinite(leg).any() else "?",
                "legs_ms": [round(float(1e3 * x), 1) for x in leg],
                "sim_gc": _overlapping(sim["gc"], published[worst], answer[worst]),
                "responder_gc": _overlapping(responder["gc"], published[worst], answer[worst]),
                **_machine_during(machine, published[worst], answer[worst]),
            }
        )
    period = float(np.median(np.diff(step[1:, 1]))) if n > 2 else math.nan
    lateness = step[1:, 2] - step[1:, 1]  # the first state (seq 0) waits for no deadline
    late_step = lateness > 0.5 * period
    late_runs = _runs(late_step)
    late_step_gc = sum(
        1 for a, b in late_runs if _overlapping(sim["gc"], step[1 + a, 1], step[b, 2])
    )
    work = published[1:] - step[1:, 2]
    late_legs = legs[:, late & answered_ok]
    gcs = {}  # per process and generation: the collections, the longest [ms]
    for name, collections in (("sim", sim["gc"]), ("responder", responder["gc"])):
        for g in range(3):
            these = collections[collections[:, 0] == g]
            longest = 1e3 * float((these[:, 2] - these[:, 1]).max(initial=0.0))
            gcs[f"{name} gen{g}"] = (len(these), round(longest, 2))
    run_lengths = [b - a for a, b in late_runs]
    drive = _machine_during(machine, start, published[-1])
    return {
        "machine_steal_s": drive.get("steal_ms", math.nan) / 1e3,
        "machine_idle_pct": 100
        * drive.get("idle_ms", math.nan)
        / (os.cpu_count() or 1)
        / drive.get("sampled_ms", 1),
        "trace_states": n,
        "trace_unanswered": int((~answered_ok).sum()),
        "trace_late": int(late.sum()),
        "trace_p50_ms": 1e3 * float(np.nanpercentile(round_trip, 50)),
        "trace_p99_ms": 1e3 * float(np.nanpercentile(round_trip, 99)),
        "trace_max_ms": 1e3 * float(np.nanmax(round_trip)),
        "stalls": stalls,
        "late_by_leg": {
            name: int((np.nanargmax(np.nan_to_num(late_legs, nan=-1.0), axis=0) == i).sum())
            for i, name in enumerate(leg_names)
        }
        if late_legs.size
        else {},
        "late_steps_trace": int(late_step.sum()),
        "late_step_runs": len(late_runs),
        "late_step_run_lengths": np.percentile(run_lengths, [50, 90, 100]).tolist()
        if run_lengths
        else [],
        "late_step_runs_with_gc": late_step_gc,
        "lateness_ms": (1e3 * np.percentile(lateness, [50, 99, 99.9, 100])).tolist(),
        "step_work_ms": (1e3 * np.percentile(work, [50, 99, 99.9, 100])).tolist(),
        "gc": gcs,
    }


def print_trace(name: str, f: dict) -> None:
    """The trace's figures of one lab drive, and its longest stalls."""
    if "trace_error" in f:
        print(f"{name} trace: {f['trace_error']}", flush=True)
        return
    print(
        f"{name} trace: {f['trace_states']} states, answered after 50 ms {f['trace_late']} "
        f"(never {f['trace_unanswered']}), round trip p50 {f['trace_p50_ms']:.2f} p99 "
        f"{f['trace_p99_ms']:.2f} max {f['trace_max_ms']:.1f} ms; the late ones by their "
        f"longest leg {f['late_by_leg']}; {len(f['stalls'])} stalls; sim late steps "
        f"{f['late_steps_trace']} in {f['late_step_runs']} runs (length p50/p90/max "
        f"{f['late_step_run_lengths']}, {f['late_step_runs_with_gc']} with a collection), "
        f"lateness p50/p99/p99.9/max {[round(x, 2) for x in f['lateness_ms']]} ms, step "
        f"work {[round(x, 3) for x in f['step_work_ms']]} ms; collections (count, longest "
        f"ms) {f['gc']}; the machine meanwhile: steal {f['machine_steal_s']:.2f} s, idle "
        f"{f['machine_idle_pct']:.1f} % of its CPUs",
        flush=True,
    )
    for stall in sorted(f["stalls"], key=lambda s: -s["worst_ms"])[:25]:
        print(f"  stall {stall}", flush=True)


def print_lab(name: str, r: dict) -> None:
    if "error" in r:
        print(f"{name}: {r['error']}", flush=True)
        return
    print(
        f"{name} drive ({r['status']}, {r['rows']} telemetry rows): {r['steps']} steps, late "
        f"{r['late_steps']} ({r['late_pct']:.3f} %; a bare deadline loop beside it "
        f"{r['floor_late_pct']:.3f} %, lateness p50/p99/p99.9/max "
        f"{[round(x, 2) for x in r['floor_lateness_ms']]} ms, late runs and the longest "
        f"{r['floor_late_runs']}), stale torque on {r['stale_pct']:.3f} % of steps, "
        f"unanswered {r['unanswered']} (answered late {r['late_answers']}), states lost "
        f"before the controller {r['dropped']}, controller answered {r['answered']} of "
        f"{r['states']} states; load average {r['load']:.1f}; CPU of its services [% of a "
        f"core]: {', '.join(f'{k} {v:.0f}' for k, v in r['cpu_pct'].items())}",
        flush=True,
    )


def measure_round_trips(
    args: argparse.Namespace, secured: SecuredNetwork | None
) -> list[dict[str, float]]:
    processes = [start_echo(), start_controller()]
    names = [("echo", ECHO_RIG), ("steerlab", RIG)]
    if args.echo_direct:
        processes.append(start_echo(direct=True))
        names.append(("echo-net", DIRECT_ECHO_RIG))
    if args.compare_with is not None:
        processes.append(start_controller(BEFORE_RIG, BEFORE_ENDPOINT, args.compare_with))
        names.append(("before", BEFORE_RIG))
    routed: list[tuple[str, str, str, subprocess.Popen]] = []  # name, rig, network, process
    for network, endpoint in ROUTER_ENDPOINTS.items() if secured is not None else ():
        echo_rig, controller_rig = f"benchecho{network}", f"benchrig{network}"
        echo = start_echo(behind=secured, router=endpoint, rig=echo_rig)
        routed.append((f"echo-{network}", echo_rig, network, echo))
        controller = start_controller(controller_rig, behind=secured, router=endpoint)
        routed.append((f"steerlab-{network}", controller_rig, network, controller))
    processes += [process for *_, process in routed]
    runs: list[dict[str, float]] = []
    endpoints = (
        SIM_ENDPOINT,
        CONTROLLER_ENDPOINT,
        ECHO_ENDPOINT,
        BEFORE_ENDPOINT,
        DIRECT_ECHO_ENDPOINT,
    )
    try:
        with contextlib.ExitStack() as sessions:
            session = sessions.enter_context(bench_session(*endpoints))
            responders = [
                Responder(session, name, rig, process.pid)
                for (name, rig), process in zip(names, processes[: len(names)], strict=True)
            ]
            if secured is not None:
                by_network = {
                    network: sessions.enter_context(secured.session(network))
                    for network in ROUTER_ENDPOINTS
                }
                responders += [
                    Responder(by_network[network], name, rig, process.pid)
                    for name, rig, network, process in routed
                ]
            for responder in responders:
                responder.warm_up()
            for rep in range(args.reps):
                for rate in args.rate:
                    shift = rep % len(responders)  # every responder goes first in turn
                    for responder in responders[shift:] + responders[:shift]:
                        for publisher in args.publisher:
                            run = round_trip(responder, rate, args.seconds, publisher)
                            print_run(run)
                            runs.append(run)
    finally:
        for process in processes:
            stop(process)
    return runs


def print_trial(name: str, trial: dict[str, float]) -> None:
    print(
        f"{name} sim node over a {trial['simulated_s']:.1f} s trial ({trial['final_state']}, "
        f"{trial['wall_s']:.1f} s wall): {trial['steps']} steps, "
        f"achieved {trial['mean_rate_hz']:.1f} Hz (worst 1 s window "
        f"{trial['min_window_rate_hz']:.1f} Hz), late steps {trial['late_steps']} "
        f"({trial['late_pct']:.3f} %; the bare deadline loop beside it "
        f"{trial['floor_late_pct']:.3f} %), resyncs {trial['resyncs']}, "
        f"fresh torque on {trial['fresh_torque_pct']:.2f} % of steps, "
        f"states lost before the controller {trial['controller_dropped']}; as the sim saw "
        f"it: unanswered {trial['unanswered']} (of which answered late "
        f"{trial['late_answers']}), round trip p99 (median of 1 s windows) "
        f"{trial['round_trip_p99_ms']:.3f} ms; the sim's CPU per step "
        f"{trial['sim_cpu_us_per_step']:.1f} µs (its stepping thread "
        f"{trial['stepping_cpu_us_per_step']:.1f} µs); load average {trial['load']:.1f}",
        flush=True,
    )


def measure(args: argparse.Namespace, secured: SecuredNetwork | None) -> dict:
    """The round trips (`--reps`) and the sim trials (`--trial-reps`) of one phase."""
    runs: list[dict[str, float]] = []
    if args.reps > 0:
        runs = measure_round_trips(args, secured)
        print_summary(runs, args.rate)
    trials: dict[str, list[dict[str, float]]] = {}
    if not args.skip_trial:
        trial_seconds = None if args.full_trial else args.trial_seconds
        versions: list[tuple[str, Path | None]] = [("steerlab", None)]
        if args.compare_with is not None:
            versions.append(("before", args.compare_with))
        trials = {name: [] for name, _ in versions}
        for rep in range(args.trial_reps):
            shift = rep % len(versions)  # every version goes first in turn
            for name, root in versions[shift:] + versions[:shift]:
                trials[name].append(sim_trial(trial_seconds, root))
                print_trial(name, trials[name][-1])
        if args.trial_reps > 1:
            print("sim trials: median [min–max] over the trials")
            for name, ts in trials.items():
                print(
                    f"  {name:13s} late steps {spread([t['late_pct'] for t in ts])} % "
                    f"(floor {spread([t['floor_late_pct'] for t in ts])} %), "
                    f"unanswered {sum(t['unanswered'] for t in ts)} of "
                    f"{sum(t['steps'] for t in ts)} states, CPU per step "
                    f"{spread([t['sim_cpu_us_per_step'] for t in ts])} µs (stepping "
                    f"thread {spread([t['stepping_cpu_us_per_step'] for t in ts])} µs)",
                    flush=True,
                )
    return {"runs": runs, "trials": trials}


def print_tables(results: list[dict], rates: list[float]) -> None:
    """Everything of the run as markdown tables, by phase (the same phase of several lab
    repetitions pooled): median [min–max] over the runs, trials and drives."""
    by_phase: dict[str, list[dict]] = {}
    for result in results:
        by_phase.setdefault(result["phase"], []).append(result)
    print("\n## Round trip state → torque (p99 / echo: each run over the echo's of its rep)")
    print("| phase | rate | responder | p50 [ms] | p99 [ms] | p99 / echo | unanswered |")
    print("|---|---|---|---|---|---|---|")
    for phase, group in by_phase.items():
        for rate in rates:
            runs = [r for g in group for r in g["runs"] if r["rate_hz"] == rate]
            names = list(dict.fromkeys(r["responder"] for r in runs))
            for name in names:
                rs = [r for r in runs if r["responder"] == name]
                floor = [r for r in runs if r["responder"] == echo_of(name)]
                ratios = [r["p99_ms"] / e["p99_ms"] for e, r in zip(floor, rs, strict=True)]
                lost, states = sum(r["unanswered"] for r in rs), sum(r["states"] for r in rs)
                ratio = "–" if name.startswith("echo") else spread(ratios)
                print(
                    f"| {phase} | {rate:.0f} Hz | {name} | {spread([r['p50_ms'] for r in rs])} | "
                    f"{spread([r['p99_ms'] for r in rs])} | {ratio} | {lost} of {states} |"
                )
    print("\n## Sim node over its trials, beside a bare deadline loop (its floor)")
    print("| phase | version | late steps [%] | bare loop [%] | CPU per step [µs] | unanswered |")
    print("|---|---|---|---|---|---|")
    for phase, group in by_phase.items():
        names = list(dict.fromkeys(n for g in group for n in g["trials"]))
        for name in names:
            ts = [t for g in group for t in g["trials"][name]]
            print(
                f"| {phase} | {name} | {spread([t['late_pct'] for t in ts])} | "
                f"{spread([t['floor_late_pct'] for t in ts])} | "
                f"{spread([t['sim_cpu_us_per_step'] for t in ts])} | "
                f"{sum(t['unanswered'] for t in ts)} of {sum(t['steps'] for t in ts)} |"
            )
    drives = [(r["phase"], r["lab"]) for r in results if "error" not in r.get("lab", {"error": 1})]
    if drives:
        print("\n## The lab's own drive (steerlab run recording, console + 3D view in Chromium)")
        print(
            "| phase | steps | late steps [%] | bare loop [%] | stale torque [%] | "
            "unanswered (late) | answered of states | load | CPU [% of a core] |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for phase, d in drives:
            print(
                f"| {phase} | {d['steps']} | {d['late_pct']:.2f} | {d['floor_late_pct']:.2f} | "
                f"{d['stale_pct']:.2f} | {d['unanswered']} ({d['late_answers']}) | "
                f"{d['answered']} of {d['states']} | {d['load']:.1f} | "
                f"{', '.join(f'{k} {v:.0f}' for k, v in d['cpu_pct'].items())} |"
            )
        traced = [(phase, d) for phase, d in drives if "trace_p99_ms" in d]
        if traced:
            print(
                "\n## The lab's drives from their traces, steerlab against the bare echo "
                "answering the same lab (ratio: over the median of the echo's drives with "
                "the same lab settings)"
            )
            print(
                "| phase | answered > 50 ms | ratio | p99 [ms] | ratio | late steps [%] | ratio "
                "| stalls | load | machine idle [%] |"
            )
            print("|---|---|---|---|---|---|---|---|---|---|")
            for phase, d in traced:
                same = phase.replace("answered by steerlab", "answered by echo")
                echo = [e for p, e in traced if p == same and e["responder"] == "echo"]

                def ratio(value: float, name: str, d=d, echo=echo) -> str:
                    if d["responder"] == "echo" or not echo:
                        return "–"
                    floor = float(np.median([e[name] for e in echo]))
                    return f"{value / floor:.2f}" if floor > 0 else "∞" if value else "–"

                print(
                    f"| {phase} | {d['trace_late']} of {d['trace_states']} | "
                    f"{ratio(d['trace_late'], 'trace_late')} | {d['trace_p99_ms']:.2f} | "
                    f"{ratio(d['trace_p99_ms'], 'trace_p99_ms')} | {d['late_pct']:.3f} | "
                    f"{ratio(d['late_pct'], 'late_pct')} | {len(d['stalls'])} | {d['load']:.1f} | "
                    f"{d['machine_idle_pct']:.1f} |"
                )
    sys.stdout.flush()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per run [s]")
    parser.add_argument(
        "--reps", type=int, default=3, help="runs per rate and responder (0: trials only)"
    )
    parser.add_argument(
        "--rate", type=float, action="append", help="state rate [Hz] (repeatable; 1000, 2500)"
    )
    parser.add_argument(
        "--compare-with",
        type=Path,
        metavar="DIR",
        help="also run the controller of the steerlab checkout in DIR (e.g. main before a change)",
    )
    parser.add_argument(
        "--echo-direct",
        action="store_true",
        help="also run a second echo that answers in zenoh's network thread (echo-net)",
    )
    parser.add_argument(
        "--publisher",
        action="append",
        choices=["sleep", "spin"],
        help="how the bench waits for each state's deadline (repeatable, to compare: "
        "spin = sleep(0) for the last 0.3 ms, the default; sleep = the sim node's way)",
    )
    parser.add_argument("--trial-seconds", type=float, default=60.0)
    parser.add_argument("--full-trial", action="store_true", help="drive the whole road")
    parser.add_argument("--trial-reps", type=int, default=1, help="trials per version")
    parser.add_argument("--skip-trial", action="store_true", help="round trips only")
    parser.add_argument(
        "--with-lab",
        action="store_true",
        help="after the phase alone, the same again beside steerlab run recording a drive",
    )
    parser.add_argument(
        "--lab-seconds",
        type=float,
        default=0.0,
        help="the lab's drive lasts at least this long [s] (e.g. 300); the bench waits for it",
    )
    parser.add_argument(
        "--lab-only",
        action="store_true",
        help="with the lab only: no phase without it first",
    )
    parser.add_argument(
        "--lab-nice",
        type=int,
        action="append",
        metavar="N",
        help="the lab's lab.background_nice (repeatable: the lab phases alternate them, "
        "e.g. --lab-nice 10 --lab-nice 0; default: the setting's default)",
    )
    parser.add_argument(
        "--lab-session",
        action="append",
        choices=["own", "shared"],
        help="the lab's lab.background_session: own = the server and the 3D view each in a "
        "session (autogroup) of their own, shared = in the rig's (repeatable, alternating; "
        "default: the setting's)",
    )
    parser.add_argument(
        "--lab-reps", type=int, default=1, help="lab phases per combination of the above"
    )
    parser.add_argument(
        "--browser-nice",
        type=int,
        action="append",
        metavar="N",
        help="start the lab's browser N nicer than the bench, its session's autogroup too (as "
        "a user may: steerlab background --nice N -- chromium; repeatable, "
        "alternating; default 0)",
    )
    parser.add_argument(
        "--browser-plain-nice",
        type=int,
        action="append",
        metavar="N",
        help="also lab phases with the browser at thread niceness N only (nice -n N: with "
        "autogroup on, no weight against other sessions; repeatable)",
    )
    parser.add_argument(
        "--console-view",
        action="append",
        choices=["shown", "paused"],
        help="the console's 3D view during the lab's drive: shown (the default) or paused "
        "(its Pause button; repeatable, alternating)",
    )
    parser.add_argument(
        "--lab-compare-with",
        type=Path,
        metavar="DIR",
        help="also run the lab (its server, 3D view, sim and controller) from the steerlab "
        "checkout in DIR, alternating with this one (a before/after of the lab's drive)",
    )
    parser.add_argument(
        "--lab-responder",
        action="append",
        choices=["steerlab", "echo"],
        help="who answers the lab drive's states: steerlab (its steerlab controller, the "
        "default) or echo (the bare zenoh echo in its place: the drive's same-run floor; "
        "repeatable, alternating)",
    )
    parser.add_argument(
        "--tls",
        action="store_true",
        help="also measure through a steerlab router over TCP and over mutual TLS (with login)",
    )
    parser.add_argument(
        "--realtime", type=int, metavar="N", help="SCHED_FIFO priority N for all processes"
    )
    parser.add_argument(
        "--nice", type=int, default=0, help="niceness change for the bench and all it starts"
    )
    args = parser.parse_args()
    args.rate = args.rate or [1000.0, 2500.0]
    args.publisher = args.publisher or ["spin"]
    quiet_interpreter()  # the publisher's timer slack at 1 µs, as the sim node's
    if args.nice:
        os.nice(args.nice)
    if args.realtime is not None:
        REALTIME.extend(["--realtime-priority", str(args.realtime)])
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
    load = os.getloadavg()[0]
    print(
        f"bench_rig: {os.cpu_count()} CPUs, load average {load:.2f}, "
        f"python {sys.version.split()[0]}, SCHED_FIFO {args.realtime or 'off'}, "
        f"niceness {os.nice(0)}, "
        f"lab beside {'on' if args.with_lab or args.lab_only else 'off'}, "
        f"router TCP/TLS {'on' if args.tls else 'off'}",
        flush=True,
    )
    per_run = 2 * len(args.rate) * len(args.publisher) * (args.seconds + 2.8)
    drive = args.reps * per_run + 30 + (0 if args.skip_trial else args.trial_seconds * 1.5)
    drive = max(drive, args.lab_seconds)
    phases: list[tuple[str, dict | None]] = [] if args.lab_only else [("alone", None)]
    if args.with_lab or args.lab_only:
        labs = [
            {
                "background_nice": nice,
                "background_session": session,
                "browser_nice": browser,
                "browser_plain_nice": plain,
                "view_paused": paused,
                "responder": responder,
                "root": root,
            }
            for root in [None, *([args.lab_compare_with] if args.lab_compare_with else [])]
            for paused in [v == "paused" for v in args.console_view or ["shown"]]
            for nice in args.lab_nice or [None]
            for session in [None if s is None else s == "own" for s in args.lab_session or [None]]
            for browser, plain in [(n, False) for n in args.browser_nice or [0]]
            + [(n, True) for n in args.browser_plain_nice or []]
            for responder in args.lab_responder or ["steerlab"]
        ]
        for rep in range(args.lab_reps):
            shift = rep % len(labs)  # every combination goes first in turn
            for lab in labs[shift:] + labs[:shift]:
                nice, session, browser, plain, paused, responder, root = lab.values()
                label = "default" if nice is None else str(nice)
                if session is not None:
                    label += f", {'own sessions' if session else 'one session'}"
                if args.browser_nice or args.browser_plain_nice:
                    label += f", browser {'nice -n' if plain else 'autogroup nice'} {browser}"
                if args.console_view:
                    label += f", 3D view {'paused' if paused else 'shown'}"
                if args.lab_compare_with:
                    label += f", lab from {root or 'this checkout'}"
                if args.lab_responder:
                    label += f"; answered by {responder}"
                phases.append((f"beside the lab (background nice {label})", lab))
    results: list[dict] = []
    for phase, lab_options in phases:
        print(f"== {phase}; load average {os.getloadavg()[0]:.1f}", flush=True)
        with (
            LabBeside(drive, **lab_options)
            if lab_options is not None
            else contextlib.nullcontext() as lab,
            SecuredNetwork() if args.tls else contextlib.nullcontext() as secured,
        ):
            result = {"phase": phase, **measure(args, secured)}
            if lab is not None:
                time.sleep(1.2)
                result["lab"] = lab.report()
                print_lab("the lab's own", result["lab"])
        if lab is not None:
            result["lab"].update(lab.trace_figures)
            print_trace("the lab's own", lab.trace_figures)
        results.append(result)
    print_tables(results, args.rate)
    return 0


if __name__ == "__main__":
    sys.exit(main())
