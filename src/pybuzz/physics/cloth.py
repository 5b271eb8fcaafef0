"""A fast numpy mass-spring cloth with lines tying particles to UAVs.

Model
-----
* **Particles** of a triangulated sheet (a rectangular grid or an equilateral
  triangle lattice), each with the mass lumped from a third of the area of its
  triangles.
* **Springs**: *structural* (lattice edges), *shear* (quad diagonals of a
  rectangular grid; the triangle lattice is shear-stiff by construction) and
  *bending* (every second lattice node along a lattice line, much softer).
  Each spring has a stiffness and a dashpot along its axis.
* **Gravity** and **aerodynamics**: every triangle feels quadratic drag
  ``-1/2 rho C_d A |v_n| v_n`` on the normal component of its velocity
  relative to the wind (plus a small skin-friction term on the tangential
  component), shared equally by its three vertices.  The wind is any model of
  :mod:`pybuzz.physics.wind` (e.g. seeded Ornstein-Uhlenbeck turbulence).
* **Lines** (the fishing line of the study): a line ties a particle to an
  *anchor* (a UAV).  It is inextensible-when-taut, modelled as a very stiff
  one-sided spring with a dashpot: it pulls only when stretched beyond its
  length and never pushes.  :meth:`Cloth.step` returns the force each line
  exerted on its anchor, averaged over the step.

Integration is semi-implicit (symplectic) Euler with fixed sub-steps; the
sub-step is chosen from a Gershgorin bound on the highest natural frequency
of the spring network (including the lines) so the integration is stable for
any stiffness.  One step costs two sparse matrix products plus a few dozen
vectorised numpy operations, whatever the number of springs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from .catenary import G
from .wind import NoWind, WindModel

__all__ = ["ClothParams", "Cloth"]

AIR_DENSITY = 1.204  # kg/m^3 at 20 °C


@dataclass
class ClothParams:
    """Material and simulation constants (SI units)."""

    #: structural spring constant of one lattice edge (N/m)
    stiffness: float = 60.0
    #: shear springs' constant as a fraction of ``stiffness``
    shear: float = 0.5
    #: bending springs' constant as a fraction of ``stiffness``
    bending: float = 0.02
    #: stiffness in compression as a fraction of the stiffness in tension
    #: (fabric buckles instead of resisting in-plane compression)
    compression: float = 0.1
    #: damping ratio of every spring (relative to a two-particle oscillator)
    damping_ratio: float = 0.3
    #: normal drag coefficient of the sheet and tangential skin friction
    drag_coefficient: float = 1.2
    friction_coefficient: float = 0.02
    air_density: float = AIR_DENSITY
    #: line (fishing line) stiffness (N/m) and damping ratio
    line_stiffness: float = 300.0
    line_damping_ratio: float = 0.5
    g: float = G
    #: largest sub-step (s); the stability bound may make it smaller
    max_substep: float = 1e-3
    #: fraction of the stability limit 2/omega_max used as the sub-step
    safety: float = 0.5


def _triangle_lattice(n: int, side: float) -> tuple[np.ndarray, list, list, list]:
    """Nodes, edges, bending pairs and triangles of an equilateral triangle."""
    idx = {}
    pts = []
    h = side / (n - 1)
    for j in range(n):
        for i in range(n - j):
            idx[(i, j)] = len(pts)
            pts.append((h * (i + 0.5 * j), h * (math.sqrt(3) / 2) * j))
    edges, bend, tris = [], [], []
    for (i, j), a in idx.items():
        for di, dj in ((1, 0), (0, 1), (-1, 1)):
            b = idx.get((i + di, j + dj))
            if b is not None:
                edges.append((a, b))
            c = idx.get((i + 2 * di, j + 2 * dj))
            if c is not None:
                bend.append((a, c))
        b, c = idx.get((i + 1, j)), idx.get((i, j + 1))
        if b is not None and c is not None:
            tris.append((a, b, c))  # "up" triangle, counter-clockwise
        b, c = idx.get((i + 1, j - 1)), idx.get((i + 1, j))
        if j >= 1 and b is not None and c is not None:
            tris.append((a, b, c))  # "down" triangle, counter-clockwise
    p = np.array(pts, dtype=float)
    p -= np.array([side / 2, side * math.sqrt(3) / 6])  # centroid at the origin
    return p, edges, bend, tris


def _rect_grid(nx: int, ny: int, width: float, height: float
               ) -> tuple[np.ndarray, list, list, list, list]:
    xs = np.linspace(-width / 2, width / 2, nx)
    ys = np.linspace(-height / 2, height / 2, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    p = np.stack([X.ravel(), Y.ravel()], axis=1)

    def k(i: int, j: int) -> int:
        return i * ny + j

    edges, shear, bend, tris = [], [], [], []
    for i in range(nx):
        for j in range(ny):
            if i + 1 < nx:
                edges.append((k(i, j), k(i + 1, j)))
            if j + 1 < ny:
                edges.append((k(i, j), k(i, j + 1)))
            if i + 1 < nx and j + 1 < ny:
                shear.append((k(i, j), k(i + 1, j + 1)))
                shear.append((k(i + 1, j), k(i, j + 1)))
                tris.append((k(i, j), k(i + 1, j), k(i + 1, j + 1)))
                tris.append((k(i, j), k(i + 1, j + 1), k(i, j + 1)))
            if i + 2 < nx:
                bend.append((k(i, j), k(i + 2, j)))
            if j + 2 < ny:
                bend.append((k(i, j), k(i, j + 2)))
    return p, edges, shear, bend, tris


class Cloth:
    """A triangulated mass-spring sheet.  Build it with :meth:`rectangle` or
    :meth:`triangle`, tie particles to anchors with :meth:`attach`, then call
    :meth:`set_anchors` and :meth:`step` once per control period.

    Attributes:
        x, v: particle positions and velocities, shape (N, 3).
        mass: particle masses (N,).
        corners: named particle indices of the sheet's corners.
        wind: the wind model (:class:`~pybuzz.physics.wind.NoWind` by default).
        time: simulated time (s).
    """

    def __init__(self, positions: ArrayLike, triangles: ArrayLike, springs: ArrayLike,
                 spring_k: ArrayLike, total_mass: float,
                 params: Optional[ClothParams] = None, wind: Optional[WindModel] = None,
                 corners: Optional[dict[str, int]] = None) -> None:
        self.params = params if params is not None else ClothParams()
        self.x = np.array(positions, dtype=float)
        n = self.x.shape[0]
        self.v = np.zeros_like(self.x)
        self.tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        sp_ = np.asarray(springs, dtype=np.int64).reshape(-1, 2)
        self.springs = sp_
        self.spring_k = np.asarray(spring_k, dtype=float).reshape(-1)
        self.rest = np.linalg.norm(self.x[sp_[:, 1]] - self.x[sp_[:, 0]], axis=1)
        self.total_mass = float(total_mass)
        # lumped masses: one third of the area of every incident triangle
        e1 = self.x[self.tris[:, 1]] - self.x[self.tris[:, 0]]
        e2 = self.x[self.tris[:, 2]] - self.x[self.tris[:, 0]]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        share = np.zeros(n)
        np.add.at(share, self.tris.ravel(), np.repeat(area / 3.0, 3))
        if np.any(share <= 0):
            raise ValueError("every particle must belong to a triangle")
        self.area = float(area.sum())
        self.mass = self.total_mass * share / share.sum()
        self.corners = dict(corners or {})
        self.wind: WindModel = wind if wind is not None else NoWind()
        self.time = 0.0
        self.pinned = np.zeros(n, dtype=bool)
        # lines
        self.line_particle = np.zeros(0, dtype=np.int64)
        self.line_length = np.zeros(0)
        self.anchor_pos = np.zeros((0, 3))
        self.anchor_vel = np.zeros((0, 3))
        self._build()

    # ------------------------------------------------------------ constructors
    @classmethod
    def triangle(cls, n: int = 9, side: float = 0.5, mass: float = 0.012,
                 center: ArrayLike = (0.0, 0.0, 0.0), params: Optional[ClothParams] = None,
                 wind: Optional[WindModel] = None) -> "Cloth":
        """An equilateral triangle of side ``side`` with ``n`` nodes per side,
        horizontal, centroid at ``center``; corners ``"a"``, ``"b"``, ``"c"``
        at azimuths -150°, -30° and 90° seen from the centroid."""
        if n < 3:
            raise ValueError("need at least 3 nodes per side")
        prm = params if params is not None else ClothParams()
        p2, edges, bend, tris = _triangle_lattice(n, side)
        p = np.zeros((len(p2), 3))
        p[:, :2] = p2
        p += np.asarray(center, dtype=float)
        springs = edges + bend
        k = [prm.stiffness] * len(edges) + [prm.stiffness * prm.bending] * len(bend)
        corners = {"a": 0, "b": n - 1, "c": len(p2) - 1}
        return cls(p, tris, springs, k, mass, prm, wind, corners)

    @classmethod
    def rectangle(cls, nx: int = 9, ny: int = 9, width: float = 0.4, height: float = 0.4,
                  mass: float = 0.012, center: ArrayLike = (0.0, 0.0, 0.0),
                  params: Optional[ClothParams] = None,
                  wind: Optional[WindModel] = None) -> "Cloth":
        """A horizontal ``width`` x ``height`` rectangle (x by y) with
        ``nx`` x ``ny`` nodes; corners ``"--"``, ``"+-"``, ``"++"``, ``"-+"``
        (signs of x and y)."""
        if nx < 2 or ny < 2:
            raise ValueError("need at least 2 x 2 nodes")
        prm = params if params is not None else ClothParams()
        p2, edges, shear, bend, tris = _rect_grid(nx, ny, width, height)
        p = np.zeros((len(p2), 3))
        p[:, :2] = p2
        p += np.asarray(center, dtype=float)
        springs = edges + shear + bend
        k = ([prm.stiffness] * len(edges) + [prm.stiffness * prm.shear] * len(shear)
             + [prm.stiffness * prm.bending] * len(bend))
        corners = {"--": 0, "-+": ny - 1, "+-": (nx - 1) * ny, "++": nx * ny - 1}
        return cls(p, tris, springs, k, mass, prm, wind, corners)

    # ------------------------------------------------------------ structure
    def _build(self) -> None:
        n = self.x.shape[0]
        E = self.springs.shape[0]
        T = self.tris.shape[0]
        i, j = self.springs[:, 0], self.springs[:, 1]
        rows = np.arange(E)
        D = sp.csr_matrix((np.r_[np.ones(E), -np.ones(E)], (np.r_[rows, rows], np.r_[j, i])),
                          shape=(E, n))
        tr = np.arange(T)
        Ta = self.tris[:, 0]
        Tb = self.tris[:, 1]
        Tc = self.tris[:, 2]
        E1 = sp.csr_matrix((np.r_[np.ones(T), -np.ones(T)], (np.r_[tr, tr], np.r_[Tb, Ta])), shape=(T, n))
        E2 = sp.csr_matrix((np.r_[np.ones(T), -np.ones(T)], (np.r_[tr, tr], np.r_[Tc, Ta])), shape=(T, n))
        Avg = sp.csr_matrix((np.full(3 * T, 1.0 / 3.0), (np.r_[tr, tr, tr], np.r_[Ta, Tb, Tc])),
                            shape=(T, n))
        self._gather = sp.vstack([D, E1, E2, Avg]).tocsr()
        self._scatter = sp.hstack([-D.T, Avg.T]).tocsr()
        self._E, self._T = E, T
        # reduced mass of each spring and its dashpot
        mi, mj = self.mass[i], self.mass[j]
        mu = mi * mj / (mi + mj)
        self.spring_c = 2.0 * self.params.damping_ratio * np.sqrt(self.spring_k * mu)
        self._k_comp = self.spring_k * self.params.compression
        self._update_inv_mass()

    def _update_inv_mass(self) -> None:
        self.inv_mass = np.where(self.pinned, 0.0, 1.0 / self.mass)
        self._gravity = np.zeros_like(self.x)
        self._gravity[:, 2] = -self.mass * self.params.g
        kl = self.params.line_stiffness
        mline = self.mass[self.line_particle] if self.line_particle.size else np.zeros(0)
        self.line_c = 2.0 * self.params.line_damping_ratio * np.sqrt(kl * mline)

    def pin(self, particles: Sequence[int]) -> None:
        """Fix particles in place (infinite mass); used by tests and demos."""
        self.pinned[np.asarray(particles, dtype=np.int64)] = True
        self.v[self.pinned] = 0.0
        self._update_inv_mass()

    def attach(self, particle: int, length: float, anchor: Optional[ArrayLike] = None) -> int:
        """Tie ``particle`` to a new anchor with a line of ``length`` (m).
        Returns the line index (the anchor index of :meth:`set_anchors`)."""
        particle = int(particle)
        if particle in set(self.line_particle.tolist()):
            raise ValueError(f"particle {particle} already has a line")
        if length < 0:
            raise ValueError("line length must be >= 0")
        a = self.x[particle] + np.array([0.0, 0.0, length]) if anchor is None else \
            np.asarray(anchor, dtype=float).reshape(3)
        self.line_particle = np.r_[self.line_particle, particle]
        self.line_length = np.r_[self.line_length, float(length)]
        self.anchor_pos = np.vstack([self.anchor_pos, a])
        self.anchor_vel = np.vstack([self.anchor_vel, np.zeros(3)])
        self._update_inv_mass()
        return len(self.line_particle) - 1

    def set_anchors(self, positions: ArrayLike, velocities: Optional[ArrayLike] = None) -> None:
        """Anchor (UAV) positions now and their velocities over the next step."""
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        if p.shape[0] != self.line_particle.size:
            raise ValueError(f"expected {self.line_particle.size} anchors, got {p.shape[0]}")
        self.anchor_pos = p.copy()
        self.anchor_vel = (np.zeros_like(p) if velocities is None
                           else np.asarray(velocities, dtype=float).reshape(-1, 3).copy())

    def translate(self, offset: ArrayLike) -> None:
        """Move the whole sheet (and the anchors) rigidly."""
        o = np.asarray(offset, dtype=float)
        self.x += o
        self.anchor_pos = self.anchor_pos + o

    # ------------------------------------------------------------ dynamics
    def stable_substep(self) -> float:
        """Sub-step used by :meth:`step`: ``safety * 2 / omega_max`` (capped by
        ``max_substep``) with ``omega_max^2 <= max_p 2 sum_e k_e / m_p``
        (Gershgorin), damping included through ``(sqrt(1+z^2) - z)``."""
        n = self.x.shape[0]
        ksum = np.zeros(n)
        np.add.at(ksum, self.springs.ravel(), np.repeat(self.spring_k, 2))
        if self.line_particle.size:
            np.add.at(ksum, self.line_particle, self.params.line_stiffness)
        w2 = np.max(np.where(self.pinned, 0.0, 2.0 * ksum / self.mass))
        if w2 <= 0:
            return self.params.max_substep
        z = max(self.params.damping_ratio, self.params.line_damping_ratio)
        h = self.params.safety * 2.0 / math.sqrt(w2) * (math.sqrt(1 + z * z) - z)
        return min(h, self.params.max_substep)

    def _forces(self, x: np.ndarray, v: np.ndarray, wind: np.ndarray,
                anchors: np.ndarray, anchor_vel: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Total force on each particle and the force of each line on its anchor."""
        E, T = self._E, self._T
        Y = self._gather @ np.hstack([x, v])
        dx = Y[:E, :3]
        dv = Y[:E, 3:]
        L = np.sqrt(np.einsum("ij,ij->i", dx, dx))
        u = dx / L[:, None]
        ext = L - self.rest
        s = (np.where(ext > 0.0, self.spring_k, self._k_comp) * ext
             + self.spring_c * np.einsum("ij,ij->i", dv, u))
        # aerodynamics per triangle
        e1 = Y[E:E + T, :3]
        e2 = Y[E + T:E + 2 * T, :3]
        vrel = Y[E + 2 * T:, 3:] - wind
        nrm = np.empty((T, 3))
        nrm[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        nrm[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        nrm[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        twice_area = np.sqrt(np.einsum("ij,ij->i", nrm, nrm))
        nhat = nrm / twice_area[:, None]
        vn = np.einsum("ij,ij->i", vrel, nhat)
        vt = vrel - vn[:, None] * nhat
        vt_mag = np.sqrt(np.einsum("ij,ij->i", vt, vt))
        prm = self.params
        q = -0.25 * prm.air_density * twice_area  # -1/2 rho A
        f_aero = (q * prm.drag_coefficient * np.abs(vn))[:, None] * nhat * vn[:, None] \
            + (q * prm.friction_coefficient * vt_mag)[:, None] * vt
        F = self._scatter @ np.vstack([s[:, None] * u, f_aero])
        F += self._gravity
        # lines
        on_anchor = np.zeros_like(anchors)
        if self.line_particle.size:
            lp = self.line_particle
            dl = anchors - x[lp]
            Ll = np.sqrt(np.einsum("ij,ij->i", dl, dl))
            ul = dl / np.maximum(Ll, 1e-12)[:, None]
            stretch = Ll - self.line_length
            rate = np.einsum("ij,ij->i", anchor_vel - v[lp], ul)
            sl = np.where(stretch > 0.0,
                          np.maximum(prm.line_stiffness * stretch + self.line_c * rate, 0.0), 0.0)
            fl = sl[:, None] * ul
            F[lp] += fl
            on_anchor = -fl
        return F, on_anchor

    def step(self, dt: float) -> np.ndarray:
        """Advance ``dt`` seconds (sub-stepped; anchors move with the
        velocities given to :meth:`set_anchors`).  Returns the mean force (N)
        each line exerted on its anchor during the step, shape (K, 3)."""
        if dt <= 0:
            raise ValueError("dt must be > 0")
        if not hasattr(self, "_h") or self._h_key != self._key():
            self._h = self.stable_substep()
            self._h_key = self._key()
        nsub = max(1, int(math.ceil(dt / self._h - 1e-9)))
        h = dt / nsub
        x, v = self.x, self.v
        inv_m = self.inv_mass[:, None]
        acc = np.zeros_like(self.anchor_pos)
        a0 = self.anchor_pos
        av = self.anchor_vel
        for k in range(nsub):
            wind = self.wind.advance(h)
            anchors = a0 + av * (k * h)
            F, fa = self._forces(x, v, wind, anchors, av)
            v += (h * inv_m) * F
            x += h * v
            acc += fa
        self.anchor_pos = a0 + av * dt
        self.time += dt
        return acc / nsub

    def _key(self) -> tuple:
        return (self.line_particle.size, int(self.pinned.sum()), self.params.line_stiffness,
                self.params.stiffness, self.params.max_substep, self.params.safety)

    # ------------------------------------------------------------ diagnostics
    def potential_energy(self, x: Optional[np.ndarray] = None,
                         anchors: Optional[np.ndarray] = None) -> float:
        """Gravity + springs + lines (J)."""
        x = self.x if x is None else x
        anchors = self.anchor_pos if anchors is None else anchors
        d = x[self.springs[:, 1]] - x[self.springs[:, 0]]
        ext = np.linalg.norm(d, axis=1) - self.rest
        e = 0.5 * float(np.sum(np.where(ext > 0.0, self.spring_k, self._k_comp) * ext ** 2))
        e += float(np.sum(self.mass * self.params.g * x[:, 2]))
        if self.line_particle.size:
            Ll = np.linalg.norm(anchors - x[self.line_particle], axis=1)
            st = np.maximum(Ll - self.line_length, 0.0)
            e += 0.5 * self.params.line_stiffness * float(np.sum(st ** 2))
        return e

    def kinetic_energy(self) -> float:
        return 0.5 * float(np.sum(self.mass[:, None] * self.v ** 2 * (~self.pinned)[:, None]))

    def line_forces(self) -> np.ndarray:
        """Force of each line on its anchor in the current state (N), (K, 3)."""
        _, fa = self._forces(self.x, self.v, self.wind.velocity, self.anchor_pos, self.anchor_vel)
        return fa

    def relax(self, tol: float = 1e-12, maxiter: int = 20000) -> float:
        """Move the free particles to the static equilibrium (minimum of the
        potential energy for the current anchors), zero the velocities and
        return the final energy.  Uses L-BFGS on the exact gradient."""
        free = ~self.pinned
        x_fixed = self.x.copy()

        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            x = x_fixed.copy()
            x[free] = z.reshape(-1, 3)
            # conservative forces only: no damping, no aerodynamics
            d = x[self.springs[:, 1]] - x[self.springs[:, 0]]
            L = np.linalg.norm(d, axis=1)
            ext = L - self.rest
            s = np.where(ext > 0.0, self.spring_k, self._k_comp) * ext
            grad = np.zeros_like(x)
            f = (s / L)[:, None] * d
            np.add.at(grad, self.springs[:, 1], f)
            np.add.at(grad, self.springs[:, 0], -f)
            grad[:, 2] += self.mass * self.params.g
            if self.line_particle.size:
                dl = self.anchor_pos - x[self.line_particle]
                Ll = np.linalg.norm(dl, axis=1)
                st = np.maximum(Ll - self.line_length, 0.0)
                np.add.at(grad, self.line_particle,
                          -(self.params.line_stiffness * st / np.maximum(Ll, 1e-12))[:, None] * dl)
            return self.potential_energy(x), grad[free].ravel()

        res = minimize(fun, self.x[free].ravel(), jac=True, method="L-BFGS-B",
                       options={"ftol": tol, "gtol": 1e-10, "maxiter": maxiter, "maxcor": 30})
        self.x[free] = res.x.reshape(-1, 3)
        self.v[:] = 0.0
        return float(res.fun)
