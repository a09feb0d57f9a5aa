"""The interface every motor backend implements."""

from __future__ import annotations

import abc
from dataclasses import dataclass


@dataclass(frozen=True)
class WheelReading:
    """A measured steering-wheel state."""

    angle: float
    """Steering-wheel angle, + left [rad]."""
    angular_rate: float
    """Steering-wheel angular rate, + left [rad/s]."""


class MotorBackend(abc.ABC):
    """A steering-wheel motor. Times `now` are seconds on the caller's monotonic clock.

    Use as a context manager: leaving it puts the torque to zero and releases the device.
    """

    name: str = "motor"
    measures_wheel: bool = False
    """True when `poll` returns the angle of a physical wheel."""
    fault: str | None = None
    """Why the motor cannot produce torque now (a lost bus, a motor error), None while it
    can; the controller node flags its commands `WATCHDOG` while it is set."""

    @abc.abstractmethod
    def command(self, torque: float, now: float) -> float:
        """Ask for `torque` [N·m] (+ counter-clockwise); returns the torque the motor
        produces now [N·m] (the demand through the backend's lag and resolution)."""

    def poll(self, now: float) -> WheelReading | None:
        """Service the device (flush a held-back update, read the wheel); the node calls it
        periodically. Returns the wheel's state when the backend measures one."""
        return None

    @abc.abstractmethod
    def close(self) -> None:
        """Torque to zero, then release the device. Safe to call twice."""

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
