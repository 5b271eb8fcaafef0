"""Seeded wind models: steady wind, Ornstein-Uhlenbeck turbulence and
discrete "1 - cos" gusts.

Every model is a callable object ``wind.advance(dt) -> np.ndarray (3,)`` that
returns the (spatially uniform) air velocity in m/s after advancing its
internal clock by ``dt``; ``wind.velocity`` is the current value.  All
randomness comes from a ``numpy.random.Generator`` seeded at construction,
so a simulation is reproducible from its seed.
"""
from __future__ import annotations

import math
from typing import Optional, Protocol

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["WindModel", "NoWind", "SteadyWind", "OUTurbulence", "GustTrain", "CombinedWind"]


class WindModel(Protocol):
    velocity: np.ndarray

    def advance(self, dt: float) -> np.ndarray: ...


class NoWind:
    """Still air."""

    def __init__(self) -> None:
        self.velocity = np.zeros(3)

    def advance(self, dt: float) -> np.ndarray:
        return self.velocity


class SteadyWind:
    """A constant air velocity."""

    def __init__(self, velocity: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self.velocity = np.array(velocity, dtype=float).reshape(3)

    def advance(self, dt: float) -> np.ndarray:
        return self.velocity


class OUTurbulence:
    """Ornstein-Uhlenbeck turbulence around a mean wind.

    Each component follows ``dw = -(w - mean) / T dt + sigma sqrt(2 / T) dW``,
    a stationary Gaussian process with standard deviation ``sigma`` (m/s per
    axis) and correlation time ``T`` (s).  The update uses the exact
    discretisation, so the statistics do not depend on the step size.
    """

    def __init__(self, sigma: ArrayLike = (0.05, 0.05, 0.02), correlation_time: float = 0.5,
                 mean: ArrayLike = (0.0, 0.0, 0.0), seed: Optional[int] = None) -> None:
        if correlation_time <= 0:
            raise ValueError("correlation_time must be > 0")
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (3,)).copy()
        self.T = float(correlation_time)
        self.mean = np.array(mean, dtype=float).reshape(3)
        self.rng = np.random.default_rng(seed)
        self.velocity = self.mean + self.sigma * self.rng.standard_normal(3)
        self._cache_dt = -1.0
        self._decay = 0.0
        self._noise = 0.0

    def advance(self, dt: float) -> np.ndarray:
        if dt != self._cache_dt:
            self._cache_dt = dt
            self._decay = math.exp(-dt / self.T)
            self._noise = math.sqrt(max(1.0 - self._decay * self._decay, 0.0))
        self.velocity = (self.mean + (self.velocity - self.mean) * self._decay
                         + self.sigma * self._noise * self.rng.standard_normal(3))
        return self.velocity


class GustTrain:
    """Discrete gusts arriving as a Poisson process.

    Each gust is a ``(1 - cos)`` pulse of duration ``duration`` (s) whose peak
    velocity has a horizontal direction uniform in angle and a magnitude
    uniform in ``[0.5, 1] * peak`` (m/s).
    """

    def __init__(self, rate: float = 0.2, peak: float = 0.3, duration: float = 1.0,
                 seed: Optional[int] = None) -> None:
        self.rate = float(rate)
        self.peak = float(peak)
        self.duration = float(duration)
        self.rng = np.random.default_rng(seed)
        self.time = 0.0
        self.velocity = np.zeros(3)
        self._gusts: list[tuple[float, np.ndarray]] = []
        self._next = self._draw_wait()

    def _draw_wait(self) -> float:
        return self.time + (self.rng.exponential(1.0 / self.rate) if self.rate > 0 else math.inf)

    def advance(self, dt: float) -> np.ndarray:
        self.time += dt
        while self.time >= self._next:
            ang = self.rng.uniform(-math.pi, math.pi)
            mag = self.peak * self.rng.uniform(0.5, 1.0)
            self._gusts.append((self._next, mag * np.array([math.cos(ang), math.sin(ang), 0.0])))
            self._next = self._next + (self.rng.exponential(1.0 / self.rate))
        v = np.zeros(3)
        alive = []
        for start, amp in self._gusts:
            s = (self.time - start) / self.duration
            if s < 1.0:
                v += amp * 0.5 * (1.0 - math.cos(2.0 * math.pi * s))
                alive.append((start, amp))
        self._gusts = alive
        self.velocity = v
        return v


class CombinedWind:
    """The sum of several wind models."""

    def __init__(self, *models: WindModel) -> None:
        self.models = list(models)
        self.velocity = sum((m.velocity for m in self.models), np.zeros(3))

    def advance(self, dt: float) -> np.ndarray:
        v = np.zeros(3)
        for m in self.models:
            v = v + m.advance(dt)
        self.velocity = v
        return v
