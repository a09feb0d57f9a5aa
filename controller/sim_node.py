"""The sim node: one trial at a time, stepped in real time, over zenoh.

It owns time for a trial. On a `trial/command` "start" it builds a
`controller.simulation.TrialRun` from the command's drive (`controller.drive.DriveSpec`: the
road, the lane width, the speed, the seed) and steps it at `rate` (1 kHz default) on absolute
monotonic deadlines (a sleep to each; `_Schedule`), publishing `vehicle/state` after every
step, `telemetry` rows sampled at 100 Hz in small batches, and `trial/status` a few times a
second and on every change. Each step applies the latest `guidance/torque` with zero-order
hold, but only if it is fresh: it must answer a state of this trial at most
`torque_staleness` old (in trial time) and come from the trial's law (the `GuidanceCommand`
echoes which law answered; another law's torque counts as `wrong_law_steps`), else the
demand is zero. A controller that refuses the trial's states because their lane width is not
the command's (flag `WIDTH_MISMATCH`) ends the trial as an error at once. The sim never trusts a
torque: the demand passes through its own `controller.safety.SafetyFilter` (saturation and
rate limit in trial time, the same `SafetyLimits` as the controller's) before it reaches the
simulated wheel, and the clipped and rate-limited steps are counted in `health/sim`, so no
message on `guidance/torque` can put more than the limit on the wheel. Every telemetry row
carries `safety_flags`: the flags of the torques applied since the previous row (the
controller's, and the sim's own filter's), plus `STALE_TORQUE` for steps without a fresh
one; the trial status counts the time without a fresh torque (`unguided_time`) and the time
the controller's safety layer forced it to zero (`forced_zero_time`). With
`driver="wheel"` a person steers a hardware wheel: the angle from `wheel/state` replaces the
wheel model (its motor is driven by the controller node's own safety layer).
"stop" ends a trial as stopped, "abort" and "estop" as aborted; "reset" returns to idle.
`health/sim` (achieved step rate, late steps, stale torques, ...) goes out once a second.

`SimCore` is the node minus zenoh and clocks, so the trial logic is testable step by step;
`main(config, rig, ...)` wires it to a session and the real-time schedule.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from controller.health import (
    MalformedInputs,
    quiet_interpreter,
    realtime_priority,
    stop_event,
    tell_supervisor_ready,
)
from controller.messages import (
    FORCED_ZERO_FLAGS,
    GuidanceCommand,
    GuidanceFlags,
    Health,
    Telemetry,
    TrialCommand,
    TrialStatus,
    VehicleState,
    WheelState,
)
from controller.rig_trace import TRACE_STEP, TRACE_TORQUE, rig_trace
from controller.safety import SafetyFilter, SafetyLimits
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TELEMETRY,
    TRIAL_COMMAND,
    TRIAL_STATUS,
    VEHICLE_STATE,
    WHEEL_STATE,
    NamedPublisher,
    health_key,
    key,
    real_time_publisher,
)

if TYPE_CHECKING:
    import zenoh

    from controller.road import Road

log = logging.getLogger("steerlab.sim")

NODE = "sim"
TORQUE_RING = 1024
"""Torques zenoh keeps for the stepping thread between two steps (the newest; a stall of
more than a second of answers loses the oldest, which only the round-trip count reads)."""
DRIVERS = ("model", "wheel")

# The flags as plain ints for the step (IntFlag arithmetic costs a microsecond an operation).
_FORCED_ZERO = int(FORCED_ZERO_FLAGS)
_STALE_TORQUE = int(GuidanceFlags.STALE_TORQUE)
_SATURATED = int(GuidanceFlags.SATURATED)
_RATE_LIMITED = int(GuidanceFlags.RATE_LIMITED)
_WIDTH_MISMATCH = int(GuidanceFlags.WIDTH_MISMATCH)


class WireState(NamedTuple):
    """The vehicle state of one step as it goes on the wire: its `seq` and the encoded
    `VehicleState` payload (`VehicleState.pack`, straight from the kernel's floats)."""

    seq: int
    payload: bytes


@dataclass(frozen=True)
class SimOptions:
    """How the sim node runs."""

    rate: float = 1000.0
    """Simulation step rate [Hz]; the step is 1/rate of simulated time."""
    telemetry_rate: float = 100.0
    """Telemetry sample rate [Hz] (a divisor of `rate`)."""
    telemetry_batch: int = 10
    """Telemetry rows per message [-]."""
    status_rate: float = 4.0
    """Periodic `trial/status` rate while running [Hz]."""
    torque_staleness: float = 0.020
    """Oldest answered state whose guidance torque is still applied [s] (trial time)."""
    wheel_staleness: float = 0.050
    """Oldest `wheel/state` still counted fresh [s] (wall time); older → held, counted."""
    driver: str = "model"
    """"model" (simulated driver) or "wheel" (a person on a hardware wheel)."""
    health_period: float = 1.0
    """Period of `health/sim` [s]."""
    spin: float = 0.0
    """Busy-wait margin before each deadline [s] (sleep covers the rest). 0 by default:
    with the thread's timer slack at 1 µs a sleep ends close enough, and a spin burns a
    quarter of a core at 1 kHz that the controller and zenoh on the same machine need."""
    resync_after: float = 0.050
    """When this far behind schedule, restart the schedule instead of catching up [s]."""
    roads_dir: Path | None = None
    """Where roads are looked up by name; None = the shipped `data/roads/`."""
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    """Torque saturation and rate limit applied to every guidance torque (the controller's
    limits: the sim enforces them again, in trial time)."""
    lsl: bool = False
    """Publish the vehicle state and trial markers as LSL streams (`controller.lsl`)."""

    def __post_init__(self) -> None:
        for name in (
            "rate",
            "telemetry_rate",
            "status_rate",
            "torque_staleness",
            "wheel_staleness",
            "health_period",
            "resync_after",
        ):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")
        if not math.isfinite(self.spin) or self.spin < 0:
            raise ValueError(f"spin must be >= 0 s, got {self.spin!r}")
        if self.telemetry_rate > self.rate:
            raise ValueError("telemetry_rate cannot exceed the step rate")
        ratio = self.rate / self.telemetry_rate
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"rate {self.rate} Hz must be a multiple of telemetry_rate {self.telemetry_rate}"
            )
        if not isinstance(self.telemetry_batch, int) or self.telemetry_batch < 1:
            raise ValueError(f"telemetry_batch must be an integer >= 1, got {self.telemetry_batch}")
        if self.driver not in DRIVERS:
            raise ValueError(f"driver must be one of {DRIVERS}, got {self.driver!r}")

    @property
    def period(self) -> float:
        """Step period [s]."""
        return 1.0 / self.rate

    @property
    def steps_per_row(self) -> int:
        return round(self.rate / self.telemetry_rate)


