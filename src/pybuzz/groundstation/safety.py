"""Safety filter of the ground station: every setpoint goes through it.

* **geofence**: an axis-aligned box; position targets are clipped into the
  box shrunk by ``fence_margin``; velocity components that push a vehicle
  already at the inner boundary outward are removed; a vehicle found
  outside the box by more than ``breach_tolerance`` is landed;
* **speed clamp**: a streamed position setpoint moves at most
  ``max_speed * dt`` per tick (the commanded point travels at <= max_speed),
  a velocity setpoint's norm is clamped to ``max_speed``;
* **minimum separation**: a position target closer than ``min_separation``
  to another vehicle is pushed back onto the sphere of that radius around
  it; the velocity component towards a vehicle already closer than
  ``min_separation`` is removed; violations are counted and logged;
* **vehicle checks**: battery below ``battery_min`` volts, lost link
  (``connected`` false) or telemetry older than ``link_timeout`` -> land.

All of it is pure numpy on the world frame (z up, metres), so it is unit
tested without vehicles.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SafetyConfig", "SafetyFilter"]

logger = logging.getLogger(__name__)


@dataclass
class SafetyConfig:
    """Limits (SI units).  ``None`` disables a check."""

    fence_min: Tuple[float, float, float] = (-5.0, -5.0, 0.0)
    fence_max: Tuple[float, float, float] = (5.0, 5.0, 2.5)
    fence_margin: float = 0.1
    breach_tolerance: float = 0.3
    max_speed: float = 1.0
    min_separation: Optional[float] = 0.3
    battery_min: Optional[float] = 3.1
    link_timeout: Optional[float] = 1.0

    def __post_init__(self) -> None:
        lo = np.asarray(self.fence_min, dtype=float)
        hi = np.asarray(self.fence_max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi - lo <= 2 * self.fence_margin):
            raise ValueError("the geofence must be a box larger than twice its margin")
        if not self.max_speed > 0:
            raise ValueError("max_speed must be > 0")
        if self.min_separation is not None and self.min_separation < 0:
            raise ValueError("min_separation must be >= 0")


@dataclass
class SafetyFilter:
    """Applies a :class:`SafetyConfig`; keeps counters of what it changed."""

    config: SafetyConfig = field(default_factory=SafetyConfig)
    clipped: int = 0              # targets moved by the geofence
    slowed: int = 0               # setpoints limited by the speed clamp
    separated: int = 0            # targets moved for the minimum separation
    violations: int = 0           # ticks with a pair closer than min_separation

    @property
    def inner_min(self) -> NDArray[np.float64]:
        return np.asarray(self.config.fence_min, dtype=float) + self.config.fence_margin

    @property
    def inner_max(self) -> NDArray[np.float64]:
        return np.asarray(self.config.fence_max, dtype=float) - self.config.fence_margin

    # ------------------------------------------------------------- geofence
    def fence(self, target: ArrayLike) -> NDArray[np.float64]:
        """``target`` clipped into the geofence (shrunk by the margin)."""
        t = np.asarray(target, dtype=float)
        out = np.clip(t, self.inner_min, self.inner_max)
        if not np.array_equal(out, t):
            self.clipped += 1
        return out

    def breached(self, position: ArrayLike) -> bool:
        """True if ``position`` is outside the box by more than ``breach_tolerance``."""
        p = np.asarray(position, dtype=float)
        tol = self.config.breach_tolerance
        lo = np.asarray(self.config.fence_min, dtype=float) - tol
        hi = np.asarray(self.config.fence_max, dtype=float) + tol
        return bool(np.any(p < lo) or np.any(p > hi))

    # ------------------------------------------------------------- setpoints
    def position_setpoint(self, previous: ArrayLike, target: ArrayLike, dt: float
                          ) -> NDArray[np.float64]:
        """Next streamed position setpoint from ``previous`` towards ``target``:
        fenced, then moved by at most ``max_speed * dt``."""
        prev = np.asarray(previous, dtype=float)
        goal = self.fence(target)
        step = goal - prev
        n = float(np.linalg.norm(step))
        lim = self.config.max_speed * dt
        if n > lim:
            self.slowed += 1
            return prev + step * (lim / n)
        return goal

    def velocity_setpoint(self, velocity: ArrayLike, position: ArrayLike,
                          others: Optional[ArrayLike] = None) -> NDArray[np.float64]:
        """``velocity`` clamped to ``max_speed``, without the components that
        leave the fence or close in on a vehicle nearer than ``min_separation``."""
        v = np.asarray(velocity, dtype=float).copy()
        p = np.asarray(position, dtype=float)
        out_lo = (p <= self.inner_min) & (v < 0)
        out_hi = (p >= self.inner_max) & (v > 0)
        if np.any(out_lo | out_hi):
            self.clipped += 1
            v[out_lo | out_hi] = 0.0
        dmin = self.config.min_separation
        if dmin and others is not None:
            for q in np.asarray(others, dtype=float).reshape(-1, 3):
                if not np.all(np.isfinite(q)):
                    continue
                d = p - q
                r = float(np.linalg.norm(d))
                if 0 < r < dmin:
                    u = d / r
                    closing = float(v @ u)
                    if closing < 0:              # moving towards q
                        v = v - closing * u
                        self.separated += 1
        n = float(np.linalg.norm(v))
        if n > self.config.max_speed:
            self.slowed += 1
            v *= self.config.max_speed / n
        return v

    def separate(self, index: int, target: ArrayLike, positions: ArrayLike
                 ) -> NDArray[np.float64]:
        """``target`` of vehicle ``index`` pushed out of the ``min_separation``
        sphere of every other known position (rows of ``positions``; NaN rows
        are ignored)."""
        t = np.asarray(target, dtype=float).copy()
        dmin = self.config.min_separation
        if not dmin:
            return t
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        own = pos[index] if index < pos.shape[0] else t
        for j in range(pos.shape[0]):
            q = pos[j]
            if j == index or not np.all(np.isfinite(q)):
                continue
            d = t - q
            r = float(np.linalg.norm(d))
            if r >= dmin:
                continue
            if r < 1e-9:
                d = own - q if np.all(np.isfinite(own)) else np.array([1.0, 0.0, 0.0])
                r = float(np.linalg.norm(d))
                if r < 1e-9:
                    d, r = np.array([1.0, 0.0, 0.0]), 1.0
            t = q + d * (dmin / r)
            self.separated += 1
        return t

    def close_pairs(self, positions: ArrayLike) -> list[tuple[int, int, float]]:
        """Pairs ``(i, j, distance)`` closer than ``min_separation`` (NaN rows ignored)."""
        dmin = self.config.min_separation
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        if not dmin or pos.shape[0] < 2:
            return []
        d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
        out = []
        n = pos.shape[0]
        for i in range(n):
            for j in range(i + 1, n):
                if np.isfinite(d[i, j]) and d[i, j] < dmin:
                    out.append((i, j, float(d[i, j])))
        if out:
            self.violations += 1
        return out

    # ------------------------------------------------------------- vehicle checks
    def vehicle_problem(self, *, position: Optional[ArrayLike], connected: bool,
                        battery: Optional[float], age: Optional[float]) -> Optional[str]:
        """Why a vehicle must land now, or None.  ``age``: seconds since its
        last position update (None: not applicable)."""
        if not connected:
            return "link lost"
        cfg = self.config
        if cfg.link_timeout is not None and age is not None and age > cfg.link_timeout:
            return f"no position update for {age:.1f} s"
        if cfg.battery_min is not None and battery is not None and battery < cfg.battery_min:
            return f"battery low ({battery:.2f} V < {cfg.battery_min:.2f} V)"
        if position is not None and np.all(np.isfinite(position)) and self.breached(position):
            p = np.asarray(position, dtype=float)
            return f"geofence breach at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
        return None


