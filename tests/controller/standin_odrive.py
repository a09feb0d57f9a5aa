"""A stand-in ODrive on python-can's virtual bus (tests): CANSimple, one axis, a wheel.

It runs in a thread with its own bus object on the shared virtual channel (python-can's
virtual interface connects the buses of one process). Like the firmware it answers
Clear_Errors, Set_Controller_Mode, Set_Axis_State and Set_Input_Torque, sends heartbeats
and encoder estimates cyclically, and runs the axis watchdog: no message for
`watchdog_timeout` disarms the axis with WATCHDOG_TIMER_EXPIRED. Its wheel is an inertia
with damping driven by the commanded torque. `silence()` stops it talking (a lost bus),
`fail(code)` sets an axis error, `error_frame()` puts an error frame on the bus.
"""

from __future__ import annotations

import struct
import threading
import time

import can

WATCHDOG_TIMER_EXPIRED = 0x800
"""ODrive AxisError bit of an expired axis watchdog."""


class StandInODrive:
    def __init__(self, channel: str, node_id: int = 3, *, heartbeat_period: float = 0.02,
                 encoder_period: float = 0.005, watchdog_timeout: float = 0.1,
                 inertia: float = 0.05, damping: float = 0.2) -> None:  # fmt: skip
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.node_id = node_id
        self.heartbeat_period = heartbeat_period
        self.encoder_period = encoder_period
        self.watchdog_timeout = watchdog_timeout
        self.inertia, self.damping = inertia, damping
        self.state = 1  # IDLE
        self.error = 0
        self.control_mode = self.input_mode = None
        self.torque = 0.0
        self.torques: list[float] = []
        self.received: list[int] = []  # command ids in arrival order
        self.position = 0.0  # [rev]
        self.velocity = 0.0  # [rev/s]
        self.talking = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._last_message = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="standin-odrive", daemon=True)
        self._thread.start()

    def _send(self, command: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=self.node_id << 5 | command, data=data,
                                  is_extended_id=False))  # fmt: skip

    def _handle(self, frame: can.Message) -> None:
        node, command = frame.arbitration_id >> 5, frame.arbitration_id & 0x1F
        if node != self.node_id or frame.is_error_frame:
            return
        self._last_message = time.monotonic()
        self.received.append(command)
        if command == 0x18:
            self.error = 0
        elif command == 0x0B:
            self.control_mode, self.input_mode = struct.unpack("<II", frame.data[:8])
        elif command == 0x07:
            (requested,) = struct.unpack("<I", frame.data[:4])
            self.state = requested if not self.error else 1
        elif command == 0x0E:
            (self.torque,) = struct.unpack("<f", frame.data[:4])
            self.torques.append(self.torque)
        elif command == 0x02:
            self.state = 1

    def _run(self) -> None:
        last = time.monotonic()
        next_heartbeat = next_encoder = last
        deadline = last + 120.0  # bounded: a stand-in never outlives a test run
        while not self._stop.is_set() and time.monotonic() < deadline:
            frame = self.bus.recv(timeout=0.001)
            now = time.monotonic()
            with self._lock:
                if frame is not None:
                    self._handle(frame)
                if self.state == 8 and now - self._last_message > self.watchdog_timeout:
                    self.error |= WATCHDOG_TIMER_EXPIRED
                    self.state = 1
                dt = now - last
                last = now
                applied = self.torque if self.state == 8 else 0.0
                accel = (applied - self.damping * self.velocity * 6.283185307179586) / self.inertia
                self.velocity += accel * dt / 6.283185307179586
                self.position += self.velocity * dt
                if self.talking and now >= next_heartbeat:
                    self._send(0x01, struct.pack("<IBBB", self.error, self.state, 0, 0) + b"\0")
                    next_heartbeat = now + self.heartbeat_period
                if self.talking and now >= next_encoder:
                    self._send(0x09, struct.pack("<ff", self.position, self.velocity))
                    next_encoder = now + self.encoder_period

    def silence(self) -> None:
        with self._lock:
            self.talking = False

    def fail(self, code: int) -> None:
        with self._lock:
            self.error = code
            self.state = 1

    def error_frame(self) -> None:
        self.bus.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))

    def snapshot(self) -> dict:
        with self._lock:
            return {"state": self.state, "error": self.error, "torque": self.torque,
                    "position": self.position, "velocity": self.velocity}  # fmt: skip

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bus.shutdown()
