"""Motor backends: where the controller node's guidance torque goes.

One interface, `MotorBackend`; `make_motor("sim" | "evdev", ...)` builds one.
- `sim`: the torque goes to the sim node's wheel model over zenoh, optionally through a
  first-order motor lag (`SimMotor`).
- `evdev`: a force-feedback steering wheel through python-evdev on Linux (`EvdevWheel`):
  a constant-force effect updated in place at a limited rate, and the wheel's measured angle,
  which the controller node publishes on `wheel/state`.
- `can`: a torque-controlled motor on a CAN bus through python-can (`CanMotor`), its
  protocol a profile of `controller.motors.can_profiles` (ODrive CANSimple first).
"""

from __future__ import annotations

from controller.motors.base import MotorBackend, WheelReading
from controller.motors.sim import SimMotor

MOTORS = ("sim", "evdev", "can")


def make_motor(kind: str, **options) -> MotorBackend:
    """Build a motor backend by name; `options` go to its constructor (see each class)."""
    if kind == "sim":
        return SimMotor(**options)
    if kind == "evdev":
        from controller.motors.evdev_wheel import EvdevWheel

        return EvdevWheel.open_device(**options)
    if kind == "can":
        from controller.motors.can_motor import CanMotor

        return CanMotor.open_bus(**options)
    raise ValueError(f"motor must be one of {MOTORS}, got {kind!r}")


__all__ = ["MOTORS", "MotorBackend", "SimMotor", "WheelReading", "make_motor"]
