"""Rotor downwash of Crazyflies on what hangs below them (the fabric).

Model
-----
Each of a vehicle's four rotors (radius ``rotor_radius``, at ``arm`` from the
centre on the diagonals of an X frame, rotated with the yaw) carries a
quarter of the vehicle's current thrust ``T``.  Momentum theory gives the
induced velocity at the disc, ``v_h = sqrt((T/4) / (2 rho pi R^2))``, and a
fully developed slipstream of velocity ``U0 = 2 v_h`` and radius
``r0 = R / sqrt(2)`` just below it.  Below the disc the slipstream is taken
as a round turbulent jet: Gaussian profile ``u = u_c(z) exp(-(r / b)^2)``,
width growing linearly, ``b(z) = sqrt(2) r0 + spread z``, and the centre-line
velocity ``u_c = sqrt(2) U0 r0 / b`` that keeps the jet's momentum flux
(``u_c = U0`` at the disc).  The air moves straight down (the vehicles' tilt
is a few degrees); nothing above the disc is affected, the four jets add
(no merging model), and the sheet does not act back on the rotors' thrust
(no "ceiling/ground effect" of the sheet).

The wake is turbulent: every vehicle's downwash is multiplied by
``1 + i(t)``, ``i`` an Ornstein-Uhlenbeck intensity (standard deviation
``intensity``, correlation time ``correlation_time``) drawn independently
per vehicle from a seeded generator.

:meth:`Downwash.velocity_at` returns the (M, 3) air velocity at M points;
:class:`pybuzz.physics.cloth.Cloth` adds it to the uniform wind at every
triangle's centroid when given as its ``local_air``.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .cloth import AIR_DENSITY
from .uav import CrazyflieBody

__all__ = ["Downwash", "CRAZYFLIE_ROTOR_RADIUS", "CRAZYFLIE_ARM"]

#: Crazyflie 2.x: 45 mm propellers, 92 mm motor-to-motor diagonal (m)
CRAZYFLIE_ROTOR_RADIUS = 0.0225
CRAZYFLIE_ARM = 0.046


class Downwash:
    """The downwash of ``bodies`` (see the module docstring)."""

    def __init__(self, bodies: Sequence[CrazyflieBody], scale: float = 1.0,
                 intensity: float = 0.2, correlation_time: float = 0.1,
                 rotor_radius: float = CRAZYFLIE_ROTOR_RADIUS, arm: float = CRAZYFLIE_ARM,
                 spread: float = 0.1, air_density: float = AIR_DENSITY,
                 seed: Optional[int] = None) -> None:
        if scale < 0 or intensity < 0 or correlation_time <= 0 or rotor_radius <= 0:
            raise ValueError("scale, intensity >= 0; correlation_time, rotor_radius > 0")
        self.bodies = list(bodies)
        self.scale = float(scale)
        self.intensity = float(intensity)
        self.correlation_time = float(correlation_time)
        self.R = float(rotor_radius)
        self.arm = float(arm)
        self.spread = float(spread)
        self.rho = float(air_density)
        self.rng = np.random.default_rng(seed)
        self.fluctuation = self.intensity * self.rng.standard_normal(len(self.bodies))

    def advance(self, dt: float) -> None:
        """Advance the wakes' turbulence by ``dt`` seconds (exact OU update)."""
        a = math.exp(-dt / self.correlation_time)
        self.fluctuation = (a * self.fluctuation + self.intensity * math.sqrt(1.0 - a * a)
                            * self.rng.standard_normal(len(self.bodies)))

    def slipstream_velocity(self, thrust: float) -> float:
        """``U0 = 2 v_h`` (m/s) of one rotor for a vehicle thrust ``thrust`` (N)."""
        return 2.0 * math.sqrt(max(thrust, 0.0) / 4.0 / (2.0 * self.rho * math.pi * self.R ** 2))

    def rotor_positions(self, body: CrazyflieBody) -> np.ndarray:
        """(4, 3) rotor centres of ``body`` (X frame, with its yaw)."""
        ang = body.yaw + math.pi / 4.0 + np.arange(4) * math.pi / 2.0
        off = np.stack([self.arm * np.cos(ang), self.arm * np.sin(ang), np.zeros(4)], axis=1)
        return np.asarray(body.position, dtype=float) + off

    def velocity_at(self, points: ArrayLike) -> np.ndarray:
        """(M, 3) downwash air velocity (m/s) at ``points`` (M, 3)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.zeros_like(p)
        if self.scale == 0.0:
            return out
        r0 = self.R / math.sqrt(2.0)
        for body, fl in zip(self.bodies, self.fluctuation):
            if not body.motors_on:
                continue
            u0 = self.slipstream_velocity(body.thrust) * self.scale * max(0.0, 1.0 + float(fl))
            if u0 == 0.0:
                continue
            for c in self.rotor_positions(body):
                z = c[2] - p[:, 2]                     # depth below the disc
                below = z > 0.0
                b = math.sqrt(2.0) * r0 + self.spread * np.where(below, z, 0.0)
                r2 = (p[:, 0] - c[0]) ** 2 + (p[:, 1] - c[1]) ** 2
                u = np.where(below, math.sqrt(2.0) * u0 * r0 / b * np.exp(-r2 / (b * b)), 0.0)
                out[:, 2] -= u
        return out
