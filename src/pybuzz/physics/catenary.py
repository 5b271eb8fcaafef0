"""Analytic payload model of the fabric study: the fabric as hanging cables.

Each of ``n`` robots, all at the same height, carries half of a catenary
whose vertex (the *connecting point*) lies directly below the centre of mass
of the swarm.  With ``L`` the cable length from a robot to the connecting
point and ``x0`` the horizontal distance from the robot to the centre of
mass, the catenary ``z(x) = a cosh(x / a)`` (vertex at ``x = 0``) has its
parameter ``a`` fixed by the arc length

    L = a sinh(x0 / a).

Per robot, the payload of mass ``m`` pulls with

* ``T_z = m g / n`` downwards (the weight of its half cable),
* ``T_x = T_z / sinh(x0 / a) = m g a / (n L)`` horizontally toward the
  centre of mass,

and ``k_p = dT_x/dx0`` at the equilibrium ``x0`` is the stiffness of the
equivalent spring that pulls a robot back toward the centre of mass for
small perturbations.  Differentiating ``L = a sinh(u)``, ``u = x0 / a`` at
constant ``L`` gives ``da/dx0 = cosh(u) / (u cosh(u) - sinh(u))`` and so

    k_p = m g / (n L) * cosh(u) / (u cosh(u) - sinh(u)).

All quantities are SI (metres, kilograms, newtons) unless stated otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "G",
    "CatenaryError",
    "solve_a",
    "horizontal_tension",
    "vertical_tension",
    "line_tension",
    "sag",
    "curve",
    "payload_stiffness",
    "HalfCatenary",
    "CatenaryPayload",
    "polygon_angles",
]

#: Standard gravity (m/s^2).
G = 9.80665


class CatenaryError(ValueError):
    """The requested catenary does not exist (e.g. a taut or over-stretched cable)."""


def _check(L: float, x0: float) -> None:
    if not (math.isfinite(L) and math.isfinite(x0)):
        raise CatenaryError(f"non-finite cable geometry: L={L!r}, x0={x0!r}")
    if x0 < 0:
        raise CatenaryError(f"horizontal distance x0 must be >= 0, got {x0!r}")
    if L <= 0:
        raise CatenaryError(f"cable length L must be > 0, got {L!r}")
    if L <= x0:
        raise CatenaryError(
            f"cable is taut or over-stretched: length L={L:.6g} must exceed the "
            f"horizontal distance x0={x0:.6g} (a catenary needs slack; as L -> x0 "
            f"the tension diverges)")


def _solve_u(ratio: float) -> float:
    """The ``u > 0`` with ``sinh(u) / u = ratio`` (ratio > 1)."""
    def f(u: float) -> float:
        return math.sinh(u) / u - ratio

    # sinh(u)/u > 1 + u^2/6, so u < sqrt(6 (ratio - 1)); and for u >= 1,
    # sinh(u)/u > e^u / (2.4 u) ... a doubling search is simplest and robust.
    lo = 1e-12
    hi = min(math.sqrt(6.0 * (ratio - 1.0)), 1.0) if ratio > 1.0 else 1e-6
    hi = max(hi, 1e-9)
    while f(hi) < 0.0:
        hi *= 2.0
        if hi > 1e3:  # pragma: no cover - ratio would exceed float range
            raise CatenaryError(f"cannot solve sinh(u)/u = {ratio!r}")
    if f(hi) == 0.0:
        return hi
    # very small slack: the series sinh(u)/u ~ 1 + u^2/6 is accurate enough
    if ratio - 1.0 < 1e-10:
        return math.sqrt(6.0 * (ratio - 1.0))
    return float(brentq(f, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))


def solve_a(L: float, x0: float) -> float:
    """The catenary parameter ``a`` solving ``L = a sinh(x0 / a)``.

    ``x0 == 0`` (robot right above the connecting point) returns ``0.0``: the
    cable hangs vertically.  ``L <= x0`` raises :class:`CatenaryError`.
    """
    L = float(L)
    x0 = float(x0)
    _check(L, x0)
    if x0 == 0.0:
        return 0.0
    u = _solve_u(L / x0)
    return x0 / u


def vertical_tension(mass: float, n: int, g: float = G) -> float:
    """``T_z = m g / n``: vertical pull of the payload on each of ``n`` robots."""
    if n < 1:
        raise ValueError(f"need at least one robot, got n={n}")
    if mass < 0:
        raise ValueError(f"payload mass must be >= 0, got {mass!r}")
    return mass * g / n


def horizontal_tension(mass: float, n: int, L: float, x0: float, g: float = G) -> float:
    """``T_x = m g a / (n L)``: horizontal pull toward the centre of mass."""
    a = solve_a(L, x0)
    return vertical_tension(mass, n, g) * a / L


def line_tension(mass: float, n: int, L: float, x0: float, g: float = G) -> float:
    """Magnitude of the cable tension at the robot: ``sqrt(T_x^2 + T_z^2)``."""
    a = solve_a(L, x0)
    return vertical_tension(mass, n, g) * math.hypot(a, L) / L


def sag(L: float, x0: float) -> float:
    """Depth of the connecting point below the robot: ``sqrt(L^2 + a^2) - a``."""
    a = solve_a(L, x0)
    return math.hypot(L, a) - a


def curve(L: float, x0: float, num: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Points of the half catenary: horizontal distance from the connecting
    point ``s in [0, x0]`` and height relative to the robot (<= 0)."""
    a = solve_a(L, x0)
    s = np.linspace(0.0, x0, num)
    if a == 0.0:
        return np.zeros(num), np.linspace(-L, 0.0, num)
    z = a * np.cosh(s / a) - a * math.cosh(x0 / a)
    return s, z


