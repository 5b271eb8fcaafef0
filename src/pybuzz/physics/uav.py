"""A Crazyflie 2.x as a point mass (+ yaw) flown by its on-board cascaded
position controller.

The model follows the structure of the firmware's default PID position
controller, simplified to translational dynamics:

* **position loop** (P): ``v_sp = K_pos (p_sp - p) + v_ff``, the horizontal part
  clamped to ``max_velocity_xy`` (firmware ``xyVelMax`` = 1 m/s) and the
  vertical part to ``max_velocity_z`` (``zVelMax`` = 1 m/s);
* **velocity loop** (PI with anti-windup): ``a_cmd = K_vel (v_sp - v) + K_i ∫(v_sp - v)``;
* **thrust allocation**: the thrust vector ``T = M (a_cmd + g e_z)`` is clamped
  so that the vertical part is in ``[0, T_max]`` (``T_max = 0.042 kg * g``,
  the maximum take-off weight) and the tilt does not exceed ``max_tilt``
  (firmware ``rpLimit`` = 20°) nor the thrust magnitude ``T_max``;
  altitude has priority over horizontal acceleration;
* **attitude loop**: the realised thrust vector follows the commanded one with
  a first-order lag ``attitude_tau`` (a few tens of milliseconds);
* **body**: ``M dv/dt = T + F_ext - M g e_z - c_d v`` with a small linear
  aerodynamic drag, and a ground plane at ``ground_z`` (None: no ground).

The motors start off (the body rests on the ground or falls); any setpoint
turns them on; :meth:`CrazyflieBody.stop` turns them off again;
:meth:`CrazyflieBody.start_hovering` starts airborne with the loop already
balancing gravity (and a given constant external force).
:meth:`CrazyflieBody.step` integrates the body (semi-implicit Euler);
simulators that integrate it themselves (the fabric scene) call
:meth:`CrazyflieBody.controller_force` instead.

Default gains (measured with 10 ms steps): 1 m position step settles to 2 cm
in ~1.9 s without overshoot; take-off to 0.8 m overshoots by < 1 cm; a 10 g
hanging weight is held (37 g of the 42 g available), 20 g saturates and sinks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from .catenary import G

__all__ = ["CrazyflieParams", "CrazyflieBody"]


@dataclass
class CrazyflieParams:
    """Tunable constants of :class:`CrazyflieBody` (SI units)."""

    mass: float = 0.027
    max_takeoff_mass: float = 0.042
    g: float = G
    #: position loop gain (1/s), horizontal and vertical
    k_pos_xy: float = 2.0
    k_pos_z: float = 2.0
    #: velocity loop P (1/s) and I (1/s^2) gains
    k_vel_xy: float = 7.0
    k_vel_z: float = 7.0
    ki_vel_xy: float = 2.0
    ki_vel_z: float = 8.0
    #: anti-windup bound of the velocity-error integral (m)
    integral_limit: float = 2.0
    max_velocity_xy: float = 1.0
    max_velocity_z: float = 1.0
    max_tilt: float = math.radians(20.0)
    #: time constant of the attitude/thrust response (s)
    attitude_tau: float = 0.03
    #: linear aerodynamic drag coefficient (N s/m)
    drag: float = 0.005
    #: max yaw rate (rad/s) and yaw P gain (1/s)
    max_yaw_rate: float = math.radians(200.0)
    k_yaw: float = 4.0
    #: height of the ground plane (m); None disables it
    ground_z: Optional[float] = 0.0

    @property
    def max_thrust(self) -> float:
        """Maximum thrust (N): the weight of the maximum take-off mass."""
        return self.max_takeoff_mass * self.g


class CrazyflieBody:
    """Point-mass Crazyflie with the on-board cascaded position controller.

    Attributes:
        position, velocity: ``np.ndarray`` of shape (3,), world frame (m, m/s).
        yaw: heading (rad).
        motors_on: False until a setpoint is given, and after :meth:`stop`.
        thrust: magnitude (N) of the thrust applied in the last step.
        thrust_saturated: whether the last step hit the thrust or tilt limit.
    """

    MASS = 0.027
    MAX_TAKEOFF_MASS = 0.042

    def __init__(self, position: ArrayLike = (0.0, 0.0, 0.0), yaw: float = 0.0,
                 params: "CrazyflieParams | None" = None) -> None:
        self.params = params if params is not None else CrazyflieParams()
        self.position = np.array(position, dtype=float).reshape(3)
        self.velocity = np.zeros(3)
        self.yaw = float(yaw)
        self.motors_on = False
        self.thrust = 0.0
        self.thrust_saturated = False
        self._mode = "idle"  # "position" | "velocity" | "idle"
        self._pos_sp = self.position.copy()
        self._vel_ff = np.zeros(3)
        self._vel_sp = np.zeros(3)
        self._yaw_sp: Optional[float] = None
        self._yaw_rate_sp = 0.0
        self._integral = np.zeros(3)
        self._thrust_vec = np.zeros(3)  # realised thrust vector (N)
        self.time = 0.0

    # ------------------------------------------------------------------ commands
    def set_position_setpoint(self, position: ArrayLike, yaw: Optional[float] = None,
                              velocity_ff: Optional[ArrayLike] = None) -> None:
        """Fly to ``position`` (m); optional yaw (rad) and velocity feed-forward."""
        self._start_motors()
        self._mode = "position"
        self._pos_sp = np.array(position, dtype=float).reshape(3)
        self._yaw_sp = None if yaw is None else float(yaw)
        self._yaw_rate_sp = 0.0
        self._vel_ff = (np.zeros(3) if velocity_ff is None
                        else np.array(velocity_ff, dtype=float).reshape(3))

    def set_velocity_setpoint(self, velocity: ArrayLike, yaw_rate: float = 0.0) -> None:
        """Track a world-frame velocity (m/s) and a yaw rate (rad/s)."""
        self._start_motors()
        self._mode = "velocity"
        self._vel_sp = np.array(velocity, dtype=float).reshape(3)
        self._yaw_sp = None
        self._yaw_rate_sp = float(yaw_rate)

    def start_hovering(self, external_force: Optional[ArrayLike] = None) -> None:
        """Motors on, holding the current position, with the thrust and the
        velocity-loop integral already balancing gravity and the constant
        ``external_force`` (N): an airborne start without a transient."""
        p = self.params
        f = np.zeros(3) if external_force is None else np.asarray(external_force, float).reshape(3)
        self.motors_on = True
        self._mode = "position"
        self._pos_sp = self.position.copy()
        self._vel_ff = np.zeros(3)
        self._yaw_sp = self.yaw
        a = -f / p.mass  # acceleration the loop must add to cancel f
        ki = np.array([p.ki_vel_xy, p.ki_vel_xy, p.ki_vel_z])
        self._integral = np.clip(a / ki, -p.integral_limit, p.integral_limit)
        self._thrust_vec = p.mass * (ki * self._integral + np.array([0.0, 0.0, p.g]))

    def stop(self) -> None:
        """Cut the motors: no thrust until the next setpoint (the body falls)."""
        self.motors_on = False
        self._mode = "idle"
        self._integral[:] = 0.0
        self._thrust_vec[:] = 0.0

    def _start_motors(self) -> None:
        if not self.motors_on:
            self.motors_on = True
            self._integral[:] = 0.0
            # the thrust vector starts from zero and spins up through the lag

    # ------------------------------------------------------------------ dynamics
    @property
    def on_ground(self) -> bool:
        gz = self.params.ground_z
        return gz is not None and self.position[2] <= gz + 1e-9

    def _velocity_setpoint(self) -> tuple[float, float, float]:
        p = self.params
        if self._mode == "position":
            ff, sp, pos = self._vel_ff, self._pos_sp, self.position
            vx = ff[0] + p.k_pos_xy * (sp[0] - pos[0])
            vy = ff[1] + p.k_pos_xy * (sp[1] - pos[1])
            vz = ff[2] + p.k_pos_z * (sp[2] - pos[2])
        else:
            vx, vy, vz = (float(c) for c in self._vel_sp)
        vxy = math.hypot(vx, vy)
        if vxy > p.max_velocity_xy:
            f = p.max_velocity_xy / vxy
            vx, vy = vx * f, vy * f
        vz = min(max(vz, -p.max_velocity_z), p.max_velocity_z)
        return vx, vy, vz

    def _commanded_thrust(self, dt: float) -> tuple[np.ndarray, bool]:
        """Velocity PI -> thrust vector with altitude priority, tilt and thrust
        limits; conditional integration (the integral freezes while saturated)."""
        p = self.params
        sx, sy, sz = self._velocity_setpoint()
        v, i = self.velocity, self._integral
        ex, ey, ez = sx - v[0], sy - v[1], sz - v[2]
        m = p.mass
        tx = m * (p.k_vel_xy * ex + p.ki_vel_xy * i[0])
        ty = m * (p.k_vel_xy * ey + p.ki_vel_xy * i[1])
        tz = m * (p.k_vel_z * ez + p.ki_vel_z * i[2] + p.g)
        t_max = p.max_thrust
        saturated = False
        if tz > t_max:
            tz, saturated = t_max, True
        elif tz < 0.0:
            tz, saturated = 0.0, True
        nxy = math.hypot(tx, ty)
        lim = min(tz * math.tan(p.max_tilt), math.sqrt(max(t_max * t_max - tz * tz, 0.0)))
        if nxy > lim:
            f = lim / nxy
            tx, ty = tx * f, ty * f
            saturated = True
        if not saturated:
            lim_i = p.integral_limit
            i[0] = min(max(i[0] + ex * dt, -lim_i), lim_i)
            i[1] = min(max(i[1] + ey * dt, -lim_i), lim_i)
            i[2] = min(max(i[2] + ez * dt, -lim_i), lim_i)
        return np.array([tx, ty, tz]), saturated

    def controller_force(self, dt: float) -> np.ndarray:
        """Run the on-board controller for ``dt`` seconds and return the force
        (N) it applies with gravity and drag: ``thrust - c_d v - M g e_z``.
        Updates ``thrust``, ``thrust_saturated`` and ``yaw``.  Used by
        :meth:`step` and by simulators that integrate the body themselves
        (:class:`pybuzz.physics.scene.FabricScene`)."""
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        p = self.params
        if self.motors_on:
            cmd, sat = self._commanded_thrust(dt)
            alpha = 1.0 - math.exp(-dt / p.attitude_tau) if p.attitude_tau > 0 else 1.0
            self._thrust_vec += alpha * (cmd - self._thrust_vec)
            self.thrust_saturated = sat
            if self._yaw_sp is not None:
                e = (self._yaw_sp - self.yaw + math.pi) % (2 * math.pi) - math.pi
                rate = p.k_yaw * e
            else:
                rate = self._yaw_rate_sp
            rate = min(max(rate, -p.max_yaw_rate), p.max_yaw_rate)
            self.yaw = (self.yaw + rate * dt + math.pi) % (2 * math.pi) - math.pi
        else:
            self._thrust_vec[:] = 0.0
            self.thrust_saturated = False
        self.thrust = float(np.linalg.norm(self._thrust_vec))
        force = self._thrust_vec - p.drag * self.velocity
        force[2] -= p.mass * p.g
        return force

    def apply_ground(self) -> None:
        """Keep the body on or above the ground plane (stops it on contact)."""
        gz = self.params.ground_z
        if gz is not None and self.position[2] < gz:
            self.position[2] = gz
            self.velocity[:] = 0.0

    def step(self, dt: float, external_force: Optional[ArrayLike] = None) -> None:
        """Advance ``dt`` seconds; ``external_force`` (N, world frame) acts on the body."""
        p = self.params
        force = self.controller_force(dt)
        if external_force is not None:
            force = force + np.asarray(external_force, float).reshape(3)
        gz = p.ground_z
        if gz is not None and self.position[2] <= gz + 1e-9 and force[2] <= 0.0:
            # resting on the ground: the normal force cancels the downward push,
            # friction stops horizontal motion
            self.velocity[:] = 0.0
            self.position[2] = gz
            self.time += dt
            return
        # semi-implicit Euler
        self.velocity += force / p.mass * dt
        self.position += self.velocity * dt
        self.apply_ground()
        self.time += dt

    def __repr__(self) -> str:
        x, y, z = self.position
        return (f"CrazyflieBody(position=({x:.3f}, {y:.3f}, {z:.3f}), "
                f"motors_on={self.motors_on}, thrust={self.thrust:.4f})")
