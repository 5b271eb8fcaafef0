"""Parameters of the formation controllers of the fabric study.

Tuning ``k`` and ``B`` (spring-damper, and through ``eps = k``,
``sigma = l0`` the Lennard-Jones controller too)
--------------------------------------------------------------------------
Linearised about the formation, one robot sees along ``x`` (toward the
centre of mass) a spring ``k_x = k_p + k C`` and a damper ``B_x = B C``, and
along ``y`` a spring ``k_y = k S`` and a damper ``B_y = B S``, with
``C = sum cos^2(theta_i)`` and ``S = sum sin^2(theta_i)`` over its neighbours
(``theta_i``: angle at the robot between the centre of mass and neighbour i).
Each axis is a mass-spring-damper with damping ratio
``zeta = B_axis / (2 sqrt(k_axis M))``.  Both are critical (zeta = 1) when

    B^2 S^2 = 4 M k S   and   B^2 C^2 = 4 M (k_p + k C)
    =>  k = k_p S / (C (C - S)),   B = 2 sqrt(M k / S),

which needs ``C > S`` (true for the 3-robot equilateral formation:
``theta = ±30°``, ``C = 3/2``, ``S = 1/2``, so ``k = k_p / 3``,
``B = 2 sqrt(2 M k)``).  Formations with ``C <= S`` cannot have both axes
critical (``zeta_x / zeta_y <= sqrt(C / S)`` for every ``k``);
:func:`tune_critical` then takes ``k = k_p`` and the ``B`` that makes
``zeta_x zeta_y = 1``.

Which mass?  The paper attaches the spring and damper "to the Crazyflie's
mass": ``M`` = the UAV mass (27 g, plus optionally its share of the payload
``m / n``, which hangs from it and moves with it: ``mass_model="loaded"``).
This is the mass an ideal *force* command would accelerate.  On the real
system the formation output is a displacement/velocity setpoint that the
on-board cascaded controller tracks, so the formation force is effectively
divided by a gain (units: the hub's length unit per newton); the damping
ratio is unchanged when ``k``, ``B`` and ``k_p`` are all scaled by the same
gain, which is why only the ratios matter for the tuning and the same
``(k, B)`` can be rescaled to the script's units with :func:`to_script_units`.

Distance-rate estimator
-----------------------
:class:`DistanceRateEstimator` is the exponentially weighted average of the
paper, ``d~_n = w_n d~_{n-1} + (1 - w_n) d_n``, ``d~_0 = d_0``,
``w_n = exp(-(t_n - t_{n-1}) / tau)``, with the two rate estimates

* irregular sampling: ``d' ~ (d_n - d~_n) / tau`` (needs ``tau >> dt``);
* fixed period ``dt``: ``d' ~ (1 - w)(d_n - d~_n) / (w dt)``, exact for a
  constant rate once the start-up transient ``w^n`` has decayed.

The Buzz scripts ``buzz_scripts/spring_damper.bzz`` implement the same
estimator per neighbour.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike

from ...physics.catenary import G, CatenaryPayload, polygon_angles
from ...physics.uav import CrazyflieBody

__all__ = ["measured_k_p", "cloth_k_p", "FormationTuning", "angle_sums", "damping_ratios", "tune_critical",
           "tune_for_payload", "DistanceRateEstimator", "to_script_units", "script_globals"]


def angle_sums(thetas: ArrayLike) -> tuple[float, float]:
    """``(sum cos^2 theta_i, sum sin^2 theta_i)``."""
    th = np.asarray(thetas, dtype=float)
    return float(np.sum(np.cos(th) ** 2)), float(np.sum(np.sin(th) ** 2))


def damping_ratios(k: float, B: float, k_p: float, thetas: ArrayLike,
                   mass: float) -> tuple[float, float]:
    """``(zeta_x, zeta_y)`` of the linearised robot."""
    C, S = angle_sums(thetas)
    kx, ky = k_p + k * C, k * S
    bx, by = B * C, B * S
    zx = bx / (2.0 * math.sqrt(kx * mass)) if kx > 0 else math.inf
    zy = by / (2.0 * math.sqrt(ky * mass)) if ky > 0 else math.inf
    return zx, zy


@dataclass(frozen=True)
class FormationTuning:
    """Result of :func:`tune_critical` (SI: N/m, N s/m, kg)."""

    k: float
    B: float
    k_p: float
    mass: float
    zeta_x: float
    zeta_y: float
    #: natural frequencies (rad/s) of the two axes
    omega_x: float
    omega_y: float


def tune_critical(k_p: float, thetas: ArrayLike, mass: float) -> FormationTuning:
    """``k`` and ``B`` making both axes (nearly) critically damped."""
    if k_p <= 0 or mass <= 0:
        raise ValueError("k_p and mass must be > 0")
    C, S = angle_sums(thetas)
    if S <= 1e-12 * max(C, 1.0):
        raise ValueError("the y axis has no spring (all neighbours on the x axis)")
    if C > S:
        k = k_p * S / (C * (C - S))
        B = 2.0 * math.sqrt(mass * k / S)
    else:
        # zeta_x / zeta_y <= sqrt(C / S) < 1 for every k: no exact solution.
        # Take the formation as stiff as the payload (k = k_p) and B such that
        # zeta_x * zeta_y = 1 (log-symmetric around critical).
        if C <= 1e-12 * S:
            raise ValueError("the x axis has no damper (all neighbours on the y axis)")
        k = k_p
        B = 2.0 * math.sqrt(mass) * ((k_p + k * C) * k * S) ** 0.25 / math.sqrt(C * S)
    zx, zy = damping_ratios(k, B, k_p, thetas, mass)
    return FormationTuning(k, B, k_p, mass, zx, zy,
                           math.sqrt((k_p + k * C) / mass), math.sqrt(k * S / mass))


def tune_for_payload(fabric_mass: float, cable_length: float, radius: float, n: int = 3,
                     uav_mass: float = CrazyflieBody.MASS, mass_model: str = "uav",
                     g: float = G) -> FormationTuning:
    """Tune for ``n`` robots on a circle of ``radius`` carrying ``fabric_mass``
    through half catenaries of length ``cable_length`` (robot -> connecting
    point).  ``mass_model``: ``"uav"`` (the UAV mass, as in the paper) or
    ``"loaded"`` (UAV mass + fabric_mass / n)."""
    payload = CatenaryPayload(fabric_mass, n, cable_length, g)
    k_p = payload.k_p(radius)
    if mass_model == "uav":
        M = uav_mass
    elif mass_model == "loaded":
        M = uav_mass + fabric_mass / n
    else:
        raise ValueError(f"unknown mass_model {mass_model!r} (use 'uav' or 'loaded')")
    return tune_critical(k_p, polygon_angles(n), M)


def to_script_units(tuning: FormationTuning, gain: float = 1.0) -> dict[str, float]:
    """Globals ``k``, ``B`` and ``eps`` for the Buzz scripts.

    The scripts turn the formation force into a velocity command
    ``v = w_form * F``; a force law evaluated on distances in the hub's length
    unit and returning a command in that same unit per second makes ``k``
    (1/s after the gain) independent of the length unit.  ``gain`` (m/s per N)
    converts the SI tuning into that command scale; the damping *ratios* are
    unchanged because ``k``, ``B`` and ``k_p`` scale together.
    """
    return {"k": tuning.k * gain, "B": tuning.B * gain, "eps": tuning.k * gain}


def script_globals(tuning: FormationTuning, spacing: float, gain: float = 1.0,
                   tau: float = 0.5, dt: float = 0.1, length_unit: float = 1.0) -> dict[str, float]:
    """All formation globals of ``spring_damper.bzz`` and ``lennard_jones.bzz``
    for robots ``spacing`` metres apart: ``k``, ``B``, ``eps`` (= k) from
    :func:`to_script_units`, ``l0`` = ``sigma`` = the spacing in the hub's
    length unit (``length_unit`` per metre: 1 for metres, 100 for
    centimetres), the estimator's ``tau`` and the control period ``dt`` (s).

    With velocity commands the payload's steady pull is held by the on-board
    controller's integral, so the formation rests at ``d = l0``: the rest
    length is the wanted spacing (no pre-compression to balance ``T_x``)."""
    out = to_script_units(tuning, gain)
    out.update({"l0": spacing * length_unit, "sigma": spacing * length_unit,
                "tau": float(tau), "dt": float(dt)})
    return out


@functools.lru_cache(maxsize=16)
def cloth_k_p(fabric_mass: float, side: float, line_length: float, nodes: int, radius: float,
              rel_step: float = 0.03) -> float:
    """``k_p = dT_x/dx0`` (N/m) of the simulated cloth: the mean horizontal line
    force on the 3 bodies of the sheet relaxed at rest with the bodies at
    ``radius (1 -+ rel_step)`` from the centre, by central difference."""
    from ...physics.scene import FabricScene

    out = []
    for r in (radius * (1.0 - rel_step), radius * (1.0 + rel_step)):
        az = np.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])
        p = np.stack([r * np.cos(az), r * np.sin(az), np.ones(3)], axis=1)
        sc = FabricScene.triangle(p, side=side, mass=fabric_mass, line_length=line_length,
                                  n=nodes)
        out.append(float(np.linalg.norm(np.asarray(sc.line_forces)[:, :2], axis=1).mean()))
    return (out[1] - out[0]) / (2.0 * rel_step * radius)


def measured_k_p(config: Any) -> float:
    """:func:`cloth_k_p` of a :class:`.config.FlightConfig`'s fabric and formation."""
    return cloth_k_p(float(config.fabric_mass), float(config.fabric_side),
                     float(config.line_length), int(config.fabric_nodes), float(config.radius))


