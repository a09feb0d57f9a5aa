"""The controller node: answers every vehicle state with a safe guidance torque.

Subscribes to `vehicle/state` and `trial/command`; for each state it computes the torque of
the trial's law with its parameters (the start command's `controller.drive.DriveSpec`) with
the compiled code behind `controller.guidance.guidance_torque` (man → 0) on the state's
course (the front-axle centre's direction of travel; a sender that only knows the body
heading sends that as the course, and the health's `course_source` says "heading"), on the
drive's lane width: a state whose lane width differs from the drive's is refused (zero
torque, flag `WIDTH_MISMATCH`, logged and counted), never averaged or silently preferred.
It passes the torque through the safety layer (`controller.safety`), drives the motor
backend, and publishes a `GuidanceCommand` on `guidance/torque` echoing the state's `seq`
and `t` and the law that answered, all inside the zenoh callback, which runs in zenoh's own
network thread (no thread hand-off on the hot path). A main loop ticks every `tick_period`
while it has work: the watchdog (which publishes its ramp to zero), the motor's `poll` (a
hardware wheel's angle goes out on `wheel/state`), and once a second `health/controller`.
While states flow to a motor that needs no polling, it sleeps until the watchdog could
trip instead, and once a tripped watchdog has ramped the torque to zero, until the next
state wakes it, so that the only thread wanting the interpreter at 1 kHz is the one
answering states (see `docs/rig.md`, "Timing and safety").

`main(config, rig, ...)` knows nothing of argument parsing (`backend/commands/controller.py`
does that). SIGINT/SIGTERM end it cleanly: torque to zero first, then the session closes.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import deque
from dataclasses import astuple, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.drive import DriveSpec
from controller.guidance import (
    DEFAULT_VEHICLE_WIDTH,
    REFERENCE_PARAMS,
    TLC_PARAMS,
    reference_torque_jit,
    tlc_torque_jit,
)
from controller.health import (
    MalformedInputs,
    RateLimitedLog,
    quiet_interpreter,
    realtime_priority,
    stop_event,
    tell_supervisor_ready,
)
from controller.messages import (
    GuidanceCommand,
    GuidanceFlags,
    Health,
    TrialCommand,
    VehicleState,
    WheelState,
)
from controller.motors.base import MotorBackend
from controller.rig_trace import TRACE_STATE, rig_trace
from controller.safety import SafetyFilter, SafetyLimits
from controller.vehicle import front_axle_speed, path_curvature
from controller.vocabulary import check_law
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TRIAL_COMMAND,
    VEHICLE_STATE,
    WHEEL_STATE,
    health_key,
    in_network_thread,
    key,
    real_time_publisher,
)

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("steerlab.controller")

# `GuidanceFlags` as plain ints on the hot path (IntFlag arithmetic costs a microsecond).
_INVALID_INPUT = int(GuidanceFlags.INVALID_INPUT)
_WIDTH_MISMATCH = int(GuidanceFlags.WIDTH_MISMATCH)
_RATE_LIMITED = int(GuidanceFlags.RATE_LIMITED)
_WATCHDOG = int(GuidanceFlags.WATCHDOG)

NODE = "controller"

STOP_POLL_PERIOD = 0.1
"""Longest sleep of the main loop before it looks at its stop event again [s]."""


@dataclass(frozen=True)
class ControllerOptions:
    """How the controller node runs."""

    law: str | None = None
    """Fixed law ("man", "ref", "tlc", default parameters) overriding the trial commands'
    drives; None = follow them. (The sim refuses torques of a law that is not its trial's.)"""
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    """Safety limits (saturation, rate limit, watchdog)."""
    vehicle_width: float = DEFAULT_VEHICLE_WIDTH
    """Front track used for TLC [m]."""
    tick_period: float = 0.001
    """Period of the watchdog / motor-poll loop [s]."""
    health_period: float = 1.0
    """Period of `health/controller` [s]."""

    def __post_init__(self) -> None:
        if self.law is not None:
            object.__setattr__(self, "law", check_law(self.law))
        for name in ("vehicle_width", "tick_period", "health_period"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")


def _course_source(from_heading: bool | None) -> str:
    """What the last usable state's course was: "course" (the front axle's direction of
    travel), "heading" (a sender that only knows the body heading sent it as the course:
    the guidance then ignores the sideslip) or "none" yet."""
    if from_heading is None:
        return "none"
    return "heading" if from_heading else "course"


class ControllerCore:
    """Everything the node does, minus zenoh and clocks: call it with payloads and `now`.

    Not thread-safe; the node serialises calls with a lock.
    """

    def __init__(self, options: ControllerOptions, motor: MotorBackend, start: float) -> None:
        self.options = options
        self.motor = motor
        self.safety = SafetyFilter(options.limits)
        self.drive: DriveSpec | None = None
        """The running trial's drive (None before the first start: man, or the fixed law,
        on the state's lane width)."""
        self.law = "man"
        self._law_parameters: tuple[float, ...] = ()
        self._set_law(None)
        self._drive_answered = False
        """Whether a state was answered with the current drive (then a restart of `seq` is
        the next trial's)."""
        self.start = start
        self.last_state: VehicleState | None = None
        self.dropped_states = 0
        self.states = 0
        self.answers = 0
        self.rate_limited = 0
        self.law_errors = 0
        self.width_mismatches = 0
        self.heading_only_states = 0
        self.course_from_heading: bool | None = None
        self.wheel_seq = 0
        self._inputs = MalformedInputs(log)
        self._log_mismatch = RateLimitedLog(log)
        self._log_law_error = RateLimitedLog(log)
        self._latencies: deque[float] = deque(maxlen=100_000)
        self._window_start = start
        self._window_states = 0
        self._window_ticks = 0
        self._output_torque = 0.0
        self._last_state_received: float | None = None

    # -- the hot path -------------------------------------------------------------------

    def _set_law(self, drive: DriveSpec | None) -> None:
        """Take `drive` (None: no trial yet) and the law answering from now on (the fixed
        law, else the drive's, else man) with its parameters as the compiled law's floats."""
        self.drive = drive
        self.law = self.options.law or (drive.law if drive is not None else "man")
        use_drive = drive is not None and drive.law == self.law
        if self.law == "ref":
            params = drive.reference_params if use_drive else REFERENCE_PARAMS
        elif self.law == "tlc":
            params = drive.tlc_params if use_drive else TLC_PARAMS
        else:
            params = None
        # The parameter classes list their fields in the compiled laws' order (t_lha, P, D,
        # K_pbg and φ, θ, γ, λ, K_cbg).
        self._law_parameters = () if params is None else tuple(float(v) for v in astuple(params))

    def law_torque(self, state: VehicleState) -> tuple[float, int]:
        """(raw torque of the active law [N·m], `GuidanceFlags` bits refusing the state or 0).

        The compiled laws of `controller.guidance` (the code behind `guidance_torque`, and
        the batch simulation's) called with floats: no arrays, no error-state context on
        the hot path.
        """
        lateral_offset = state.lateral_offset
        course_error = state.course_error
        speed = state.speed
        yaw_rate = state.yaw_rate
        road_curvature = state.road_curvature
        lane_width = state.lane_width
        heading_error = state.heading_error
        isfinite = math.isfinite
        if not (
            isfinite(lateral_offset)
            and isfinite(heading_error)
            and isfinite(course_error)
            and isfinite(speed)
            and isfinite(yaw_rate)
            and isfinite(road_curvature)
            and isfinite(lane_width)
        ):
            return 0.0, _INVALID_INPUT
        drive = self.drive
        if drive is not None:
            if abs(lane_width - drive.lane_width) > 1e-9:
                self.width_mismatches += 1
                self._log_mismatch(
                    "refused state %d: its lane width %.3f m is not the trial's %.3f m",
                    state.seq,
                    lane_width,
                    drive.lane_width,
                )
                return 0.0, _WIDTH_MISMATCH
            lane_width = drive.lane_width
        from_heading = math.isnan(state.lateral_velocity)  # `VehicleState.course_from_heading`
        self.course_from_heading = from_heading
        if from_heading:
            self.heading_only_states += 1
        law = self.law
        if law == "man":
            return 0.0, 0
        # The laws take the front-axle centre's course, speed and path curvature
        # (`controller.vehicle.front_axle_motion`, here on floats).
        sideslip = course_error - heading_error
        axle_speed = front_axle_speed(speed, sideslip)
        curvature = path_curvature(yaw_rate, axle_speed)
        if law == "tlc":
            torque = tlc_torque_jit(
                lateral_offset,
                course_error,
                axle_speed,
                curvature,
                road_curvature,
                lane_width,
                self.options.vehicle_width,
                sideslip,
                *self._law_parameters,
            )
        else:
            torque = reference_torque_jit(
                lateral_offset,
                course_error,
                axle_speed,
                curvature,
                road_curvature,
                *self._law_parameters,
            )
        if not isfinite(torque):
            self.law_errors += 1
            self._log_law_error("guidance law gave %r on state %d", torque, state.seq)
            return 0.0, _INVALID_INPUT
        return torque, 0

    def handle_state(self, payload: Any, now: float) -> GuidanceCommand | None:
        """Answer one `vehicle/state` payload; None (and counted) when it is malformed."""
        state = self._inputs.decode(VehicleState, payload, "vehicle state")
        if state is None:
            return None
        previous = self.last_state
        if previous is not None and state.seq > previous.seq + 1:
            self.dropped_states += state.seq - previous.seq - 1
        if previous is not None and state.seq < previous.seq and self._drive_answered:
            # A new trial's states (seq starts again) before its start command reached us:
            # the last trial's drive is not this one's, so none until the command comes (the
            # sim applies no torque of the wrong law meanwhile).
            self._set_law(None)
        self._drive_answered = self.drive is not None
        self.last_state = state
        self._last_state_received = now
        self.states += 1
        self._window_states += 1
        demand, refused = self.law_torque(state)
        decision = self.safety.apply(now, demand, valid=not refused)
        flags = decision.flags
        if flags & _RATE_LIMITED:
            self.rate_limited += 1
        applied = self.motor.command(decision.torque, now)
        self._output_torque = applied
        self.answers += 1
        flags |= refused & _WIDTH_MISMATCH
        if self.motor.fault is not None:
            flags |= _WATCHDOG  # the motor is lost: no torque reaches the wheel
        return GuidanceCommand.answer(state.seq, state.t, applied, self.law, flags)

    @property
    def malformed(self) -> int:
        """Messages that did not decode [count]."""
        return self._inputs.count

    def record_latency(self, seconds: float) -> None:
        self._latencies.append(seconds)

    # -- commands, watchdog, health -------------------------------------------------------

    def handle_trial_command(self, payload: Any, now: float) -> GuidanceCommand | None:
        """Apply a `trial/command`; returns a zero command to publish on an e-stop."""
        command = self._inputs.decode(TrialCommand, payload, "trial command")
        if command is None:
            return None
        if command.action == "estop":
            decision = self.safety.estop(now)
            self._output_torque = self.motor.command(0.0, now)
            log.warning("emergency stop: guidance torque zero until reset")
            return self._command_for_last_state(decision.torque, decision.flags)
        if command.action == "reset":
            self.safety.reset()
            log.info("emergency stop cleared")
        elif command.action == "start":
            self._set_law(command.drive)
            self._drive_answered = False
            log.info(
                "trial %s: law %s %s on %g m",
                command.trial_id,
                self.law,
                dict(command.drive.parameters) if self.law == command.drive.law else "(fixed)",
                command.drive.lane_width,
            )
        return None

    def _command_for_last_state(self, torque: float, flags: int) -> GuidanceCommand:
        state = self.last_state
        seq, t = (state.seq, state.t) if state is not None else (0, 0.0)
        return GuidanceCommand(seq, t, torque, self.law, flags)

    def next_tick(self, now: float) -> float:
        """When the main loop must tick next, after a tick at `now`: in `tick_period` while
        the motor is polled or a tripped watchdog ramps the torque down; while states flow,
        when the watchdog could trip; `math.inf` when the watchdog has tripped and the
        torque is zero (nothing to do until a fresh state, whose arrival wakes the loop:
        `main`)."""
        tick = now + self.options.tick_period
        if self.motor.measures_wheel:
            return tick
        if self.safety.watchdog_active and self.safety.output == 0.0:
            return math.inf
        received = self._last_state_received
        if received is None:
            return tick
        return max(tick, received + self.options.limits.watchdog_timeout)

    def tick(self, now: float) -> tuple[GuidanceCommand | None, WheelState | None]:
        """Watchdog and motor service; returns what to publish."""
        self._window_ticks += 1
        command = None
        decision = self.safety.tick(now)
        if decision is not None:
            self._output_torque = self.motor.command(decision.torque, now)
            command = self._command_for_last_state(self._output_torque, decision.flags)
        reading = self.motor.poll(now)
        wheel = None
        if reading is not None:
            wheel = WheelState(
                self.wheel_seq, now - self.start, reading.angle, reading.angular_rate
            )
            self.wheel_seq += 1
        return command, wheel

    def health(self, now: float) -> Health:
        """The health report; rates and latencies cover the time since the last report."""
        window = max(now - self._window_start, 1e-9)
        latencies = np.array(self._latencies, dtype=float) * 1e3
        self._latencies.clear()
        if latencies.size:
            p50, p99 = np.percentile(latencies, [50.0, 99.0])
            worst = float(latencies.max())
        else:
            p50 = p99 = worst = math.nan
        values = {
            "law": self.law,
            "motor": self.motor.name,
            "motor_fault": self.motor.fault,
            "state_rate_hz": self._window_states / window,
            "loop_rate_hz": self._window_ticks / window,
            "latency_p50_ms": float(p50),
            "latency_p99_ms": float(p99),
            "latency_max_ms": worst,
            "states": self.states,
            "answers": self.answers,
            "dropped_states": self.dropped_states,
            "malformed": self.malformed,
            "watchdog_trips": self.safety.watchdog_trips,
            "watchdog_active": self.safety.watchdog_active,
            "saturations": self.safety.saturations,
            "rate_limited": self.rate_limited,
            "invalid_inputs": self.safety.invalid_inputs,
            "law_errors": self.law_errors,
            "width_mismatches": self.width_mismatches,
            "course_source": _course_source(self.course_from_heading),
            "heading_only_states": self.heading_only_states,
            "estop": self.safety.estopped,
            "torque": self._output_torque,
            "realtime_priority": realtime_priority(),
        }
        self._window_start = now
        self._window_states = 0
        self._window_ticks = 0
        return Health(NODE, now - self.start, values)

    def shutdown(self, now: float) -> GuidanceCommand:
        """Torque to zero (first thing on the way out); returns the zero to publish."""
        self._output_torque = self.motor.command(0.0, now)
        return self._command_for_last_state(0.0, GuidanceFlags.WATCHDOG)


def main(
    config: zenoh.Config,
    rig: str,
    *,
    motor: MotorBackend,
    options: ControllerOptions | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run the controller node until `stop` is set (or SIGINT/SIGTERM); returns 0."""
    import zenoh

    options = options or ControllerOptions()
    stop = stop_event(stop)
    clock = time.perf_counter
    core = ControllerCore(options, motor, clock())
    lock = threading.Lock()
    wake = threading.Event()
    """Set by the first state after the watchdog tripped: the main loop may be idle."""

    with zenoh.open(config) as session, motor:
        torque_publisher = real_time_publisher(session, key(rig, GUIDANCE_TORQUE))
        wheel_publisher = session.declare_publisher(
            key(rig, WHEEL_STATE), priority=zenoh.Priority.REAL_TIME, express=True
        )
        health_publisher = session.declare_publisher(health_key(rig, NODE))

        trace = rig_trace(NODE, state=TRACE_STATE)

        def on_state(sample: zenoh.Sample) -> None:
            received = clock()
            with lock:
                idle = core.safety.watchdog_active  # the main loop may be waiting for this
                command = core.handle_state(sample.payload, received)
                if command is not None:
                    torque_publisher.put(command.to_bytes())
                    answered = clock()
                    core.record_latency(answered - received)
                    if trace is not None:
                        trace.state.add(command.seq, received, answered)
            if idle:
                wake.set()

        def on_command(sample: zenoh.Sample) -> None:
            with lock:
                command = core.handle_trial_command(sample.payload, clock())
                if command is not None:
                    torque_publisher.put(command.to_bytes())

        session.declare_subscriber(key(rig, VEHICLE_STATE), in_network_thread(on_state))
        session.declare_subscriber(key(rig, TRIAL_COMMAND), on_command)
        log.info(
            "controller on rig %s: law %s, motor %s",
            rig,
            options.law or "from trial commands (man until then)",
            motor.name,
        )

        next_tick = clock()
        next_health = next_tick + options.health_period
        quiet_interpreter()
        tell_supervisor_ready()
        try:
            while not stop.is_set():
                due = min(next_tick, next_health)
                delay = due - clock()
                woken = delay <= 0 or wake.wait(min(delay, STOP_POLL_PERIOD))
                if not woken and clock() < due:
                    continue  # only a look at `stop`
                wake.clear()
                now = clock()
                with lock:
                    command, wheel = core.tick(now)
                    if command is not None:
                        torque_publisher.put(command.to_bytes())
                    if wheel is not None:
                        wheel_publisher.put(wheel.to_bytes())
                    if now >= next_health:
                        health_publisher.put(core.health(now).to_bytes())
                        next_health = now + options.health_period
                    next_tick = core.next_tick(now)
        finally:
            with lock:
                zero = core.shutdown(clock())
                with contextlib.suppress(zenoh.ZError):
                    torque_publisher.put(zero.to_bytes())
            if trace is not None:
                trace.save()
            log.info("controller stopped: torque zero")
    return 0
