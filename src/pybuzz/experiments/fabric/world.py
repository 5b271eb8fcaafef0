"""The physics world of one flight: three Crazyflie bodies, the fabric, the air.

:class:`FabricWorld` owns the bodies.  Whoever flies them (the direct loop
of :mod:`.flight`, or emulated Crazyflies behind the ground station, see
:class:`WorldCrazyflie`) only sets their setpoints; the world integrates
them: with the fabric, bodies and cloth together in one implicit system
(:class:`pybuzz.physics.scene.FabricScene`), without it each body alone.
Time advances only through :meth:`FabricWorld.step`, in fixed physics steps
(a virtual clock), so a flight is reproducible from its seed.

Disturbances, all drawn from generators seeded from the flight's seed:

* the arena's air (Ornstein-Uhlenbeck turbulence + gusts, scaled by
  ``wind_scale``), spatially uniform; it acts on the sheet (aerodynamic drag
  of every triangle) and, if ``air_on_uavs`` (the default), through their
  linear drag on the Crazyflies too -- the same air on all three, so it
  correlates them even without fabric;
* the rotors' downwash on the sheet (:class:`pybuzz.physics.downwash.Downwash`,
  scaled by ``downwash``; 0 turns it off): each Crazyflie's four slipstreams,
  from its current thrust, with an independent turbulent intensity per
  vehicle;
* each Crazyflie's own disturbance (propwash, estimation and attitude
  errors), an independent OU force per vehicle;
* the manual placement on the platforms (a few millimetres).

The world also keeps the safety statistics of the flight: the smallest
distance between two Crazyflies and the steps in which each hit its thrust
or tilt limit.
"""
from __future__ import annotations

import copy
import functools
import math
from typing import Any, Optional, Sequence

import numpy as np

from ...physics.downwash import Downwash
from ...physics.scene import FabricScene
from ...physics.uav import CrazyflieBody
from ...physics.wind import CombinedWind, GustTrain, OUTurbulence
from .config import FlightConfig

__all__ = ["FabricWorld", "WorldCrazyflie", "start_positions"]


def start_positions(config: FlightConfig, rng: Optional[np.random.Generator]) -> np.ndarray:
    """(3, 3) platform positions: the triangle's corners (robot 0 ahead at
    azimuth 0, i.e. along +x, the direction of travel), with placement error
    drawn from ``rng`` (None: the nominal positions)."""
    az = np.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])
    p = np.stack([config.start_x + config.radius * np.cos(az),
                  config.start_y + config.radius * np.sin(az),
                  np.full(3, config.platform_height)], axis=1)
    if rng is not None and config.placement_noise > 0:
        p[:, :2] += rng.normal(0.0, config.placement_noise, size=(3, 2))
    return p


@functools.lru_cache(maxsize=8)
def _relaxed_scene(positions: bytes, side: float, mass: float, line_length: float,
                   nodes: int) -> FabricScene:
    p = np.frombuffer(positions, dtype=float).reshape(3, 3)
    return FabricScene.triangle(p, side=side, mass=mass, line_length=line_length, n=nodes)


