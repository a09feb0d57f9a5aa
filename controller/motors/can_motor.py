"""A torque-controlled motor on a CAN bus (python-can), as a motor backend.

The protocol is a `controller.motors.can_profiles.CanProfile` (ODrive's CANSimple first).
On open the backend clears the motor's errors, sets torque control with pass-through input
and arms the motor (closed loop). Every `command` sends the demanded torque (at the motor
shaft: rim torque / `gear_ratio`, clipped to ±`max_motor_torque`), which also feeds the
motor's own watchdog. `poll` drains the bus without blocking: encoder estimates give the
wheel angle and rate, heartbeats the motor's error and state.

Faults (`fault` is the reason, None while healthy), latched until the backend is closed:
- no heartbeat for `heartbeat_timeout` or no encoder estimate for `feedback_timeout`
  (the bus or the motor is gone);
- a send or receive that fails (bus off, adapter unplugged, closed bus);
- a CAN error frame on the bus;
- a heartbeat with a non-zero error, or the motor leaving closed-loop control.
While faulted the backend produces no torque (`command` returns 0 and sends a zero torque
and an idle request when the bus still takes them); the controller node flags its guidance
commands `WATCHDOG`. The safety layer (`controller.safety`) stays in front: the torque that
reaches `command` is already saturated and rate limited.

Works with any object with python-can's `BusABC` API used here: `send(msg)`,
`recv(timeout)`, `shutdown()`.
"""

from __future__ import annotations

import math
from typing import Any

from controller.motors.base import MotorBackend, WheelReading
from controller.motors.can_profiles import PROFILES, CanProfile


