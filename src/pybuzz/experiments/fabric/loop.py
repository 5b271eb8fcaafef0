"""The formation loop *as flown*, and a tuning that is critically damped for it.

Why the study's closed forms are not the loop that is flown
-----------------------------------------------------------
:func:`.tuning.tune_critical` makes a spring ``k`` and damper ``B`` acting as
a *force* on the Crazyflie's 27 g critically damped.  The Buzz scripts do not
command a force: the formation output ``F`` becomes a **velocity setpoint**
``v_sp = F`` (``k`` and ``B`` already multiplied by ``gain``, in (m/s)/N),
tracked by the on-board velocity loop (PI ``k_vel``, ``ki_vel``, a
first-order attitude lag ``attitude_tau``, the body's mass and drag,
:class:`pybuzz.physics.uav.CrazyflieBody`).  The setpoint is computed at the
control rate (10 Hz) and held between control steps, and the damper sees
the distance rate through the study's exponentially weighted estimator
(time constant ``tau``), which at the loop's frequencies is mostly a
*lagged* derivative.  That loop is an integrator (velocity -> position)
behind ~0.2 s of lags; its damping has nothing to do with the 27 g mass.

The model
---------
Linearised about the formation, with every edge carrying the same law
``F_rep = -K e - D r`` (``K = gain k`` in 1/s, ``D = gain B``
dimensionless, ``e = d - l0``, ``r`` the estimated ``d'``), the robots'
setpoints are ``v = -L (K e + D r)`` with ``L = R^T R`` (``R`` the rigidity
matrix of the formation).  Every deformation mode of ``L`` (eigenvalue
``lam``: 2 for a pair, 3/2, 3/2 and 3 for the equilateral triangle) is an
independent single-input loop with the same vehicle dynamics, so the whole
formation is stable and critically damped iff every mode is.
:class:`FlownLoop` builds, for one mode, the exact linear map of one
control period: the estimator update and the command at the control step,
then ``control_dt / physics_dt`` steps of the discretised on-board loop
(the same update order as :meth:`CrazyflieBody.step`).  Its eigenvalues are
the closed-loop poles; iterating it gives the step response.

The tuning
----------
:func:`tune_flown` searches ``(K, D)`` for the **fastest response without
overshoot** (overshoot <= ``max_overshoot`` in every mode, smallest 2 %
settling time of the slowest mode) under a stability margin (the loop stays
stable up to ``min_gain_margin`` times the gain): that is what critical
damping means for a loop of order > 2.  Lennard-Jones has no damper: its
``eps`` is the best ``K`` with ``D = 0`` (to first order about ``d = sigma``
its force is the spring ``-eps (d - sigma)``), and ``sigma = l0`` is the
wanted spacing.  The study's closed forms stay the documented starting
point (:func:`.tuning.tune_for_payload`, ``FlightConfig(tuning="study")``).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Dict, Sequence, Tuple

import numpy as np

from ...physics.uav import CrazyflieParams

__all__ = ["FlownLoop", "FlownTuning", "formation_modes", "tune_flown", "step_metrics", "fly_pair"]


def formation_modes(n: int = 3) -> Tuple[float, ...]:
    """Non-zero eigenvalues of ``R^T R`` for ``n`` robots on a regular polygon,
    every pair neighbours (sorted; 2 robots: ``(2,)``; 3: ``(1.5, 1.5, 3)``)."""
    if n < 2:
        raise ValueError("a formation has at least 2 robots")
    az = 2.0 * math.pi * np.arange(n) / n
    p = np.stack([np.cos(az), np.sin(az)], axis=1)
    rows = []
    for i in range(n):
        for j in range(i + 1, n):
            u = (p[j] - p[i]) / np.linalg.norm(p[j] - p[i])
            r = np.zeros(2 * n)
            r[2 * i:2 * i + 2] = -u
            r[2 * j:2 * j + 2] = u
            rows.append(r)
    R = np.array(rows)
    ev = np.linalg.eigvalsh(R.T @ R)
    return tuple(float(round(v, 9)) for v in sorted(ev) if v > 1e-9)


def step_metrics(t: np.ndarray, q: np.ndarray, band: float = 0.02) -> Tuple[float, float]:
    """``(overshoot, settling_time)`` of a response ``q`` going from ``q[0]`` to 0:
    overshoot as a fraction of ``|q[0]|`` (how far it crosses past 0), settling
    time the last time ``|q|`` is outside ``band * |q[0]|`` (inf if at the end)."""
    q0 = float(abs(q[0]))
    if q0 == 0.0:
        return 0.0, 0.0
    s = np.asarray(q, dtype=float) * math.copysign(1.0, float(q[0])) / q0
    overshoot = max(0.0, -float(s.min()))
    out = np.nonzero(np.abs(s) > band)[0]
    if out.size == 0:
        return overshoot, 0.0
    last = int(out[-1])
    if last >= s.size - 1:
        return overshoot, math.inf
    return overshoot, float(t[last + 1] - t[0])


_BASIS: Dict["FlownLoop", Tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


@dataclass(frozen=True)
class FlownLoop:
    """One deformation mode of the formation loop as flown (see the module docstring)."""

    #: vehicle: mass (kg) with the marker, velocity PI gains, attitude lag (s), drag (N s/m)
    mass: float = 0.027 + 0.0001
    k_vel: float = 7.0
    ki_vel: float = 2.0
    attitude_tau: float = 0.03
    drag: float = 0.005
    #: physics step and control period (s), estimator time constant (s)
    physics_dt: float = 0.01
    control_dt: float = 0.1
    tau: float = 1.0

    @classmethod
    def from_params(cls, params: CrazyflieParams, physics_dt: float, control_dt: float,
                    tau: float, extra_mass: float = 0.0) -> "FlownLoop":
        """The loop of a :class:`CrazyflieParams` vehicle (plus ``extra_mass``)."""
        return cls(params.mass + extra_mass, params.k_vel_xy, params.ki_vel_xy,
                   params.attitude_tau, params.drag, physics_dt, control_dt, tau)

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    def _period(self, z: np.ndarray, K: float, D: float, lam: float) -> np.ndarray:
        """One control period from state ``z = [q, v, I, T, d~]`` (linear in z)."""
        q, v, i, th, dt_ = (float(c) for c in z)
        w = math.exp(-self.control_dt / self.tau)
        dt_ = w * dt_ + (1.0 - w) * q
        r = (1.0 - w) * (q - dt_) / (w * self.control_dt)
        u = -lam * (K * q + D * r)
        h, M = self.physics_dt, self.mass
        alpha = 1.0 - math.exp(-h / self.attitude_tau) if self.attitude_tau > 0 else 1.0
        for _ in range(self.substeps):
            e = u - v
            cmd = M * (self.k_vel * e + self.ki_vel * i)
            i = i + e * h
            th = th + alpha * (cmd - th)
            v = v + (th - self.drag * v) / M * h
            q = q + v * h
        return np.array([q, v, i, th, dt_])

    def _basis(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_free, A_K, A_D)``: the period map is linear in the command, so
        ``matrix(K, D, lam) = A_free + lam K A_K + lam D A_D`` exactly."""
        cached = _BASIS.get(self)
        if cached is None:
            def full(K: float, D: float) -> np.ndarray:
                return np.stack([self._period(e, K, D, 1.0) for e in np.eye(5)], axis=1)
            a0 = full(0.0, 0.0)
            cached = (a0, full(1.0, 0.0) - a0, full(0.0, 1.0) - a0)
            _BASIS[self] = cached
        return cached

    def matrix(self, K: float, D: float, lam: float) -> np.ndarray:
        """The (5, 5) map of one control period of mode ``lam``."""
        a0, ak, ad = self._basis()
        return a0 + (lam * K) * ak + (lam * D) * ad

    def poles(self, K: float, D: float, lam: float) -> np.ndarray:
        """Closed-loop poles (z-plane, per control period), largest modulus first."""
        ev = np.linalg.eigvals(self.matrix(K, D, lam))
        return ev[np.argsort(-np.abs(ev))]

    def spectral_radius(self, K: float, D: float, lam: float) -> float:
        return float(np.max(np.abs(self.poles(K, D, lam))))

    def step_response(self, K: float, D: float, lam: float, duration: float = 15.0
                      ) -> Tuple[np.ndarray, np.ndarray]:
        """``(t, q)`` at the control steps after a unit step of the mode's
        coordinate (held at rest there before: ``d~ = q``)."""
        A = self.matrix(K, D, lam)
        n = int(round(duration / self.control_dt)) + 1
        z = np.array([1.0, 0.0, 0.0, 0.0, 1.0])
        out = np.empty(n)
        for k in range(n):
            out[k] = z[0]
            z = A @ z
        return np.arange(n) * self.control_dt, out

    def stability_limit(self, K: float, D: float, lam: float, upto: float = 100.0) -> float:
        """Smallest factor ``f`` (on the gain: ``f K``, ``f D``) at which mode ``lam``
        becomes unstable (spectral radius 1); ``inf`` if stable up to ``upto``."""
        if self.spectral_radius(K, D, lam) >= 1.0:
            return 0.0
        lo, hi = 1.0, 1.0
        while self.spectral_radius(hi * K, hi * D, lam) < 1.0:
            lo, hi = hi, hi * 1.5
            if hi > upto:
                return math.inf
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if self.spectral_radius(mid * K, mid * D, lam) < 1.0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


