"""Rotor downwash (pybuzz.physics.downwash) and the cloth's local air."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.physics.cloth import AIR_DENSITY, Cloth
from pybuzz.physics.downwash import CRAZYFLIE_ARM, CRAZYFLIE_ROTOR_RADIUS, Downwash
from pybuzz.physics.uav import CrazyflieBody


def hovering(x: float = 0.0) -> CrazyflieBody:
    b = CrazyflieBody(position=(x, 0.0, 1.0))
    b.start_hovering()
    b.step(0.01)
    return b


def test_momentum_theory_and_jet() -> None:
    b = hovering()
    dw = Downwash([b], intensity=0.0)
    T = b.thrust
    assert T == pytest.approx(0.027 * 9.81, rel=0.02)
    v_h = math.sqrt(T / 4 / (2 * AIR_DENSITY * math.pi * CRAZYFLIE_ROTOR_RADIUS ** 2))
    assert dw.slipstream_velocity(T) == pytest.approx(2 * v_h)
    rotor = dw.rotor_positions(b)[0]
    assert np.linalg.norm(rotor[:2] - b.position[:2]) == pytest.approx(CRAZYFLIE_ARM)
    # straight down under a rotor: U0 just below the disc, decaying with depth
    below = [rotor - (0, 0, z) for z in (0.001, 0.1, 0.3)]
    u = -dw.velocity_at(below)[:, 2]
    assert u[0] == pytest.approx(2 * v_h, rel=0.02)
    assert u[0] > u[1] > u[2] > 0
    # the Gaussian jet keeps its momentum flux: u_c = sqrt(2) U0 r0 / b at
    # 10 cm, plus the tails of the two adjacent and the opposite rotors' jets
    r0 = CRAZYFLIE_ROTOR_RADIUS / math.sqrt(2)
    b_z = math.sqrt(2) * r0 + 0.1 * 0.1
    u_c = math.sqrt(2) * 2 * v_h * r0 / b_z
    assert math.pi * b_z ** 2 * u_c ** 2 / 2 == pytest.approx(math.pi * r0 ** 2 * (2 * v_h) ** 2)
    adj, opp = math.sqrt(2) * CRAZYFLIE_ARM, 2 * CRAZYFLIE_ARM
    tails = 2 * math.exp(-(adj / b_z) ** 2) + math.exp(-(opp / b_z) ** 2)
    assert u[1] == pytest.approx(u_c * (1 + tails), rel=1e-9)
    # nothing above the rotors, nothing far to the side, only downward
    v = dw.velocity_at([b.position + (0, 0, 0.05), b.position + (0.5, 0, -0.05)])
    assert np.all(v[0] == 0.0) and abs(v[1, 2]) < 1e-100
    assert np.all(dw.velocity_at(np.array(below))[:, :2] == 0.0)
    assert np.all(Downwash([b], scale=0.0).velocity_at(below) == 0.0)


def test_wake_turbulence_is_seeded() -> None:
    b = hovering()
    a, c = Downwash([b], seed=3), Downwash([b], seed=3)
    for _ in range(50):
        a.advance(0.01)
        c.advance(0.01)
    assert np.array_equal(a.fluctuation, c.fluctuation)
    samples = []
    d = Downwash([b], intensity=0.2, correlation_time=0.1, seed=1)
    for _ in range(20000):
        d.advance(0.01)
        samples.append(d.fluctuation[0])
    assert float(np.std(samples)) == pytest.approx(0.2, rel=0.1)


def test_cloth_feels_the_local_air() -> None:
    c = Cloth.triangle(5, 0.3, 0.01)
    f0 = c.aerodynamic_forces()
    assert np.allclose(f0, 0.0)
    c.local_air = lambda p: np.tile([0.0, 0.0, -2.0], (len(p), 1))
    f = c.aerodynamic_forces()
    # a flat sheet in a uniform 2 m/s downdraft: 1/2 rho C_d A v^2 downward
    expected = 0.5 * AIR_DENSITY * c.params.drag_coefficient * c.area * 4.0
    assert f[:, 2].sum() == pytest.approx(-expected, rel=1e-6)
    assert np.allclose(f[:, :2].sum(axis=0), 0.0, atol=1e-12)
