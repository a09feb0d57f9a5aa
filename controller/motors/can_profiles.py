"""CAN protocols of torque-controlled motors, as data: one `CanProfile` per motor family.

A profile says how the motor's messages are addressed and laid out: the arbitration id of a
message is ``node_id << node_shift | command id`` (11-bit standard frames), and each
message's payload is a little-endian `struct` layout with named fields. The CAN backend
(`controller.motors.can_motor`) speaks only in these names, so another motor whose protocol
has this shape is a new entry of `PROFILES`, not new code.

The messages a profile names (each a `CanMessage`):
- ``set_torque`` (host → motor): field ``torque`` [N·m at the motor shaft].
- ``encoder`` (motor → host, cyclic): ``position`` [rev or rad, see `position_unit`],
  ``velocity`` [per second].
- ``heartbeat`` (motor → host, cyclic): ``error`` (0 = none), ``state``.
- ``set_state`` (host → motor): ``state`` (`closed_loop_state` arms, `idle_state` disarms).
- ``set_mode`` (host → motor): ``control_mode``, ``input_mode`` (the torque mode's values).
- ``clear_errors`` and ``estop`` (host → motor, empty payload).

ODrive's CANSimple protocol (firmware 0.5.x and 0.6.x, docs "CAN Protocol"): node id in
the upper 6 bits, command id in the lower 5; Heartbeat 0x01 (Axis_Error u32, Axis_State u8,
...), Estop 0x02, Set_Axis_State 0x07, Get_Encoder_Estimates 0x09 (Pos_Estimate f32 [rev],
Vel_Estimate f32 [rev/s]), Set_Controller_Mode 0x0B (Control_Mode u32, Input_Mode u32;
TORQUE_CONTROL = 1, PASSTHROUGH = 1), Set_Input_Torque 0x0E (Input_Torque f32 [N·m]),
Clear_Errors 0x18; AxisState CLOSED_LOOP_CONTROL = 8, IDLE = 1. Every message to an axis
feeds the ODrive's own axis watchdog (``axis.config.enable_watchdog``), which disarms the
motor when the host goes quiet.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field


@dataclass(frozen=True)
class CanMessage:
    """One message of a protocol: its command id and payload layout."""

    command: int
    """Command id (low bits of the arbitration id)."""
    layout: str = ""
    """`struct` format of the payload, little-endian (e.g. "<ff"); "" = empty."""
    fields: tuple[str, ...] = ()
    """Names of the payload's values, in layout order."""

    def pack(self, **values: float) -> bytes:
        if set(values) != set(self.fields):
            raise ValueError(f"message {self.command:#x} takes {self.fields}, got {sorted(values)}")
        return (
            struct.pack(self.layout, *(values[name] for name in self.fields))
            if self.layout
            else b""
        )

    def unpack(self, data: bytes) -> dict[str, float]:
        size = struct.calcsize(self.layout) if self.layout else 0
        if len(data) < size:
            raise ValueError(f"message {self.command:#x} needs {size} bytes, got {len(data)}")
        if not self.layout:
            return {}
        return dict(zip(self.fields, struct.unpack(self.layout, bytes(data[:size])), strict=True))


@dataclass(frozen=True)
class CanProfile:
    """How one motor family talks on the bus (see the module docstring)."""

    name: str
    node_shift: int
    """Bits the node id is shifted left in the arbitration id."""
    messages: dict[str, CanMessage]
    closed_loop_state: int
    """`set_state` value that arms the motor."""
    idle_state: int
    """`set_state` value that disarms it."""
    torque_control_mode: int
    torque_input_mode: int
    position_unit: float = 2.0 * math.pi
    """Radians per unit of the encoder's ``position`` (rev → rad)."""
    max_node_id: int = 0x3F
    notes: str = field(default="", compare=False)

    def arbitration_id(self, node_id: int, message: str) -> int:
        return (node_id << self.node_shift) | self.messages[message].command

    def split(self, arbitration_id: int) -> tuple[int, int]:
        """(node id, command id) of an arbitration id."""
        return arbitration_id >> self.node_shift, arbitration_id & ((1 << self.node_shift) - 1)


ODRIVE = CanProfile(
    name="odrive",
    node_shift=5,
    messages={
        "heartbeat": CanMessage(0x01, "<IB", ("error", "state")),
        "estop": CanMessage(0x02),
        "set_state": CanMessage(0x07, "<I", ("state",)),
        "encoder": CanMessage(0x09, "<ff", ("position", "velocity")),
        "set_mode": CanMessage(0x0B, "<II", ("control_mode", "input_mode")),
        "set_torque": CanMessage(0x0E, "<f", ("torque",)),
        "clear_errors": CanMessage(0x18),
    },
    closed_loop_state=8,
    idle_state=1,
    torque_control_mode=1,
    torque_input_mode=1,
    notes="ODrive CANSimple (firmware 0.5.x / 0.6.x)",
)

PROFILES: dict[str, CanProfile] = {ODRIVE.name: ODRIVE}
"""The known motor families by name (`--can-profile`)."""
