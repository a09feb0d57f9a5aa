"""Notices, while a guided drive runs, that the participant is driving without guidance.

The sim's `TrialStatus` (a few Hz) counts the drive's time without a fresh torque from the
controller (`unguided_time`) and the time the controller's safety layer forced the torque
to zero (`forced_zero_time`). :class:`GuidanceWatch` keeps the last second of those
counters; when they grew by more than `threshold` seconds over that second, it raises an
alarm that says what happened and what to do. Pure: statuses and `now` come in, a message
goes out.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from controller.messages import TrialStatus

WINDOW = 1.0
"""Span of recent statuses the alarm looks at [s]."""
THRESHOLD = 0.1
"""Time without guidance within the window that raises the alarm [s] (10 % of it)."""


@dataclass(frozen=True)
class GuidanceAlarm:
    """A guided drive losing its torque, and what the experimenter should do."""

    cause: str
    """"controller" (no fresh torque arrives) or "safety" (the safety layer forces zero)."""
    lost: float
    """Drive time without guidance within the last second [s]."""
    message: str


class GuidanceWatch:
    """The last `window` seconds of one drive's no-guidance counters."""

    def __init__(self, window: float = WINDOW, threshold: float = THRESHOLD) -> None:
        if not 0.0 < threshold < window:
            raise ValueError(f"need 0 < threshold < window, got {threshold}, {window}")
        self.window = window
        self.threshold = threshold
        self._seen: deque[tuple[float, float, float]] = deque()

    def clear(self) -> None:
        self._seen.clear()

    def observe(self, now: float, status: TrialStatus) -> None:
        """Add the status of the watched drive, received at `now` [s, monotonic]."""
        self._seen.append((now, status.unguided_time, status.forced_zero_time))

    def alarm(self, now: float) -> GuidanceAlarm | None:
        """The alarm if the drive lost guidance within the last `window` seconds."""
        while len(self._seen) > 1 and now - self._seen[1][0] >= self.window:
            self._seen.popleft()  # keep one status at or before the window's start
        if len(self._seen) < 2 or now - self._seen[-1][0] > self.window:
            return None
        (_, unguided0, forced0), (_, unguided1, forced1) = self._seen[0], self._seen[-1]
        unguided, forced = unguided1 - unguided0, forced1 - forced0
        lost = unguided + forced
        if lost <= self.threshold:
            return None
        if unguided >= forced:
            cause = "controller"
            why = "no guidance torque arrives from the controller node"
        else:
            cause = "safety"
            why = "the controller's safety layer holds the torque at zero (watchdog or e-stop)"
        return GuidanceAlarm(
            cause,
            lost,
            f"Guidance lost: {lost:.1f} s of the last second without guidance torque ({why}). "
            "The participant is driving unguided: press Stop, check the controller on the "
            "Rig health page (a loaded PC starves it; see the README on rig PCs), then "
            "start the drive again.",
        )
