"""Helpers of the ground-station tests (script paths, geometry, a fake Link)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, List, Optional, Sequence

import numpy as np

from pybuzz.links.base import Link, Setpoint, VehicleState

SCRIPTS = Path(__file__).parent / "scripts"
TRIANGLE = str(SCRIPTS / "triangle.bzz")
#: start positions of the 3-vehicle formation tests (all within 2 m of each other)
STARTS = [(0.0, 0.0, 0.0), (1.2, 0.0, 0.0), (0.3, 0.9, 0.0)]


def pairwise(points: Sequence[Sequence[float]]) -> List[float]:
    p = np.asarray(points, dtype=float)
    return [float(np.linalg.norm(p[i, :2] - p[j, :2]))
            for i in range(len(p)) for j in range(i + 1, len(p))]


class FakeLink(Link):
    """A kinematic vehicle behind the Link interface (battery drains as it flies).

    ``step(dt)`` moves it towards its setpoint at ``speed``; stepped by a
    :class:`~pybuzz.groundstation.clock.VirtualClock`.
    """

    def __init__(self, uri: str, position: Sequence[float] = (0, 0, 0), *,
                 battery: float = 4.0, drain: float = 0.0, speed: float = 1.0) -> None:
        super().__init__(uri)
        self.pos = np.asarray(position, dtype=float).copy()
        self.goal: Optional[np.ndarray] = None
        self.vel_cmd: Optional[np.ndarray] = None
        self.battery = battery
        self.drain = drain
        self.speed = speed
        self.flying = False
        self.log: List[str] = []

    def open(self, timeout: float = 5.0) -> None:
        self._open = True

    def _do_close(self, timeout: float) -> None:
        pass

    def arm(self, timeout: float = 2.0) -> None:
        self.log.append("arm")

    def disarm(self, timeout: float = 2.0) -> None:
        self.log.append("disarm")

    def takeoff(self, height: float, duration: Optional[float] = None) -> None:
        self.log.append(f"takeoff {height:g}")
        self.flying = True
        self.goal = np.array([self.pos[0], self.pos[1], height])
        self.vel_cmd = None

    def land(self, height: float = 0.0, duration: Optional[float] = None) -> None:
        self.log.append("land")
        self._end_streaming_for_command()
        self.goal = np.array([self.pos[0], self.pos[1], 0.0])
        self.vel_cmd = None

    def go_to(self, position: Any, yaw: Optional[float] = None,
              duration: Optional[float] = None, relative: bool = False) -> None:
        self.goal = np.asarray(position, dtype=float) + (self.pos if relative else 0)

    def send_external_position(self, position: Any, orientation: Any = None) -> None:
        pass

    def set_param(self, name: str, value: Any, timeout: float = 2.0) -> None:
        pass

    def get_param(self, name: str, timeout: float = 2.0) -> Any:
        return None

    @property
    def state(self) -> VehicleState:
        return VehicleState(self.pos.copy(), np.zeros(3), 0.0, self.flying, self.flying,
                            self._open, self.battery, "", time.monotonic())

    def _send_setpoint(self, sp: Setpoint) -> None:
        if sp.kind == "position":
            self.goal = np.array(sp.vector)
            self.vel_cmd = None
        else:
            self.vel_cmd = np.array(sp.vector)
            self.goal = None

    def _end_streaming(self) -> None:
        pass

    def step(self, dt: float) -> None:
        if not self.flying:
            return
        if self.vel_cmd is not None:
            self.pos = self.pos + self.vel_cmd * dt
        elif self.goal is not None:
            d = self.goal - self.pos
            n = float(np.linalg.norm(d))
            lim = self.speed * dt
            self.pos = self.goal.copy() if n <= lim else self.pos + d * (lim / n)
        self.pos[2] = max(self.pos[2], 0.0)
        self.battery -= self.drain * dt
        if self.pos[2] <= 0.0 and self.goal is not None and self.goal[2] <= 0.0:
            self.flying = False

