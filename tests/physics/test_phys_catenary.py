"""The analytic catenary payload model (pybuzz.physics.catenary)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.physics import catenary as cat
from pybuzz.physics.catenary import CatenaryError, CatenaryPayload, G


@pytest.mark.parametrize("L,x0", [(0.3, 0.1), (0.3, 0.2), (0.3, 0.29), (1.0, 0.999), (2.0, 0.01)])
def test_solve_a_satisfies_arc_length(L: float, x0: float) -> None:
    a = cat.solve_a(L, x0)
    assert a > 0
    assert a * math.sinh(x0 / a) == pytest.approx(L, rel=1e-12)


def test_vertical_cable_and_tensions() -> None:
    assert cat.solve_a(0.3, 0.0) == 0.0
    assert cat.sag(0.3, 0.0) == pytest.approx(0.3)
    m, n, L, x0 = 0.012, 3, 0.3, 0.2
    a = cat.solve_a(L, x0)
    Tz = cat.vertical_tension(m, n)
    Tx = cat.horizontal_tension(m, n, L, x0)
    assert Tz == pytest.approx(m * G / 3)
    assert Tx == pytest.approx(m * G * a / (n * L))
    # T_z / T_x is the slope of the catenary at the robot
    assert Tz / Tx == pytest.approx(math.sinh(x0 / a), rel=1e-12)
    assert cat.line_tension(m, n, L, x0) == pytest.approx(math.hypot(Tx, Tz))
    # sag = z(x0) - z(0) of z = a cosh(x / a)
    assert cat.sag(L, x0) == pytest.approx(a * math.cosh(x0 / a) - a, rel=1e-12)
    s, z = cat.curve(L, x0, 11)
    assert z[-1] == pytest.approx(0.0, abs=1e-15)
    assert -z[0] == pytest.approx(cat.sag(L, x0))
    # arc length of the sampled curve approaches L
    arc = np.sum(np.hypot(np.diff(s), np.diff(z)))
    assert arc == pytest.approx(L, rel=2e-3)


@pytest.mark.parametrize("x0", [0.05, 0.15, 0.25, 0.299])
def test_kp_matches_central_difference(x0: float) -> None:
    m, n, L = 0.012, 3, 0.3
    h = 1e-6 * L
    fd = (cat.horizontal_tension(m, n, L, x0 + h) - cat.horizontal_tension(m, n, L, x0 - h)) / (2 * h)
    kp = cat.payload_stiffness(m, n, L, x0)
    assert kp > 0
    assert kp == pytest.approx(fd, rel=1e-6)


def test_kp_small_sag_series_branch() -> None:
    # u = x0 / a tiny -> series branch; still matches the finite difference
    m, n, L = 0.01, 3, 1.0
    x0 = 0.99999999
    kp = cat.payload_stiffness(m, n, L, x0)
    h = 1e-10
    fd = (cat.horizontal_tension(m, n, L, x0 + h) - cat.horizontal_tension(m, n, L, x0 - h)) / (2 * h)
    assert kp == pytest.approx(fd, rel=1e-3)


def test_taut_and_invalid_cables_raise() -> None:
    with pytest.raises(CatenaryError, match=r"cable is taut or over-stretched: length L=0\.3 must exceed "
                                            r"the horizontal distance x0=0\.3"):
        cat.solve_a(0.3, 0.3)
    with pytest.raises(CatenaryError, match="taut"):
        cat.horizontal_tension(0.01, 3, 0.3, 0.31)
    with pytest.raises(CatenaryError, match="x0 must be >= 0"):
        cat.solve_a(0.3, -0.1)
    with pytest.raises(CatenaryError, match="L must be > 0"):
        cat.solve_a(0.0, 0.0)
    with pytest.raises(CatenaryError, match="undefined for x0 = 0"):
        cat.payload_stiffness(0.01, 3, 0.3, 0.0)
    with pytest.raises(ValueError, match="at least one robot"):
        cat.vertical_tension(0.01, 0)


def test_tension_grows_without_bound_near_taut() -> None:
    L = 0.3
    tx = [cat.horizontal_tension(0.012, 3, L, L * f) for f in (0.9, 0.99, 0.999, 0.9999)]
    assert all(b > 3 * a for a, b in zip(tx[1:], tx[2:]))
    assert cat.payload_stiffness(0.012, 3, L, 0.9999 * L) > 1e3 * cat.payload_stiffness(0.012, 3, L, 0.5 * L)


def test_polygon_angles_and_linearisation() -> None:
    th = cat.polygon_angles(3)
    assert np.degrees(th) == pytest.approx([30.0, -30.0])
    assert np.sum(np.cos(th) ** 2) == pytest.approx(1.5)
    assert np.sum(np.sin(th) ** 2) == pytest.approx(0.5)
    assert np.degrees(cat.polygon_angles(4)) == pytest.approx([45.0, 0.0, -45.0])
    pl = CatenaryPayload(0.012, 3, 0.3)
    kx, ky, bx, by = pl.linearised_stiffness(0.2, k=0.1, B=0.2)
    assert kx == pytest.approx(pl.k_p(0.2) + 0.15)
    assert (ky, bx, by) == pytest.approx((0.05, 0.3, 0.1))


def test_equilibrium_radius_balances_forces() -> None:
    pl = CatenaryPayload(0.012, 3, 0.3)
    k, l0 = 0.1, 0.45
    r = pl.equilibrium_radius(k, l0)
    assert 0 < r < 0.3
    # springs compressed (d < l0) push outward exactly as hard as the payload pulls in
    d = pl.neighbour_distances(r)
    assert d == pytest.approx([r * math.sqrt(3)] * 2)
    assert np.all(d < l0)
    assert math.sqrt(3) * k * (l0 - d[0]) == pytest.approx(pl.at_radius(r).T_x, rel=1e-9)
    assert pl.radius_for_spacing(r * math.sqrt(3)) == pytest.approx(r)
    with pytest.raises(CatenaryError, match="no equilibrium radius"):
        # in [0.2, 0.29] springs of rest length 0.01 pull inward too: nothing balances
        pl.equilibrium_radius(k, 0.01, bounds=(0.2, 0.29))