@dataclass(frozen=True)
class FlownTuning:
    """Result of :func:`tune_flown` (script units: K in 1/s, D dimensionless)."""

    K: float
    D: float
    #: the modes checked, and per mode the overshoot (fraction) and 2 % settling time (s)
    modes: Tuple[float, ...]
    overshoot: Tuple[float, ...]
    settling: Tuple[float, ...]
    #: factor on the gain at which the first mode goes unstable
    gain_margin: float
    #: dominant pole (z-plane) of the slowest mode
    dominant_pole: complex

    def scaled(self, gain: float) -> Tuple[float, float]:
        """``(k, B)`` in SI (N/m, N s/m) for a formation ``gain`` in (m/s)/N."""
        return self.K / gain, self.D / gain


def _evaluate(loop: FlownLoop, K: float, D: float, modes: Sequence[float], duration: float
              ) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
    os_, ts = [], []
    for lam in modes:
        t, q = loop.step_response(K, D, lam, duration)
        o, s = step_metrics(t, q)
        os_.append(o)
        ts.append(s)
    return tuple(os_), tuple(ts)


@functools.lru_cache(maxsize=32)
def tune_flown(loop: FlownLoop = FlownLoop(), modes: Tuple[float, ...] = (1.5, 2.0, 3.0),
               damper: bool = True, max_overshoot: float = 0.01,
               min_gain_margin: float = 3.5, duration: float = 15.0) -> FlownTuning:
    """The fastest no-overshoot ``(K, D)`` of the loop as flown (see the module
    docstring); ``damper=False`` fixes ``D = 0`` (Lennard-Jones).  ``modes``:
    the mode eigenvalues to hold (default: the triangle's and the pair's)."""
    Ks = np.geomspace(0.1, 10.0, 41)
    Ds = np.linspace(0.0, 2.0, 21) if damper else np.array([0.0])
    best: Tuple[float, float, float] = (math.inf, math.nan, math.nan)

    def admissible(K: float, D: float) -> Tuple[bool, float]:
        f = min_gain_margin
        if any(loop.spectral_radius(f * K, f * D, lam) >= 1.0 for lam in modes):
            return False, math.inf
        o, s = _evaluate(loop, K, D, modes, duration)
        if max(o) > max_overshoot:
            return False, math.inf
        return True, max(s)

    for D in Ds:
        for K in Ks:
            ok, ts = admissible(float(K), float(D))
            if ok and ts < best[0]:
                best = (ts, float(K), float(D))
    if not math.isfinite(best[0]):
        raise ValueError("no admissible (K, D) for this loop")
    # refine around the grid optimum
    _, K0, D0 = best
    for K in np.geomspace(K0 / 1.15, K0 * 1.15, 9):
        for D in (np.linspace(max(D0 - 0.1, 0.0), D0 + 0.1, 9) if damper else [0.0]):
            ok, ts = admissible(float(K), float(D))
            if ok and ts < best[0]:
                best = (ts, float(K), float(D))
    _, K, D = best
    o, s = _evaluate(loop, K, D, modes, duration)
    margin = min(loop.stability_limit(K, D, lam) for lam in modes)
    slow = modes[int(np.argmax(s))]
    return FlownTuning(K, D, tuple(modes), o, s, margin, complex(loop.poles(K, D, slow)[0]))