@dataclass
class _Trial:
    command: TrialCommand
    run: Any  # controller.simulation.TrialRun
    safety: SafetyFilter
    """The sim's own torque limiter for this trial (starts from zero torque)."""
    seq: int = 0
    unguided_steps: int = 0
    """Steps of this trial with no fresh guidance torque (the controller was silent)."""
    forced_zero_steps: int = 0
    """Steps whose fresh torque the safety layer forced to (or towards) zero."""
    row_flags: int = 0
    """`GuidanceFlags` of the steps since the last telemetry row (OR-ed)."""

    @property
    def law(self) -> str:
        return self.command.drive.law


class SimCore:
    """The sim node's trial logic without zenoh or clocks (`now` is passed in).

    Callbacks may call `handle_torque` / `handle_wheel` from other threads (they only swap
    one reference); everything else belongs to the stepping thread.
    """

    def __init__(self, options: SimOptions, start: float = 0.0) -> None:
        from controller.telemetry_schema import TELEMETRY_COLUMNS

        self.options = options
        self.columns: tuple[str, ...] = tuple(TELEMETRY_COLUMNS)
        self.trial: _Trial | None = None
        self.status = TrialStatus(None, "idle")
        self._roads: dict[str, Road] = {}
        self._latest_torque: GuidanceCommand | None = None
        self._latest_wheel: tuple[float, WheelState] | None = None
        self._rows: list[tuple[Any, ...]] = []
        self._inputs = MalformedInputs(log)
        self.start = start
        self.steps = 0
        self.fresh_torque_steps = 0
        self.stale_torque_steps = 0
        self.stale_wheel_steps = 0
        self.clamped_torque_steps = 0
        """Steps whose guidance torque was above the torque limit and clipped [count]."""
        self.rate_limited_torque_steps = 0
        """Steps whose guidance torque changed faster than the rate limit allows [count]."""
        self.wrong_law_steps = 0

    # -- inputs from other nodes ---------------------------------------------------------

    @property
    def malformed(self) -> int:
        """Messages that did not decode [count]."""
        return self._inputs.count

    def handle_torque(self, payload: Any) -> GuidanceCommand | None:
        """Keep a `guidance/torque` as the latest; returns it (None when malformed)."""
        command = self._inputs.decode(GuidanceCommand, payload, "guidance torque")
        if command is not None:
            self._latest_torque = command
        return command

    def handle_wheel(self, payload: Any, now: float) -> None:
        wheel = self._inputs.decode(WheelState, payload, "wheel state")
        if wheel is not None:
            self._latest_wheel = (now, wheel)

    def parse_command(self, payload: Any) -> TrialCommand | None:
        return self._inputs.decode(TrialCommand, payload, "trial command")

    # -- trial life cycle ----------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self.trial is not None

    def road(self, name: str) -> Road:
        from controller.road import load_road

        if name not in self._roads:
            self._roads[name] = load_road(name, self.options.roads_dir)
        return self._roads[name]

    def _set_status(self, state: str, message: str = "") -> TrialStatus:
        trial = self.trial
        if trial is not None:
            t, s = trial.run.t, trial.run.vehicle_state_values()[1]
            trial_id = trial.command.trial_id
            progress = self.progress()
            unguided = trial.unguided_steps * self.options.period
            forced_zero = trial.forced_zero_steps * self.options.period
        else:
            trial_id, t, s, progress, unguided, forced_zero = (
                self.status.trial_id,
                self.status.t,
                self.status.s,
                self.status.progress,
                self.status.unguided_time,
                self.status.forced_zero_time,
            )
        token = trial.command.run_token if trial is not None else self.status.run_token
        self.status = TrialStatus(
            trial_id, state, t, s, progress, message, unguided, forced_zero, token
        )
        return self.status

    def progress(self) -> float:
        trial = self.trial
        if trial is None:
            return self.status.progress
        done = trial.run.progress
        if trial.command.duration is not None:
            done = max(done, trial.run.t / trial.command.duration)
        return min(max(done, 0.0), 1.0)

    def handle_command(self, command: TrialCommand, now: float) -> list[Any]:
        """Apply a trial command; returns the messages to publish (status, telemetry)."""
        if command.action == "start":
            if self.running:
                log.warning(
                    "start of %s ignored: trial %s is running",
                    command.trial_id,
                    self.trial.command.trial_id,
                )
                return [self._set_status("running", "start ignored: a trial is running")]
            return [self._start(command, now)]
        if command.action in ("stop", "abort", "estop"):
            if not self.running:
                if command.action == "estop":
                    return [self._set_status(self.status.state, "emergency stop")]
                return []
            state = "stopped" if command.action == "stop" else "aborted"
            message = "emergency stop" if command.action == "estop" else f"{command.action} command"
            return self._end(state, message)
        # reset
        out = self._end("aborted", "reset") if self.running else []
        self.status = TrialStatus(None, "idle")
        return [*out, self.status]

    def _start(self, command: TrialCommand, now: float) -> TrialStatus:
        from controller.simulation import TrialRun, TrialSpec

        if self.options.driver == "wheel" and self._latest_wheel is None:
            self.status = TrialStatus(
                command.trial_id,
                "error",
                message="no wheel/state received",
                run_token=command.run_token,
            )
            return self.status
        drive = command.drive
        try:
            spec = TrialSpec(participant=command.participant or "", drive=drive)
            run = TrialRun(spec, self.road(drive.road), dt=self.options.period)
        except (ValueError, OSError, KeyError) as error:
            log.error("cannot start trial %s: %s", command.trial_id, error)
            self.status = TrialStatus(
                command.trial_id, "error", message=str(error), run_token=command.run_token
            )
            return self.status
        self.trial = _Trial(command, run, SafetyFilter(self.options.limits))
        self._latest_torque = None  # never apply an answer to a previous trial's state
        self._rows = []
        log.info(
            "trial %s started: law %s, %s m, %s, road %s, %.2f m/s",
            command.trial_id,
            drive.law,
            drive.lane_width,
            drive.kind,
            drive.road,
            drive.speed,
        )
        return self._set_status("running")

    def _end(self, state: str, message: str) -> list[Any]:
        out: list[Any] = []
        if self._rows:
            out.append(Telemetry(self.columns, tuple(self._rows), self._run_token()))
            self._rows = []
        status = self._set_status(state, message)
        out.append(status)
        log.info("trial %s %s: %s", status.trial_id, state, message)
        self.trial = None
        return out

    # -- stepping --------------------------------------------------------------------------

    def _run_token(self) -> str | None:
        return self.trial.command.run_token if self.trial is not None else None

    def vehicle_state(self) -> VehicleState:
        """The running trial's current state as a message."""
        trial = self.trial
        return VehicleState(trial.seq, *trial.run.vehicle_state_values())

    def wire_state(self) -> WireState:
        """The running trial's current state, encoded for `vehicle/state`."""
        trial = self.trial
        return WireState(trial.seq, VehicleState.pack(trial.seq, *trial.run.vehicle_state_values()))

    def sample_row(self) -> Telemetry | None:
        """Record a telemetry row when due; returns a full batch to publish."""
        if self.trial.seq % self.options.steps_per_row != 0:
            return None
        row = self.trial.run.telemetry_row()
        row["safety_flags"] = self.trial.row_flags
        self.trial.row_flags = 0
        self._rows.append(tuple(row[c] for c in self.columns))
        if len(self._rows) >= self.options.telemetry_batch:
            batch = Telemetry(self.columns, tuple(self._rows), self._run_token())
            self._rows = []
            return batch
        return None

    def guidance_for_step(self) -> float:
        """The guidance torque for this step: the zero-order-held torque if it answers a
        fresh state, else 0, through the trial's `SafetyFilter` (so within the torque limit,
        and changing no faster than the rate limit allows, in trial time)."""
        command = self._latest_torque
        trial = self.trial
        if command is not None and command.law != trial.law:
            self.wrong_law_steps += 1
            command = None
        t = trial.run.t
        if (
            command is not None
            and command.seq <= trial.seq
            and -1e-9 <= t - command.t <= self.options.torque_staleness + 1e-9
            and math.isfinite(command.torque)
        ):
            self.fresh_torque_steps += 1
            flags = command.flags
            if flags & _FORCED_ZERO:
                trial.forced_zero_steps += 1
            demand = command.torque
        else:
            self.stale_torque_steps += 1
            trial.unguided_steps += 1
            flags = _STALE_TORQUE
            demand = 0.0
        torque, applied = trial.safety.apply(t, demand)
        trial.row_flags |= flags | applied
        if applied & _SATURATED:
            self.clamped_torque_steps += 1
        if applied & _RATE_LIMITED:
            self.rate_limited_torque_steps += 1
        return torque

    def wheel_for_step(self, now: float) -> float | None:
        if self.options.driver != "wheel":
            return None
        received, wheel = self._latest_wheel
        if now - received > self.options.wheel_staleness:
            self.stale_wheel_steps += 1
        return wheel.angle if math.isfinite(wheel.angle) else 0.0

    def step(self, now: float) -> list[Any]:
        """Advance the running trial one step; returns the messages to publish, in order
        (the state as a `WireState`, then a telemetry batch when one is full, then the
        final status when the trial ends)."""
        trial = self.trial
        refused = self._latest_torque
        if refused is not None and refused.flags & _WIDTH_MISMATCH:
            drive = trial.command.drive
            return self._end(
                "error",
                f"the controller refused the trial's states: their lane width is not the "
                f"command's {drive.lane_width:g} m",
            )
        torque = self.guidance_for_step()
        try:
            trial.run.step(torque, self.wheel_for_step(now))
        except (ValueError, ArithmeticError) as error:
            log.exception("trial step failed")
            return self._end("error", f"step failed: {error}")
        trial.seq += 1
        self.steps += 1
        out: list[Any] = [self.wire_state()]
        batch = self.sample_row()
        if batch is not None:
            out.append(batch)
        duration = trial.command.duration
        if trial.run.finished:
            out.extend(self._end("finished", "end of the road"))
        elif duration is not None and trial.run.t >= duration - 1e-9:
            out.extend(self._end("finished", f"duration {duration:g} s reached"))
        return out

    def first_messages(self) -> list[Any]:
        """The state (and first telemetry row) at t = 0 of a just-started trial."""
        out: list[Any] = [self.wire_state()]
        batch = self.sample_row()
        if batch is not None:
            out.append(batch)
        return out

    def periodic_status(self) -> TrialStatus:
        return self._set_status(self.status.state, self.status.message)


