"""Clocks of the ground-station loop: wall time, or a virtual clock that steps emulators.

With real vehicles the loop runs in wall-clock time (:class:`WallClock`).
With emulated vehicles only, a :class:`VirtualClock` replaces sleeping by
stepping the emulators' physics deterministically: a 30 s flight takes as
long as the computation, and two runs give the same trajectory.
"""
from __future__ import annotations

import time
from typing import Callable, List

__all__ = ["Clock", "WallClock", "VirtualClock"]


class Clock:
    """Interface: :meth:`now` (seconds) and :meth:`sleep_until`."""

    virtual = False

    def now(self) -> float:
        raise NotImplementedError

    def sleep_until(self, t: float) -> None:
        raise NotImplementedError

    def sleep(self, dt: float) -> None:
        self.sleep_until(self.now() + dt)


class WallClock(Clock):
    """``time.monotonic()``; :meth:`sleep_until` sleeps."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)


class VirtualClock(Clock):
    """Simulated time: :meth:`sleep_until` advances it in ``substep`` increments,
    calling every registered ``stepper(dt)`` (e.g. ``EmulatedCrazyflie.step``)."""

    virtual = True

    def __init__(self, substep: float = 0.005, start: float = 0.0) -> None:
        if not substep > 0:
            raise ValueError("substep must be > 0")
        self.substep = float(substep)
        self.t = float(start)
        self.steppers: List[Callable[[float], None]] = []

    def add(self, stepper: Callable[[float], None]) -> None:
        self.steppers.append(stepper)

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        while self.t < t - 1e-9:
            h = min(self.substep, t - self.t)
            for s in self.steppers:
                s(h)
            self.t += h
