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
        equilateral fabric of side ``side`` through lines of ``line_length``
        (``bodies[i]`` is at ``positions[i]`` and holds line ``i``); the
        sheet is rotated to face the formation and starts hanging at rest
        (static equilibrium) if ``relax``; the bodies start hovering."""
        p = np.asarray(positions, dtype=float).reshape(3, 3)
        centre = p.mean(axis=0)
        cloth = Cloth.triangle(n, side, mass, center=(centre[0], centre[1], centre[2] - line_length),
                               params=params, wind=wind)
        # rotate the sheet so that corner "c" (azimuth 90°) points at body 0;
        # corners "a" and "b" are then at +120° and +240° from it
        az = np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0])
        rot = az[0] - math.pi / 2
        cr, sr = math.cos(rot), math.sin(rot)
        rel = cloth.x[:, :2] - centre[:2]
        cloth.x[:, 0] = centre[0] + cr * rel[:, 0] - sr * rel[:, 1]
        cloth.x[:, 1] = centre[1] + sr * rel[:, 0] + cr * rel[:, 1]
        free = {name: cloth.corners[name] for name in ("a", "b", "c")}
        bodies = []
        for i in range(3):  # body i holds line i: the free corner nearest in azimuth
            def gap(name: str) -> float:
                q = cloth.x[free[name], :2] - centre[:2]
                return abs(math.remainder(math.atan2(q[1], q[0]) - az[i], 2 * math.pi))
            name = min(free, key=gap)
            cloth.attach(free.pop(name), line_length, anchor=p[i])
            bodies.append(CrazyflieBody(position=p[i]))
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