class RoundTrips:
    """State → torque round trips as the sim sees them: publish time of each state to the
    arrival of the first torque answering it, and the states left unanswered.

    A state counts as unanswered when no answer has come `unanswered_after` seconds after
    it went out (the verdict falls at the first state published that long after it: by
    time, not by a count of steps, so the burst of steps that catches up after a stall
    does not judge states sent milliseconds before); an answer that still comes later
    counts in `late_answers`, so unanswered − late answers is what was lost on the way.
    Both run in the stepping thread (`answered` as it takes the torques that came since
    the last step, so a round trip ends when the sim can use the answer: up to one period
    after it arrived)."""

    PENDING, ANSWERED, JUDGED = 0, 1, 2

    def __init__(self, rate: float, unanswered_after: float = 0.050, size: int = 8192) -> None:
        self.after = unanswered_after
        self.size = max(size, 4 * math.ceil(unanswered_after * rate))
        self._sent_at = [math.nan] * self.size
        self._seq = [-1] * self.size
        self._slot = [self.ANSWERED] * self.size
        self._oldest = 0
        """The oldest seq without a verdict yet."""
        self._window: list[float] = []
        self.unanswered = 0
        self.late_answers = 0
        self.window_unanswered = 0

    def restart(self) -> None:
        """A new trial: its seq starts again at 0."""
        self._seq = [-1] * self.size
        self._oldest = 0

    def sent(self, seq: int, now: float) -> None:
        due = now - self.after
        oldest = self._oldest
        while oldest < seq:  # the verdicts that are due (and any the ring would overwrite)
            slot = oldest % self.size
            if self._seq[slot] == oldest:
                if self._sent_at[slot] > due and seq - oldest < self.size:
                    break
                if self._slot[slot] == self.PENDING:
                    self._slot[slot] = self.JUDGED
                    self.unanswered += 1
                    self.window_unanswered += 1
            oldest += 1
        self._oldest = oldest
        slot = seq % self.size
        self._sent_at[slot], self._seq[slot], self._slot[slot] = now, seq, self.PENDING

    def answered(self, seq: int, now: float) -> None:
        slot = seq % self.size
        if self._seq[slot] != seq:
            return
        if self._slot[slot] == self.PENDING:
            self._window.append(now - self._sent_at[slot])
        elif self._slot[slot] == self.JUDGED:
            self.late_answers += 1
        self._slot[slot] = self.ANSWERED

    def window(self) -> dict[str, float]:
        """p50/p99/max round trip [ms] since the last call, and the unanswered states."""
        values, self._window = sorted(self._window), []
        if values:
            p50 = values[(len(values) - 1) // 2] * 1e3
            p99 = values[min(len(values) - 1, math.ceil(0.99 * len(values)) - 1)] * 1e3
            worst = values[-1] * 1e3
        else:
            p50 = p99 = worst = math.nan
        out = {
            "round_trip_p50_ms": p50,
            "round_trip_p99_ms": p99,
            "round_trip_max_ms": worst,
            "unanswered_states": self.unanswered,
            "unanswered_window": self.window_unanswered,
            "late_answers": self.late_answers,
        }
        self.window_unanswered = 0
        return out


class _Schedule:
    """Absolute-deadline pacing and its statistics.

    Step k of a schedule is due at `origin + k * period` (a product, not a running sum, so
    rounding never drifts it). A step that starts after its deadline is late by the
    difference and the steps after it run at once until the schedule is caught up again;
    one that starts more than half a period late counts in `late_steps`. More than
    `resync_after` behind, the schedule restarts from now (`resyncs`): the trial's time
    then lags the wall clock by what was skipped.
    """

    def __init__(self, options: SimOptions, clock) -> None:
        self.options = options
        self.clock = clock
        self.period = options.period
        self.origin = 0.0
        self.ticks = 0
        self.late_steps = 0
        self.resyncs = 0
        self.max_lateness = 0.0
        self.window_steps = 0
        self.window_late = 0
        self.window_max_lateness = 0.0
        self.deadline = math.nan
        """When the step the last `wait` waited for was due [s]."""

    def restart(self) -> None:
        """A new schedule: its first step is due one period from now."""
        self.origin = self.clock()
        self.ticks = 0

    def wait(self) -> float:
        """Sleep (then spin `options.spin`) until the next deadline; returns the lateness
        [s]."""
        self.ticks += 1
        self.deadline = deadline = self.origin + self.ticks * self.period
        remaining = deadline - self.clock()
        if remaining > self.options.spin:
            time.sleep(remaining - self.options.spin)
        now = self.clock()
        while now < deadline:
            time.sleep(0)  # releases the GIL so zenoh callbacks are not held up
            now = self.clock()
        lateness = now - deadline
        self.window_steps += 1
        if lateness > self.window_max_lateness:
            self.window_max_lateness = lateness
            self.max_lateness = max(self.max_lateness, lateness)
        if lateness > 0.5 * self.period:
            self.late_steps += 1
            self.window_late += 1
            if lateness > self.options.resync_after:
                self.resyncs += 1
                self.origin, self.ticks = now, 0
        return lateness


def main(
    config: zenoh.Config,
    rig: str,
    *,
    options: SimOptions | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run the sim node until `stop` is set (or SIGINT/SIGTERM); returns 0."""
    import zenoh

    options = options or SimOptions()
    stop = stop_event(stop)
    clock = time.perf_counter
    core = SimCore(options, clock())
    lsl = None
    if options.lsl:
        from controller.lsl import LslPublisher

        lsl = LslPublisher(rig, rate=options.telemetry_rate)
    _warm_up(core)
    commands: deque[TrialCommand] = deque()  # appended by zenoh's thread
    schedule = _Schedule(options, clock)

    with zenoh.open(config) as session:
        state_publisher = real_time_publisher(session, key(rig, VEHICLE_STATE))
        # Status and telemetry name this session as their source: what the server refuses
        # it counts per sender.
        telemetry_publisher = NamedPublisher(
            session.declare_publisher(
                key(rig, TELEMETRY), congestion_control=zenoh.CongestionControl.BLOCK
            )
        )
        status_publisher = NamedPublisher(
            session.declare_publisher(
                key(rig, TRIAL_STATUS), congestion_control=zenoh.CongestionControl.BLOCK
            )
        )
        health_publisher = session.declare_publisher(health_key(rig, NODE))
        publishers = {
            Telemetry: telemetry_publisher,
            TrialStatus: status_publisher,
        }

        round_trips = RoundTrips(options.rate)
        trace = rig_trace(NODE, step=TRACE_STEP, torque=TRACE_TORQUE)

        def publish(messages: list[Any]) -> None:
            for message in messages:
                if type(message) is WireState:
                    sent = clock()
                    round_trips.sent(message.seq, sent)
                    state_publisher.put(message.payload)
                    if trace is not None:
                        trace.step.add(message.seq, schedule.deadline, woke, sent)
                else:
                    publishers[type(message)].put(message.to_bytes())
            if lsl is not None:
                lsl.on_messages(messages)

        # The torques wait in zenoh's ring (no Python in its network thread) until the
        # stepping thread takes them, before each step: docs/rig.md, "seventh round".
        torques = session.declare_subscriber(
            key(rig, GUIDANCE_TORQUE), zenoh.handlers.RingChannel(TORQUE_RING)
        )

        def take_torques() -> None:
            while (sample := torques.try_recv()) is not None:
                received = clock()
                command = core.handle_torque(sample.payload)
                if command is not None:
                    round_trips.answered(command.seq, received)
                    if trace is not None:
                        trace.torque.add(command.seq, received)

        def on_command(sample: zenoh.Sample) -> None:
            command = core.parse_command(sample.payload)
            if command is not None:
                commands.append(command)

        session.declare_subscriber(
            key(rig, WHEEL_STATE), lambda sample: core.handle_wheel(sample.payload, clock())
        )
        session.declare_subscriber(key(rig, TRIAL_COMMAND), on_command)
        log.info("sim node on rig %s: %g Hz, driver %s", rig, options.rate, options.driver)
        publish([core.status])

        quiet_interpreter()
        tell_supervisor_ready()
        next_status = clock()
        next_health = clock() + options.health_period
        window_start = clock()
        window_steps_start = 0
        try:
            while not stop.is_set():
                while commands:
                    command = commands.popleft()
                    was_running = core.running
                    if lsl is not None:
                        lsl.on_command(command)
                    publish(core.handle_command(command, clock()))
                    if core.running and not was_running:
                        round_trips.restart()
                        woke = schedule.deadline = math.nan
                        publish(core.first_messages())
                        schedule.restart()
                if core.running:
                    lateness = schedule.wait()
                    woke = schedule.deadline + lateness
                    take_torques()
                    publish(core.step(clock()))
                else:
                    stop.wait(0.005)
                    take_torques()
                now = clock()
                if now >= next_status:  # also when idle, for late joiners
                    publish([core.periodic_status()])
                    next_status = now + 1.0 / options.status_rate
                if now >= next_health:
                    window = now - window_start
                    values = {
                        "trial_state": core.status.state,
                        "trial_id": core.status.trial_id,
                        "step_rate_hz": (core.steps - window_steps_start) / window,
                        "target_rate_hz": options.rate,
                        "late_steps": schedule.late_steps,
                        "late_steps_window": schedule.window_late,
                        "steps_window": schedule.window_steps,
                        "max_lateness_ms": schedule.window_max_lateness * 1e3,
                        "resyncs": schedule.resyncs,
                        "steps": core.steps,
                        "fresh_torque_steps": core.fresh_torque_steps,
                        "stale_torque_steps": core.stale_torque_steps,
                        "stale_wheel_steps": core.stale_wheel_steps,
                        "clamped_torque_steps": core.clamped_torque_steps,
                        "rate_limited_torque_steps": core.rate_limited_torque_steps,
                        "wrong_law_steps": core.wrong_law_steps,
                        "malformed": core.malformed,
                        "realtime_priority": realtime_priority(),
                        **round_trips.window(),
                    }
                    health_publisher.put(Health(NODE, now - core.start, values).to_bytes())
                    schedule.window_late = 0
                    schedule.window_steps = 0
                    schedule.window_max_lateness = 0.0
                    window_start, window_steps_start = now, core.steps
                    next_health = now + options.health_period
        finally:
            if core.running:
                publish(core._end("aborted", "sim node stopped"))
            if trace is not None:
                trace.save()
            log.info(
                "sim node stopped: %d steps, %d late, %d resyncs",
                core.steps,
                schedule.late_steps,
                schedule.resyncs,
            )
    return 0


def _warm_up(core: SimCore) -> None:
    """Compile and cache the simulation kernels before any deadline is at stake."""
    from controller.drive import DriveSpec
    from controller.simulation import TrialRun, TrialSpec

    try:
        road = core.road("oudshoorn2018")
    except (ValueError, OSError) as error:
        log.warning("warm-up skipped: %s", error)
        return
    drive = DriveSpec(law="man", lane_width=3.0, kind="test")
    run = TrialRun(TrialSpec("warmup", drive), road, dt=core.options.period)
    for _ in range(3):
        run.step(0.0)
        run.telemetry_row()
