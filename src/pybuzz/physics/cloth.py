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
  component), shared equally by its three vertices, evaluated at the start
  of every integration step.  The wind is any model of
  :mod:`pybuzz.physics.wind` (e.g. seeded Ornstein-Uhlenbeck turbulence),
  plus an optional spatially varying ``local_air`` averaged over each
  triangle's centroid and vertices (the rotors' downwash, :mod:`pybuzz.physics.downwash`).
* **Lines** (the fishing line of the study): a line ties a particle to an
  *anchor* (a UAV).  It is inextensible-when-taut: a very stiff one-sided
  spring with a dashpot (2000 N/m by default: 0.02 mm of stretch under the
  fabric's weight) that pulls only when stretched and never pushes.
  :meth:`Cloth.step` returns the force each line exerted on its anchor,
  averaged over the step.  Each tied particle carries an extra ``knot_mass``.
  The anchors are either kinematic (positions/velocities imposed) or dynamic
  bodies integrated in the same implicit system (how
  :class:`pybuzz.physics.scene.FabricScene` couples the UAVs: stable for any
  line stiffness, where a staggered UAV/cloth update blows up).

Integration is linearly implicit (backward) Euler (Baraff & Witkin 1998)
with a fixed step (``max_substep``, 10 ms by default): the stiff in-plane
springs and the lines would force an explicit integrator to ~0.1 ms steps,
whereas the implicit step is stable at the control period.  Each step
assembles the dense ``3N x 3N`` system with one ``bincount`` and solves it
with LAPACK, so the cost is dominated by a few dozen numpy calls (a 28-node
sheet with three dynamic UAV anchors: ~0.3 ms per step; a 20 s flight at
100 Hz with the UAV controllers takes ~1 s on this 2-core machine).  Backward Euler damps the stiff
stretch modes numerically and the slow swinging modes only slightly
(amplitude factor ``1/sqrt(1 + (omega h)^2)`` per step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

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
    #: extra mass at every tied particle (the knot and the fishing line), kg
    knot_mass: float = 0.0005
    #: stiffness (N/m) and damping ratio of the one-sided line springs: stiff
    #: enough that a taut line stretches by ~0.02 mm under the fabric's weight
    line_stiffness: float = 2000.0
    line_damping_ratio: float = 0.5
    g: float = G
    #: largest integration step (s); :meth:`Cloth.step` sub-steps to this
    max_substep: float = 0.01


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
        local_air: optional spatially varying air (see the attribute's comment).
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
        self.sheet_mass = self.total_mass * share / share.sum()
        self.corners = dict(corners or {})
        self.wind: WindModel = wind if wind is not None else NoWind()
        #: optional spatially varying air added to the uniform wind: a callable
        #: (M, 3) points -> (M, 3) air velocities; a triangle feels the mean of
        #: its values at the centroid and the three vertices (e.g. :meth:`pybuzz.physics.downwash.Downwash.velocity_at`)
        self.local_air: Optional[Callable[[np.ndarray], np.ndarray]] = None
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
    def triangle(cls, n: int = 7, side: float = 0.5, mass: float = 0.012,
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
    def rectangle(cls, nx: int = 6, ny: int = 6, width: float = 0.4, height: float = 0.4,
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
        Ta, Tb, Tc = self.tris[:, 0], self.tris[:, 1], self.tris[:, 2]
        E1 = sp.csr_matrix((np.r_[np.ones(T), -np.ones(T)], (np.r_[tr, tr], np.r_[Tb, Ta])), shape=(T, n))
        E2 = sp.csr_matrix((np.r_[np.ones(T), -np.ones(T)], (np.r_[tr, tr], np.r_[Tc, Ta])), shape=(T, n))
        Avg = sp.csr_matrix((np.full(3 * T, 1.0 / 3.0), (np.r_[tr, tr, tr], np.r_[Ta, Tb, Tc])),
                            shape=(T, n))
        self._D = D
        self._DT = (-D.T).tocsr()
        self._tri_gather = sp.vstack([E1, E2, Avg]).tocsr()
        self._tri_scatter = Avg.T.tocsr()
        self._E, self._T = E, T
        # state as one (N, 6) array so that one sparse product gathers x and v
        self._state = np.zeros((n, 6))
        self._state[:, :3] = self.x
        self._state[:, 3:] = self.v
        self.x = self._state[:, :3]
        self.v = self._state[:, 3:]
        self._k_comp = self.spring_k * self.params.compression
        # flat indices of the 3x3 blocks (i,i), (j,j), (i,j), (j,i) of every spring
        r3 = np.arange(3)
        def blocks(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            rows = 3 * a[:, None, None] + r3[None, :, None]
            cols = 3 * b[:, None, None] + r3[None, None, :]
            return (rows * (3 * n) + cols).reshape(-1, 9)
        self._blk_index = np.concatenate([blocks(i, i), blocks(j, j), blocks(i, j), blocks(j, i)]).ravel()
        self._diag = np.arange(3 * n)
        self._eye = np.eye(3)
        self._update_masses()

    def _update_masses(self) -> None:
        self.mass = self.sheet_mass.copy()
        if self.line_particle.size:
            self.mass[self.line_particle] += self.params.knot_mass
        i, j = self.springs[:, 0], self.springs[:, 1]
        mi, mj = self.mass[i], self.mass[j]
        mu = mi * mj / (mi + mj)
        self.spring_c = 2.0 * self.params.damping_ratio * np.sqrt(self.spring_k * mu)
        self.inv_mass = np.where(self.pinned, 0.0, 1.0 / self.mass)
        self._gravity = np.zeros_like(self.x)
        self._gravity[:, 2] = -self.mass * self.params.g
        mline = self.mass[self.line_particle]
        self.line_c = 2.0 * self.params.line_damping_ratio * np.sqrt(self.params.line_stiffness * mline)

    def pin(self, particles: Sequence[int]) -> None:
        """Fix particles in place (infinite mass); used by tests and demos."""
        self.pinned[np.asarray(particles, dtype=np.int64)] = True
        self.v[self.pinned] = 0.0
        self._update_masses()

    def attach(self, particle: int, length: float, anchor: Optional[ArrayLike] = None) -> int:
        """Tie ``particle`` to a new anchor with a line of ``length`` (m); the
        anchor starts ``length`` above the particle unless given.  Returns the
        line index (the anchor's row in :meth:`set_anchors`)."""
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
        self._update_masses()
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
    def aerodynamic_forces(self, wind: Optional[np.ndarray] = None) -> np.ndarray:
        """Aerodynamic force on every particle (N) for the current state."""
        T = self._T
        w = self.wind.velocity if wind is None else wind
        Y = self._tri_gather @ self._state
        e1 = Y[:T, :3]
        e2 = Y[T:2 * T, :3]
        if self.local_air is not None:
            # the triangle's mean air: its centroid and its three vertices
            # (a jet narrower than a triangle is not all-or-nothing)
            at_v = self.local_air(self.x)
            w = w + 0.25 * (self.local_air(Y[2 * T:, :3]) + at_v[self.tris].sum(axis=1))
        vrel = Y[2 * T:, 3:] - w
        nrm = np.empty((T, 3))
        nrm[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        nrm[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        nrm[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        twice_area = np.sqrt(np.einsum("ij,ij->i", nrm, nrm))
        nhat = nrm / np.maximum(twice_area, 1e-300)[:, None]
        vn = np.einsum("ij,ij->i", vrel, nhat)
        vt = vrel - vn[:, None] * nhat
        vt_mag = np.sqrt(np.einsum("ij,ij->i", vt, vt))
        prm = self.params
        q = -0.25 * prm.air_density * twice_area  # -1/2 rho A
        f = (q * prm.drag_coefficient * np.abs(vn) * vn)[:, None] * nhat \
            + (q * prm.friction_coefficient * vt_mag)[:, None] * vt
        return self._tri_scatter @ f

    def _spring_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per spring: unit vector u (i -> j), length, effective stiffness and
        tension (k ext + c rate); positive tension pulls i toward j."""
        Y = self._D @ self._state
        dx = Y[:, :3]
        L = np.sqrt(np.einsum("ij,ij->i", dx, dx))
        u = dx / L[:, None]
        ext = L - self.rest
        k = np.where(ext > 0.0, self.spring_k, self._k_comp)
        s = k * ext + self.spring_c * np.einsum("ij,ij->i", Y[:, 3:], u)
        return u, L, k, s

    def spring_forces(self) -> np.ndarray:
        """Force of the springs (and dashpots) on every particle (N)."""
        u, _, _, s = self._spring_terms()
        return self._DT @ (s[:, None] * u)

    def _line_terms(self, anchors: np.ndarray, anchor_vel: np.ndarray):
        """Per line: unit vector particle -> anchor, length, taut mask, tension."""
        lp = self.line_particle
        dl = anchors - self.x[lp]
        Ll = np.sqrt(np.einsum("ij,ij->i", dl, dl))
        ul = dl / np.maximum(Ll, 1e-12)[:, None]
        stretch = Ll - self.line_length
        taut = stretch > 0.0
        rate = np.einsum("ij,ij->i", anchor_vel - self.v[lp], ul)
        t = np.where(taut, np.maximum(self.params.line_stiffness * stretch + self.line_c * rate, 0.0), 0.0)
        return ul, Ll, taut, t

    def step(self, dt: float, anchor_mass: Optional[ArrayLike] = None,
             anchor_force: Optional[ArrayLike] = None) -> np.ndarray:
        """Advance ``dt`` seconds in sub-steps of at most ``params.max_substep``
        (linearly implicit Euler).  Returns the mean force (N) each line
        exerted on its anchor during the step, shape (K, 3).

        * Kinematic anchors (default): the anchors move with the velocities
          given to :meth:`set_anchors`.
        * Dynamic anchors: with ``anchor_mass`` (K,) the anchors are bodies of
          those masses, pushed by the constant ``anchor_force`` (K, 3) and by
          their lines, integrated in the same implicit system as the cloth
          (monolithic coupling: stable however stiff the lines are).  Their
          new state is in ``anchor_pos`` / ``anchor_vel``.
        """
        if dt <= 0:
            raise ValueError("dt must be > 0")
        nsub = max(1, int(math.ceil(dt / self.params.max_substep - 1e-9)))
        h = dt / nsub
        acc = np.zeros_like(self.anchor_pos)
        if anchor_mass is not None:
            am = np.asarray(anchor_mass, dtype=float).reshape(-1)
            af = (np.zeros_like(self.anchor_pos) if anchor_force is None
                  else np.asarray(anchor_force, dtype=float).reshape(-1, 3))
            for _ in range(nsub):
                wind = self.wind.advance(h)
                acc += self._implicit_step(h, wind, self.anchor_pos, self.anchor_vel, am, af)
        else:
            a0, av = self.anchor_pos, self.anchor_vel
            for k in range(nsub):
                wind = self.wind.advance(h)
                a1 = a0 + av * ((k + 1) * h)
                acc += self._implicit_step(h, wind, a1, av)
            self.anchor_pos = a0 + av * dt
        self.time += dt
        return acc / nsub

    def _implicit_step(self, h: float, wind: np.ndarray, anchors: np.ndarray,
                       anchor_vel: np.ndarray, anchor_mass: Optional[np.ndarray] = None,
                       anchor_force: Optional[np.ndarray] = None) -> np.ndarray:
        """One backward-Euler step linearised about the current state
        (Baraff & Witkin 1998): ``(M - h dF/dv - h^2 dF/dx) dv = h (F + h dF/dx v)``.
        Returns the force of the lines on their anchors at the end of the step."""
        n = self.x.shape[0]
        lp = self.line_particle
        K = lp.size
        dyn = anchor_mass is not None and K > 0
        nf = n + K if dyn else n
        u, L, k, s = self._spring_terms()
        F = self._DT @ (s[:, None] * u) + self._gravity + self.aerodynamic_forces(wind)
        # stiffness blocks K_e = k [u u^T + max(1 - r/L, 0) (I - u u^T)]
        uu = u[:, :, None] * u[:, None, :]
        geo = np.maximum(1.0 - self.rest / L, 0.0) * k
        Ke = (k - geo)[:, None, None] * uu + geo[:, None, None] * self._eye
        Be = (h * h) * Ke + (h * self.spring_c)[:, None, None] * uu
        # K v: relative velocity pushed through the stiffness blocks
        Kv = self._DT @ np.einsum("eab,eb->ea", Ke, self._D @ self.v)
        Bf = Be.reshape(-1, 9)
        A0 = np.bincount(self._blk_index, weights=np.concatenate([Bf, Bf, -Bf, -Bf]).ravel(),
                         minlength=9 * n * n).reshape(3 * n, 3 * n)
        A0[self._diag, self._diag] += np.repeat(self.mass, 3)
        rhs = np.zeros((nf, 3))
        rhs[:n] = h * (F + h * Kv)
        if dyn:
            A = np.zeros((3 * nf, 3 * nf))
            A[:3 * n, :3 * n] = A0
            d = np.arange(3 * n, 3 * nf)
            A[d, d] += np.repeat(anchor_mass, 3)
            rhs[n:] = h * anchor_force
        else:
            A = A0
        fixed = np.r_[self.pinned, np.zeros(nf - n, dtype=bool)]
        free = np.repeat(~fixed, 3) if fixed.any() else None
        if K == 0:
            dv = self._solve(A, rhs.ravel(), free).reshape(nf, 3)
            self.v += dv[:n]
            self.x += h * self.v
            return np.zeros((0, 3))
        # one-sided lines by an active set: a line that is taut or close to it
        # enters the linear system as a two-sided spring; lines that would end
        # the step compressed are dropped and the system is solved again
        va = anchor_vel
        dl = anchors - self.x[lp]
        Ll = np.sqrt(np.einsum("ij,ij->i", dl, dl))
        ul = dl / np.maximum(Ll, 1e-12)[:, None]
        stretch = Ll - self.line_length
        rate = np.einsum("ij,ij->i", va - self.v[lp], ul)
        margin = 2.0 * (self.params.g * h * h + np.linalg.norm(self.v[lp] - va, axis=1) * h)
        active = stretch > -margin
        kl = self.params.line_stiffness
        g = np.maximum(1.0 - self.line_length / np.maximum(Ll, 1e-12), 0.0)
        uq = ul[:, :, None] * ul[:, None, :]
        Kl = kl * ((1 - g)[:, None, None] * uq + g[:, None, None] * self._eye)
        Bl = (h * h) * Kl + (h * self.line_c)[:, None, None] * uq
        t_lin = (kl * stretch + self.line_c * rate)[:, None] * ul
        ipp, iaa, ipa, iap = self._line_index(n, dyn)
        if dyn:
            corr = (h * h) * np.einsum("qab,qb->qa", Kl, va - self.v[lp])
        else:
            corr = -(h * h) * np.einsum("qab,qb->qa", Kl, self.v[lp])
        for _ in range(K + 1):
            A2 = A.copy()
            A2f = A2.reshape(-1)
            rhs2 = rhs.copy()
            act = np.nonzero(active)[0]
            Ba = Bl[act].reshape(-1)
            A2f[ipp[act].ravel()] += Ba
            rhs2[lp[act]] += h * t_lin[act] + corr[act]
            if dyn:
                A2f[iaa[act].ravel()] += Ba
                A2f[ipa[act].ravel()] -= Ba
                A2f[iap[act].ravel()] -= Ba
                rhs2[n + act] -= h * t_lin[act] + corr[act]
            dv = self._solve(A2, rhs2.ravel(), free).reshape(nf, 3)
            v_new = self.v[lp] + dv[lp]
            x_new = self.x[lp] + h * v_new
            if dyn:
                va_new = va + dv[n:]
                a_new = anchors + h * va_new
            else:
                a_new = anchors
            end_stretch = np.linalg.norm(a_new - x_new, axis=1) - self.line_length
            drop = active & (end_stretch < 0.0)
            if not drop.any():
                break
            active &= ~drop
        self.v += dv[:n]
        self.x += h * self.v
        if dyn:
            self.anchor_vel = va + dv[n:]
            self.anchor_pos = anchors + h * self.anchor_vel
        ul, _, _, t = self._line_terms(self.anchor_pos if dyn else anchors,
                                       self.anchor_vel if dyn else anchor_vel)
        return -t[:, None] * ul

    def _line_index(self, n: int, dyn: bool) -> tuple[np.ndarray, ...]:
        """Flat indices (K, 9) of the 3x3 blocks (p,p), (a,a), (p,a), (a,p) of
        every line in the (dynamic-anchor) system matrix."""
        key = (n, self.line_particle.size, dyn, tuple(self.line_particle.tolist()))
        cache = getattr(self, "_line_index_cache", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        K = self.line_particle.size
        nf = n + K if dyn else n
        r3 = np.arange(3)

        def blk(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            rows = 3 * a[:, None, None] + r3[None, :, None]
            cols = 3 * b[:, None, None] + r3[None, None, :]
            return (rows * (3 * nf) + cols).reshape(-1, 9)

        p = self.line_particle
        a = n + np.arange(K)
        out = (blk(p, p), blk(a, a), blk(p, a), blk(a, p))
        self._line_index_cache = (key, out)
        return out

    @staticmethod
    def _solve(A: np.ndarray, b: np.ndarray, free: Optional[np.ndarray]) -> np.ndarray:
        if free is None:
            return np.linalg.solve(A, b)
        dv = np.zeros_like(b)
        dv[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
        return dv

    # ------------------------------------------------------------ diagnostics
    def potential_energy(self, x: Optional[np.ndarray] = None,
                         anchors: Optional[np.ndarray] = None) -> float:
        """Gravity + springs (+ the static line penalty) (J)."""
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
        """Quasi-static force of each line on its anchor (N), (K, 3): the sum of
        all other forces on the tied particle (springs, gravity, aerodynamics),
        counted only if it pulls away from the anchor while the line is taut
        (within 0.1 % of its length).  Exact at rest."""
        if not self.line_particle.size:
            return np.zeros((0, 3))
        lp = self.line_particle
        F = self.spring_forces()[lp] + self._gravity[lp] + self.aerodynamic_forces()[lp]
        dl = self.anchor_pos - self.x[lp]
        Ll = np.linalg.norm(dl, axis=1)
        u = dl / np.maximum(Ll, 1e-12)[:, None]
        taut = Ll >= self.line_length * (1 - 1e-3) - 1e-9
        pulls = np.einsum("ij,ij->i", F, u) < 0.0
        return np.where((taut & pulls)[:, None], F, 0.0)

    def relax(self, tol: float = 1e-13, maxiter: int = 20000) -> float:
        """Move the free particles to the static equilibrium (minimum of the
        potential energy for the current anchors), zero the velocities and
        return the final energy.  Uses L-BFGS on the exact gradient; the lines
        are stiff one-sided penalty springs (``params.line_stiffness``)."""
        free = ~self.pinned
        x_fixed = self.x.copy()
        kl = self.params.line_stiffness

        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            x = x_fixed.copy()
            x[free] = z.reshape(-1, 3)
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
                          -(kl * st / np.maximum(Ll, 1e-12))[:, None] * dl)
            return self.potential_energy(x), grad[free].ravel()

        res = minimize(fun, self.x[free].ravel(), jac=True, method="L-BFGS-B",
                       options={"ftol": tol, "gtol": 1e-11, "maxiter": maxiter, "maxcor": 30})
        self.x[free] = res.x.reshape(-1, 3)
        self.v[:] = 0.0
        return float(res.fun)