class FabricWorld:
    """Bodies (and fabric) of one flight, stepped in fixed ``physics_dt`` steps."""

    def __init__(self, config: FlightConfig, seed: int) -> None:
        self.config = config
        ss = np.random.SeedSequence(int(seed))
        s_place, s_turb, s_gust, s_uav, s_wash = ss.spawn(5)
        rng_place = np.random.default_rng(s_place)
        self.start = start_positions(config, rng_place)
        self.wind = CombinedWind(
            OUTurbulence(sigma=tuple(config.wind_scale * np.asarray(config.turbulence)),
                         correlation_time=config.turbulence_time,
                         seed=int(s_turb.generate_state(1)[0])),
            GustTrain(rate=config.gust_rate, peak=config.wind_scale * config.gust_peak,
                      seed=int(s_gust.generate_state(1)[0])))
        self.disturbances = [
            OUTurbulence(sigma=config.uav_disturbance, correlation_time=config.uav_disturbance_time,
                         seed=int(s.generate_state(1)[0]))
            for s in s_uav.spawn(config.n_uavs)]
        self.scene: Optional[FabricScene] = None
        self.downwash: Optional[Downwash] = None
        if config.fabric:
            # the sheet hanging at rest below the nominal platforms (cached:
            # relaxing it is the slowest part of a flight), then each
            # Crazyflie moved by its placement error
            self.scene = copy.deepcopy(_relaxed_scene(
                start_positions(config, None).tobytes(), config.fabric_side, config.fabric_mass,
                config.line_length, config.fabric_nodes))
            self.scene.cloth.wind = self.wind
            self.bodies: list[CrazyflieBody] = self.scene.bodies
            for b, p in zip(self.bodies, self.start):
                b.position = p.copy()
            hold = [np.asarray(f, dtype=float) for f in self.scene.line_forces]
            if config.downwash > 0.0:
                self.downwash = Downwash(self.bodies, scale=config.downwash,
                                         intensity=config.downwash_intensity,
                                         seed=int(s_wash.generate_state(1)[0]))
                self.scene.cloth.local_air = self.downwash.velocity_at
        else:
            self.bodies = [CrazyflieBody(position=p) for p in self.start]
            hold = [np.zeros(3) for _ in self.bodies]
        for body, f in zip(self.bodies, hold):
            # the marker rides on every Crazyflie; start hovering on the
            # platform, already balancing the hanging fabric
            body.params.mass = config.marker_mass + body.params.mass
            body.start_hovering(f)
        self.time = 0.0
        self.steps = 0
        n = len(self.bodies)
        #: steps at any limit of the on-board controller (thrust or tilt), and
        #: at the thrust limit itself (thrust >= 99.9 % of the maximum)
        self.saturated_steps = np.zeros(n, dtype=np.int64)
        self.thrust_limited_steps = np.zeros(n, dtype=np.int64)
        self.max_thrust = 0.0
        self.min_separation = math.inf
        #: whether the steps count in the statistics (off while landing after the flight)
        self.tracking = True
        self._update_stats()

    # ------------------------------------------------------------------ access
    @property
    def positions(self) -> np.ndarray:
        """(N, 3) body positions (a copy)."""
        return np.array([b.position for b in self.bodies])

    @property
    def yaws(self) -> np.ndarray:
        return np.array([b.yaw for b in self.bodies])

    # ------------------------------------------------------------------ dynamics
    def _forces(self, dt: float) -> np.ndarray:
        """External forces on the bodies for the coming step: own disturbance
        plus the drag of the air's velocity (the body's model subtracts
        ``c_d v``, the air adds ``c_d w``)."""
        air = self.wind.velocity if self.scene is not None else self.wind.advance(dt)
        out = np.empty((len(self.bodies), 3))
        for i, (b, d) in enumerate(zip(self.bodies, self.disturbances)):
            out[i] = d.advance(dt)
            if self.config.air_on_uavs:
                out[i] += b.params.drag * air
        return out

    def step(self, dt: Optional[float] = None) -> None:
        """Advance one physics step (``config.physics_dt`` by default)."""
        h = self.config.physics_dt if dt is None else float(dt)
        forces = self._forces(h)
        if self.downwash is not None:
            self.downwash.advance(h)
        if self.scene is not None:
            self.scene.step(h, external_forces=forces)
        else:
            for b, f in zip(self.bodies, forces):
                b.step(h, external_force=f)
        self.time += h
        self.steps += 1
        self._update_stats()

    def _update_stats(self) -> None:
        if not self.tracking:
            return
        p = self.positions
        n = p.shape[0]
        for i in range(n):
            for j in range(i + 1, n):
                d = float(np.linalg.norm(p[i] - p[j]))
                if d < self.min_separation:
                    self.min_separation = d
        for i, b in enumerate(self.bodies):
            if b.thrust_saturated:
                self.saturated_steps[i] += 1
            frac = b.thrust / b.params.max_thrust
            if frac >= 0.999:
                self.thrust_limited_steps[i] += 1
            if frac > self.max_thrust:
                self.max_thrust = frac


class WorldCrazyflie:
    """Factory of emulated Crazyflies whose body belongs to a :class:`FabricWorld`.

    ``WorldCrazyflie.make(world, i, index)`` returns a
    :class:`pybuzz.links.emulated.EmulatedCrazyflie` (reachable by cflib as
    ``emu://index`` once attached) whose body is ``world.bodies[i]`` and
    whose :meth:`step` runs the firmware's commander and controller on that
    body *without* integrating it: the world integrates all the bodies and
    the fabric together.  Register the emulators' ``step`` and then
    ``world.step`` on the ground station's virtual clock (same substep as
    ``physics_dt``), so that each substep is: every commander sets its
    body's setpoint, then one world step.
    """

    @staticmethod
    def make(world: FabricWorld, i: int, index: int) -> Any:
        from ...links.emulated import EmulatedCrazyflie

        body = world.bodies[i]

        class _WorldCrazyflie(EmulatedCrazyflie):  # type: ignore[misc, valid-type]
            def step(self, dt: float) -> None:
                with self.lock:
                    self._controller(dt)
                    self.time += dt
                    self._emit_logs()

        return _WorldCrazyflie(index, position=tuple(body.position),
                               body_factory=lambda _p, _y: body)


def pairwise_distances(p: np.ndarray, axes: Sequence[int] = (0, 1)) -> np.ndarray:
    """(T, pairs) distances between every pair of robots of ``p`` (T, R, 3+)."""
    ax = list(axes)
    R = p.shape[1]
    cols = [np.linalg.norm(p[:, i, ax] - p[:, j, ax], axis=1)
            for i in range(R) for j in range(i + 1, R)]
    return np.stack(cols, axis=1)