class CanMotor(MotorBackend):
    """A motor on a CAN bus.

    Parameters
    ----------
    bus:
        A python-can bus (or an object with its API).
    node_id:
        The motor's node id on the bus.
    profile:
        Its protocol (`PROFILES[...]`).
    gear_ratio:
        Rim torque per motor torque (1 for a direct drive) [-]; the angle is divided by it.
    max_motor_torque:
        Clip of the torque sent [N·m at the shaft].
    torque_sign, angle_sign:
        +1 or −1 so that positive torque and angle are counter-clockwise at the rim.
    heartbeat_timeout, feedback_timeout:
        Longest silence of heartbeats / encoder estimates before a fault [s].
    owns_bus:
        Shut the bus down on `close()`.
    """

    name = "can"
    measures_wheel = True

    def __init__(
        self,
        bus: Any,
        *,
        node_id: int = 0,
        profile: CanProfile | str = "odrive",
        gear_ratio: float = 1.0,
        max_motor_torque: float = 5.0,
        torque_sign: int = 1,
        angle_sign: int = 1,
        heartbeat_timeout: float = 0.3,
        feedback_timeout: float = 0.05,
        owns_bus: bool = False,
    ) -> None:
        import can

        self._can = can
        if isinstance(profile, str):
            if profile not in PROFILES:
                raise ValueError(f"CAN profile must be one of {sorted(PROFILES)}, got {profile!r}")
            profile = PROFILES[profile]
        if not 0 <= node_id <= profile.max_node_id:
            raise ValueError(f"node id must be 0..{profile.max_node_id}, got {node_id}")
        for label, value in (
            ("gear_ratio", gear_ratio),
            ("max_motor_torque", max_motor_torque),
            ("heartbeat_timeout", heartbeat_timeout),
            ("feedback_timeout", feedback_timeout),
        ):
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{label} must be a finite positive number, got {value!r}")
        if torque_sign not in (1, -1) or angle_sign not in (1, -1):
            raise ValueError("torque_sign and angle_sign must be +1 or -1")
        self.bus = bus
        self.node_id = node_id
        self.profile = profile
        self.gear_ratio = float(gear_ratio)
        self.max_motor_torque = float(max_motor_torque)
        self.torque_sign = torque_sign
        self.angle_sign = angle_sign
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.feedback_timeout = float(feedback_timeout)
        self.owns_bus = owns_bus
        self.fault: str | None = None
        self.motor_error = 0
        """The last heartbeat's error code (0 = none)."""
        self.motor_state: int | None = None
        self.sent = 0
        self._last_heartbeat: float | None = None
        self._last_feedback: float | None = None
        self._stopped_after_fault = False
        self._armed_seen = False
        self._reading: WheelReading | None = None
        self._closed = False
        self._send("clear_errors")
        self._send("set_mode", control_mode=profile.torque_control_mode,
                   input_mode=profile.torque_input_mode)  # fmt: skip
        self._send("set_torque", torque=0.0)
        self._send("set_state", state=profile.closed_loop_state)

    @classmethod
    def open_bus(cls, *, interface: str = "socketcan", channel: str = "can0",
                 bitrate: int | None = None, **options) -> CanMotor:  # fmt: skip
        """Open a python-can bus (e.g. socketcan ``can0``) and the motor on it."""
        import can

        config = {"interface": interface, "channel": channel}
        if bitrate is not None:
            config["bitrate"] = bitrate
        try:
            bus = can.Bus(**config)
        except (can.CanError, OSError, ValueError) as error:
            raise ValueError(f"cannot open CAN bus {interface}:{channel}: {error}") from error
        return cls(bus, owns_bus=True, **options)

    # -- bus IO ---------------------------------------------------------------------------

    def _send(self, message: str, **values: float) -> bool:
        frame = self._can.Message(
            arbitration_id=self.profile.arbitration_id(self.node_id, message),
            data=self.profile.messages[message].pack(**values),
            is_extended_id=False,
        )
        try:
            self.bus.send(frame, timeout=0.0)
        except (self._can.CanError, OSError, ValueError) as error:
            self._trip(f"CAN send failed: {error}")
            return False
        self.sent += 1
        return True

    def _trip(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason

    def _receive(self, now: float) -> None:
        by_command = {m.command: name for name, m in self.profile.messages.items()}
        for _ in range(1000):  # bounded: a flooded bus cannot hold the loop
            try:
                frame = self.bus.recv(timeout=0.0)
            except (self._can.CanError, OSError, ValueError) as error:
                self._trip(f"CAN receive failed: {error}")
                return
            if frame is None:
                return
            if frame.is_error_frame:
                self._trip("CAN error frame on the bus")
                continue
            if frame.is_extended_id or frame.is_remote_frame:
                continue
            node, command = self.profile.split(frame.arbitration_id)
            if node != self.node_id or command not in by_command:
                continue
            kind = by_command[command]
            try:
                values = self.profile.messages[kind].unpack(frame.data)
            except ValueError:
                self._trip(f"malformed {kind} message from the motor")
                continue
            if kind == "heartbeat":
                self._last_heartbeat = now
                self.motor_error = int(values["error"])
                self.motor_state = int(values["state"])
                if self.motor_error:
                    self._trip(f"motor reports error {self.motor_error:#x}")
                if self.motor_state == self.profile.closed_loop_state:
                    self._armed_seen = True
                elif self._armed_seen:
                    self._trip(f"motor left closed-loop control (state {self.motor_state})")
            elif kind == "encoder":
                position, velocity = values["position"], values["velocity"]
                if not (math.isfinite(position) and math.isfinite(velocity)):
                    self._trip("motor sent a non-finite encoder estimate")
                    continue
                self._last_feedback = now
                scale = self.angle_sign * self.profile.position_unit / self.gear_ratio
                self._reading = WheelReading(position * scale, velocity * scale)

    # -- the motor interface ----------------------------------------------------------------

    def command(self, torque: float, now: float) -> float:
        if self._closed:
            return 0.0
        if self.fault is not None or not math.isfinite(torque):
            self._send("set_torque", torque=0.0)
            return 0.0
        shaft = self.torque_sign * torque / self.gear_ratio
        shaft = min(max(shaft, -self.max_motor_torque), self.max_motor_torque)
        if not self._send("set_torque", torque=shaft):
            return 0.0
        return self.torque_sign * shaft * self.gear_ratio

    def poll(self, now: float) -> WheelReading | None:
        if self._closed:
            return None
        if self._last_heartbeat is None:  # the timeouts count from the first poll
            self._last_heartbeat = self._last_feedback = now
        self._receive(now)
        if now - self._last_heartbeat > self.heartbeat_timeout:
            self._trip(f"no heartbeat from the motor for {now - self._last_heartbeat:.3f} s")
        if now - self._last_feedback > self.feedback_timeout:
            self._trip(f"no encoder estimate from the motor for {now - self._last_feedback:.3f} s")
        if self.fault is not None:
            if not self._stopped_after_fault:
                self._stopped_after_fault = True
                self._send("set_torque", torque=0.0)
                self._send("set_state", state=self.profile.idle_state)
            return None
        return self._reading

    def close(self) -> None:
        if self._closed:
            return
        self._send("set_torque", torque=0.0)
        self._send("set_state", state=self.profile.idle_state)
        self._closed = True
        if self.owns_bus:
            self.bus.shutdown()