def fly_pair(K: float, D: float, offset: float = 0.05, spacing: float = 0.2 * math.sqrt(3.0),
             duration: float = 10.0, physics_dt: float = 0.01, control_rate: float = 10.0,
             tau: float = 1.0, script: str = "spring_damper.bzz", height: float = 0.8,
             k_alt: float = 2.0) -> Tuple[np.ndarray, np.ndarray]:
    """Step response of a pair flown as in the experiment: two
    :class:`CrazyflieBody` hovering ``spacing + offset`` apart, each running the
    Buzz ``script`` (``k = K``, ``B = D``, ``eps = K``, ``l0 = sigma = spacing``,
    no goal term) through a :class:`pybuzz.CommHub` at ``control_rate``, its
    ``velocity(vx, vy)`` flown as the body's velocity setpoint.  Returns
    ``(t, d - spacing)`` at the control steps (horizontal distance, m)."""
    from ... import paths
    from ...hub import CommHub
    from ...physics.uav import CrazyflieBody

    bodies = [CrazyflieBody(position=(0.0, 0.0, height)),
              CrazyflieBody(position=(spacing + offset, 0.0, height))]
    for b in bodies:
        b.params.mass += 0.0001
        b.start_hovering()
    hub = CommHub(2.0, hooks=("velocity",), pose=True)
    try:
        vms = hub.spawn(range(2), str(paths.scripts_dir() / script), init=False)
        params = {"k": K, "B": D, "eps": K, "l0": spacing, "sigma": spacing, "tau": tau,
                  "dt": 1.0 / control_rate, "w_goal": 0.0, "w_form": 1.0, "speed": 0.0,
                  "goal_x": 0.0, "goal_y": 0.0, "max_speed": 1.0}
        for vm in vms:
            for k, v in params.items():
                vm.globals[k] = v
            vm.call("init")
        every = int(round(1.0 / (control_rate * physics_dt)))
        n = int(round(duration * control_rate)) + 1
        t = np.arange(n) / control_rate
        e = np.empty(n)
        for step in range(n):
            pos = np.array([b.position for b in bodies])
            e[step] = float(np.linalg.norm(pos[1, :2] - pos[0, :2])) - spacing
            hub.step(pos, np.array([b.yaw for b in bodies]))
            cmd = hub.last_call("velocity", 2)
            for i, b in enumerate(bodies):
                vx, vy = cmd[i]
                if not (math.isfinite(vx) and math.isfinite(vy)):
                    vx = vy = 0.0
                cy, sy = math.cos(b.yaw), math.sin(b.yaw)
                b.set_velocity_setpoint((cy * vx - sy * vy, sy * vx + cy * vy,
                                         k_alt * (height - b.position[2])))
            for _ in range(every):
                for b in bodies:
                    b.step(physics_dt)
        return t, e
    finally:
        hub.close()
