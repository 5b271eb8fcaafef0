"""Real-time stepping of emulated vehicles in one background thread."""
from __future__ import annotations

import logging
import threading
import time
from typing import Any, List, Optional, Sequence

__all__ = ["EmulatorRunner"]

logger = logging.getLogger(__name__)


class EmulatorRunner:
    """Steps every vehicle (anything with ``step(dt)``) at ``1/dt`` Hz in real time.

    ``speed`` > 1 runs faster than real time (tests); the loop never busy-waits.
    """

    def __init__(self, vehicles: Sequence[Any], dt: float = 0.005, speed: float = 1.0) -> None:
        if dt <= 0 or speed <= 0:
            raise ValueError("dt and speed must be > 0")
        self.vehicles: List[Any] = list(vehicles)
        self.dt = dt
        self.speed = speed
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.steps = 0

    def start(self) -> "EmulatorRunner":
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="emulator", daemon=True)
            self._thread.start()
        return self

    def _loop(self) -> None:
        period = self.dt / self.speed
        nxt = time.monotonic()
        while not self._stop.is_set():
            for v in list(self.vehicles):
                try:
                    v.step(self.dt)
                except Exception:  # keep the other vehicles alive
                    logger.exception("emulated vehicle step failed")
            self.steps += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -0.25:          # fell far behind: do not try to catch up
                nxt = time.monotonic()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def __enter__(self) -> "EmulatorRunner":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
