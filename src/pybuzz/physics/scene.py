"""UAVs and a cloth coupled through lines: one object to step per control period.

:class:`FabricScene` alternates, every :meth:`FabricScene.step`:

1. each :class:`~pybuzz.physics.uav.CrazyflieBody` runs its on-board
   controller for ``dt`` (:meth:`~pybuzz.physics.uav.CrazyflieBody.controller_force`:
   thrust, drag and weight, plus an optional per-body external force);
2. the bodies and the cloth are integrated *together* in one implicit system
   (the bodies are the lines' dynamic anchors, see :meth:`Cloth.step`), so
   the stiff lines cannot make the coupling unstable;
3. the bodies' new positions and velocities are written back.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .cloth import Cloth, ClothParams
from .uav import CrazyflieBody
from .wind import WindModel

__all__ = ["FabricScene"]


class FabricScene:
    """Bodies ``bodies[i]`` tied by line ``i`` of ``cloth``."""

    def __init__(self, bodies: Sequence[CrazyflieBody], cloth: Cloth,
                 attach_offset: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        if len(bodies) != cloth.line_particle.size:
            raise ValueError(f"{len(bodies)} bodies but {cloth.line_particle.size} lines")
        self.bodies = list(bodies)
        self.cloth = cloth
        self.offset = np.asarray(attach_offset, dtype=float).reshape(3)
        self.line_forces = np.zeros((len(bodies), 3))
        self.time = 0.0
        self._sync_anchors()

    @classmethod
    def triangle(cls, positions: ArrayLike, side: float = 0.5, mass: float = 0.012,
                 line_length: float = 0.05, n: int = 7, params: Optional[ClothParams] = None,
                 wind: Optional[WindModel] = None, relax: bool = True) -> "FabricScene":
        """Three bodies at ``positions`` (3, 3) holding the corners of an
        equilateral fabric of side ``side`` through lines of ``line_length``;
        the fabric starts hanging at rest (static equilibrium) if ``relax``."""
        p = np.asarray(positions, dtype=float).reshape(3, 3)
        centre = p.mean(axis=0)
        cloth = Cloth.triangle(n, side, mass, center=(centre[0], centre[1], centre[2] - line_length),
                               params=params, wind=wind)
        corners = [cloth.corners[c] for c in ("a", "b", "c")]
        # match each body to the corner nearest in azimuth about the centroid
        order = []
        free = list(range(3))
        for ci in corners:
            d = cloth.x[ci, :2] - centre[:2]
            best = min(free, key=lambda b: abs(math.remainder(
                math.atan2(*(p[b, :2] - centre[:2])[::-1]) - math.atan2(d[1], d[0]), 2 * math.pi)))
            order.append(best)
            free.remove(best)
        bodies = [CrazyflieBody(position=p[b]) for b in order]
        for ci, b in zip(corners, order):
            cloth.attach(ci, line_length, anchor=p[b])
        # start from a shrunk, sagging sheet so that the corners hang below the bodies
        rad = np.linalg.norm(p[:, :2] - centre[:2], axis=1).mean()
        r_flat = side / math.sqrt(3)
        shrink = min(1.0, rad / r_flat)
        cloth.x[:, :2] = centre[:2] + (cloth.x[:, :2] - centre[:2]) * shrink
        r = np.linalg.norm(cloth.x[:, :2] - centre[:2], axis=1)
        cloth.x[:, 2] = centre[2] - line_length - max(r_flat * (1 - shrink), 0.01) * (1 - r / rad)
        scene = cls(bodies, cloth)
        if relax:
            cloth.relax()
            scene.line_forces = cloth.line_forces()
        for body, f in zip(bodies, scene.line_forces):
            body.start_hovering(f)
        return scene

    def _sync_anchors(self) -> None:
        pos = np.array([b.position for b in self.bodies]) - self.offset
        vel = np.array([b.velocity for b in self.bodies])
        self.cloth.set_anchors(pos, vel)

    def step(self, dt: float, external_forces: Optional[ArrayLike] = None) -> np.ndarray:
        """Advance ``dt`` seconds; returns the line forces on the bodies (K, 3)."""
        K = len(self.bodies)
        force = np.array([b.controller_force(dt) for b in self.bodies])
        if external_forces is not None:
            force += np.asarray(external_forces, float).reshape(K, 3)
        mass = np.array([b.params.mass for b in self.bodies])
        self._sync_anchors()
        self.line_forces = self.cloth.step(dt, anchor_mass=mass, anchor_force=force)
        for i, b in enumerate(self.bodies):
            b.position = self.cloth.anchor_pos[i] + self.offset
            b.velocity = self.cloth.anchor_vel[i].copy()
            b.apply_ground()
            b.time += dt
        self.time += dt
        return self.line_forces