class DistanceRateEstimator:
    """Exponentially weighted estimate of ``d'`` from samples ``(t_n, d_n)``.

    ``fixed_dt``: if given, use the fixed-period formula with
    ``w = exp(-fixed_dt / tau)`` (the sample times are then only used for the
    first sample); otherwise the irregular-sampling formula.
    """

    def __init__(self, tau: float, fixed_dt: Optional[float] = None) -> None:
        if tau <= 0:
            raise ValueError("tau must be > 0")
        if fixed_dt is not None and fixed_dt <= 0:
            raise ValueError("fixed_dt must be > 0")
        self.tau = float(tau)
        self.fixed_dt = fixed_dt
        self.d_tilde: Optional[float] = None
        self.t_last: Optional[float] = None

    def update(self, t: float, d: float) -> float:
        """Feed one sample; returns the current rate estimate (0 for the first)."""
        if self.d_tilde is None:
            self.d_tilde = float(d)
            self.t_last = float(t)
            return 0.0
        if self.fixed_dt is not None:
            w = math.exp(-self.fixed_dt / self.tau)
        else:
            dt = float(t) - float(self.t_last)
            if dt < 0:
                raise ValueError("sample times must not decrease")
            w = math.exp(-dt / self.tau)
        self.t_last = float(t)
        self.d_tilde = w * self.d_tilde + (1.0 - w) * float(d)
        if self.fixed_dt is not None:
            return (1.0 - w) * (float(d) - self.d_tilde) / (w * self.fixed_dt)
        return (float(d) - self.d_tilde) / self.tau

    def run(self, t: ArrayLike, d: ArrayLike) -> np.ndarray:
        """Feed a whole series; returns the estimate after every sample."""
        return np.array([self.update(ti, di) for ti, di in zip(np.asarray(t, float), np.asarray(d, float))])