def payload_stiffness(mass: float, n: int, L: float, x0: float, g: float = G) -> float:
    """``k_p = dT_x/dx0`` (N/m), in closed form (see the module docstring)."""
    _check(float(L), float(x0))
    if x0 == 0.0:
        raise CatenaryError("k_p is undefined for x0 = 0 (vertical cable)")
    a = solve_a(L, x0)
    u = x0 / a
    if u < 1e-4:
        # u cosh u - sinh u = u^3/3 + u^5/30 + ...: avoid cancellation
        denom = u ** 3 / 3.0 + u ** 5 / 30.0
    else:
        denom = u * math.cosh(u) - math.sinh(u)
    da_dx0 = math.cosh(u) / denom
    return vertical_tension(mass, n, g) / L * da_dx0


@dataclass(frozen=True)
class HalfCatenary:
    """One robot's half catenary: all derived quantities at once."""

    mass: float
    n: int
    L: float
    x0: float
    g: float = G

    @property
    def a(self) -> float:
        return solve_a(self.L, self.x0)

    @property
    def T_z(self) -> float:
        return vertical_tension(self.mass, self.n, self.g)

    @property
    def T_x(self) -> float:
        return horizontal_tension(self.mass, self.n, self.L, self.x0, self.g)

    @property
    def tension(self) -> float:
        return line_tension(self.mass, self.n, self.L, self.x0, self.g)

    @property
    def sag(self) -> float:
        return sag(self.L, self.x0)

    @property
    def k_p(self) -> float:
        return payload_stiffness(self.mass, self.n, self.L, self.x0, self.g)


def polygon_angles(n: int) -> np.ndarray:
    """The angles ``theta_i`` (rad) of the paper's Eqn. Fx/Fy for a robot of a
    regular ``n``-gon formation in which every other robot is a neighbour:
    the angle, at the robot, between the direction to the centre of mass and
    the direction to neighbour ``i``.  For ``n = 3`` this is ``(-30°, +30°)``.
    """
    if n < 2:
        raise ValueError("a formation needs at least two robots")
    j = np.arange(1, n)
    # robot 0 at angle 0 on the circle, neighbour j at 2 pi j / n.  The inscribed
    # angle between the diameter through robot 0 and the chord to j is
    # (pi - 2 pi j / n) / 2, signed.
    return (np.pi - 2.0 * np.pi * j / n) / 2.0


@dataclass(frozen=True)
class CatenaryPayload:
    """``n`` robots in a regular polygon formation carrying a payload of mass
    ``mass`` through cables of length ``L`` each (robot -> connecting point).

    The formation controller is the spring-damper of the paper with spring
    constant ``k`` and rest length ``l0`` between every pair of robots (for
    ``n = 3`` all robots are mutual neighbours).
    """

    mass: float
    n: int
    L: float
    g: float = G

    def at_radius(self, radius: float) -> HalfCatenary:
        """The half catenary of each robot when the robots are ``radius`` from
        the centre of mass."""
        return HalfCatenary(self.mass, self.n, self.L, radius, self.g)

    def neighbour_distances(self, radius: float) -> np.ndarray:
        """Distances from robot 0 to robots ``1..n-1`` on the circle."""
        j = np.arange(1, self.n)
        return 2.0 * radius * np.sin(np.pi * j / self.n)

    def spring_radial_force(self, radius: float, k: float, l0: float) -> float:
        """Outward radial force on one robot from the virtual springs
        ``F_rep = -k (d - l0)`` to all other robots (positive = outward)."""
        j = np.arange(1, self.n)
        d = self.neighbour_distances(radius)
        # the unit vector from robot j to robot 0 has radial component sin(pi j / n)
        return float(np.sum(-k * (d - l0) * np.sin(np.pi * j / self.n)))

    def equilibrium_radius(self, k: float, l0: float,
                           bounds: Optional[Sequence[float]] = None) -> float:
        """Radius where the springs' outward push balances the payload's
        inward pull ``T_x`` (static equilibrium of the formation)."""
        if k <= 0:
            raise ValueError(f"spring constant must be > 0, got {k!r}")

        def f(r: float) -> float:
            return self.spring_radial_force(r, k, l0) - self.at_radius(r).T_x

        lo, hi = (bounds if bounds is not None else (self.L * 1e-6, self.L * (1 - 1e-9)))
        flo, fhi = f(lo), f(hi)
        if flo * fhi > 0:
            raise CatenaryError(
                f"no equilibrium radius in [{lo:.6g}, {hi:.6g}] for k={k!r}, l0={l0!r}: "
                f"the springs cannot balance the payload (net force {flo:.3g} .. {fhi:.3g} N)")
        return float(brentq(f, lo, hi, xtol=1e-13))

    def radius_for_spacing(self, spacing: float) -> float:
        """Circumradius of the regular ``n``-gon with side ``spacing``."""
        return spacing / (2.0 * math.sin(math.pi / self.n))

    def k_p(self, radius: float) -> float:
        return self.at_radius(radius).k_p

    def linearised_stiffness(self, radius: float, k: float, B: float = 0.0
                             ) -> tuple[float, float, float, float]:
        """``(k_x, k_y, B_x, B_y)`` of the paper for one robot at ``radius``."""
        th = polygon_angles(self.n)
        c2 = float(np.sum(np.cos(th) ** 2))
        s2 = float(np.sum(np.sin(th) ** 2))
        return self.k_p(radius) + k * c2, k * s2, B * c2, B * s2
