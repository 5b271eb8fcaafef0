"""The mass-spring cloth (pybuzz.physics.cloth) against the catenary model,
statics, energy and line behaviour."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.physics import catenary as cat
from pybuzz.physics.catenary import G
from pybuzz.physics.cloth import Cloth, ClothParams
from pybuzz.physics.scene import FabricScene
from pybuzz.physics.wind import OUTurbulence, SteadyWind


def hanging_triangle(n: int, frac: float, side: float = 0.5, mass: float = 0.012,
                     line: float = 0.02) -> tuple[Cloth, float]:
    """An equilateral fabric tied by its corners to three fixed anchors at
    ``frac`` of the flat corner-to-centre distance from the centre."""
    c = Cloth.triangle(n, side, mass)
    Lc = side / math.sqrt(3)
    R = frac * Lc
    for p in c.corners.values():
        d = c.x[p, :2] / np.linalg.norm(c.x[p, :2])
        c.attach(p, line, anchor=(d[0] * R, d[1] * R, 0.0))
    c.x[:, :2] *= frac
    c.x[:, 2] = -line - 0.01 * np.random.default_rng(0).random(len(c.x))
    return c, Lc


def test_strip_hanging_between_two_points_is_a_catenary() -> None:
    """A narrow, stiff strip (a discretised cable, 20 segments) pinned at both
    ends: its sag and horizontal tension match the catenary within 1 %."""
    length, span, m = 0.6, 0.4, 0.01
    c = Cloth.rectangle(21, 2, length, 0.02, m, params=ClothParams(stiffness=1000.0, bending=0.0))
    ends = [i for i in range(len(c.x)) if abs(abs(c.x[i, 0]) - length / 2) < 1e-9]
    c.x[:, 0] *= span / length
    c.x[:, 2] = -0.05 * (1 - (2 * c.x[:, 0] / span) ** 2)
    c.pin(ends)
    for _ in range(100):  # damped motion first: brings L-BFGS close to the minimum
        c.step(0.01)
    c.relax()
    depth = -c.x[:, 2].min()
    assert depth == pytest.approx(cat.sag(length / 2, span / 2), rel=0.01)
    F = c.spring_forces()
    tx = np.abs(F[ends, 0]).sum() / 2
    assert tx == pytest.approx(cat.horizontal_tension(m, 2, length / 2, span / 2), rel=0.01)
    # the two ends carry the weight of everything that is not pinned
    w_free = (m - c.mass[ends].sum()) * G
    assert -F[ends, 2].sum() == pytest.approx(w_free, rel=1e-3)


@pytest.mark.slow
def test_fabric_under_three_corners_vs_catenary() -> None:
    """Three corners of a triangular fabric (10 nodes per side) held at 70 % of
    the flat corner-to-centre distance L.  The paper's model treats each
    corner-to-centre median as half a catenary of length L ending at the
    connecting point under the centre of mass.

    Compared quantities and stated tolerances:

    * vertical line force per corner = (m/3 + knot) g within 0.5 % (statics +
      symmetry, exact up to the solver's convergence);
    * depth of the centre node below the corners = catenary sag
      ``sqrt(L^2 + a^2) - a`` within 5 % (measured: -2 %);
    * horizontal line force = catenary ``T_x = m g a / (3 L)`` within 20 %
      (measured: +12 %: a sheet puts more of its weight far from the corners
      than a uniform cable, which steepens the pull less than it deepens it).
    """
    c, Lc = hanging_triangle(10, 0.7)
    for _ in range(150):  # damped motion first: brings L-BFGS close to the minimum
        c.step(0.01)
    c.relax()
    f = c.line_forces()
    corners = list(c.corners.values())
    ctr = int(np.argmin(np.linalg.norm(c.x[:, :2], axis=1)))
    x0 = float(np.linalg.norm(c.x[corners, :2], axis=1).mean())
    depth = float(c.x[corners, 2].mean() - c.x[ctr, 2])
    m = c.total_mass
    tz = -f[:, 2]
    assert tz == pytest.approx([(m / 3 + c.params.knot_mass) * G] * 3, rel=5e-3)
    assert depth == pytest.approx(cat.sag(Lc, x0), rel=0.05)
    tx = np.linalg.norm(f[:, :2], axis=1)
    assert tx == pytest.approx([cat.horizontal_tension(m, 3, Lc, x0)] * 3, rel=0.20)
    # the horizontal pulls point at the centre and cancel
    assert np.linalg.norm(f[:, :2].sum(axis=0)) < 1e-3 * tx.mean()
    for i, p in enumerate(corners):
        inward = -c.x[p, :2] / np.linalg.norm(c.x[p, :2])
        # the force on the anchor points inward (toward the centre of mass)
        assert np.dot(f[i, :2], inward) == pytest.approx(tx[i], rel=1e-4)


def test_dynamic_settling_reaches_the_static_equilibrium() -> None:
    c, _ = hanging_triangle(7, 0.7)
    for _ in range(400):  # 4 s of damped motion from a perturbed start
        f = c.step(0.01)
    assert c.kinetic_energy() < 1e-7
    x_dyn = c.x.copy()
    c.relax()
    assert np.abs(c.x - x_dyn).max() < 1e-3
    # the force returned by step() equals the static line force
    assert f == pytest.approx(c.line_forces(), abs=2e-4)
    # at rest the lines carry the whole weight
    assert -f[:, 2].sum() == pytest.approx(c.mass.sum() * G, rel=2e-3)


def test_energy_never_increases_without_wind() -> None:
    """Backward Euler is dissipative: with no damping and no drag the total
    energy of a swinging, tied sheet must not grow."""
    prm = ClothParams(damping_ratio=0.0, drag_coefficient=0.0, friction_coefficient=0.0,
                      line_damping_ratio=0.0)
    c = Cloth.triangle(6, 0.4, 0.01, params=prm)
    p = c.corners["c"]
    c.attach(p, 0.05)
    e = []
    for _ in range(150):
        c.step(0.01)
        e.append(c.potential_energy() + c.kinetic_energy())
    e = np.array(e)
    assert np.all(np.diff(e) <= 1e-9)
    assert e[-1] < e[0]  # it did swing and lose some energy
    assert c.x[:, 2].min() > -0.5  # hangs from the line, does not fall away


def test_lines_pull_but_never_push() -> None:
    c = Cloth.triangle(5, 0.3, 0.006)
    p = c.corners["a"]
    line = c.attach(p, 0.05)
    c.pin([c.corners["b"], c.corners["c"]])
    c.relax()
    taut = c.line_forces()[line]
    assert taut[2] < 0  # pulls its anchor down
    # anchor lowered by 2 cm: the line goes slack and exerts nothing
    c.set_anchors(c.anchor_pos - np.array([0.0, 0.0, 0.02]))
    f = c.step(0.01)
    assert f[line] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert c.line_forces()[line] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    with pytest.raises(ValueError, match="already has a line"):
        c.attach(p, 0.05)
    with pytest.raises(ValueError, match="expected 1 anchors, got 2"):
        c.set_anchors(np.zeros((2, 3)))


@pytest.mark.slow
def test_wind_drag_pushes_the_sheet_downwind() -> None:
    c, _ = hanging_triangle(6, 0.7)
    c.relax()
    still = c.line_forces().sum(axis=0)
    c.wind = SteadyWind((1.5, 0.0, 0.0))
    for _ in range(300):
        f = c.step(0.01)
    total = f.sum(axis=0)
    assert abs(still[0]) < 1e-5
    assert total[0] > 1e-3  # the anchors are dragged downwind (+x)


def test_ou_turbulence_statistics_and_seed() -> None:
    a = OUTurbulence(sigma=(0.2, 0.1, 0.05), correlation_time=0.2, seed=7)
    b = OUTurbulence(sigma=(0.2, 0.1, 0.05), correlation_time=0.2, seed=7)
    va = np.array([a.advance(0.01) for _ in range(20000)])
    vb = np.array([b.advance(0.01) for _ in range(20000)])
    assert np.array_equal(va, vb)
    # 20000 samples at dt = T/20: ~200 s / (2 T) = 500 independent blocks
    assert va.std(axis=0) == pytest.approx([0.2, 0.1, 0.05], rel=0.15)
    assert np.all(np.abs(va.mean(axis=0)) < 4 * np.array([0.2, 0.1, 0.05]) / math.sqrt(500))
    lag = round(0.2 / 0.01)
    r = np.corrcoef(va[:-lag, 0], va[lag:, 0])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.1)


@pytest.mark.slow
def test_three_uav_flight_is_fast_and_holds_the_fabric() -> None:
    """20 s of a 3-UAV fabric flight at 100 Hz (cloth 28 nodes, OU wind)."""
    R = 0.2
    pos = [(R * math.cos(a), R * math.sin(a), 0.8)
           for a in (math.pi / 2, math.pi / 2 + 2 * math.pi / 3, math.pi / 2 + 4 * math.pi / 3)]
    sc = FabricScene.triangle(pos, wind=OUTurbulence(seed=1))
    start = np.array([b.position for b in sc.bodies])
    w_share = (sc.cloth.total_mass / 3 + sc.cloth.params.knot_mass) * G
    assert -sc.line_forces[:, 2] == pytest.approx([w_share] * 3, rel=5e-3)
    z = []
    for k in range(2000):
        if k == 100:
            for b in sc.bodies:
                b.set_position_setpoint(b.position + np.array([2.0, 0.0, 0.0]))
        sc.step(0.01)
        z.append([b.position[2] for b in sc.bodies])
    final = np.array([b.position for b in sc.bodies])
    assert final[:, 0] - start[:, 0] == pytest.approx([2.0] * 3, abs=0.02)
    assert np.abs(np.array(z) - 0.8).max() < 0.02  # altitude held within 2 cm
    assert np.all(np.isfinite(sc.cloth.x))
    assert sc.cloth.x[:, 2].min() < 0.8 - 0.05  # the fabric hangs below


def test_gust_train_is_seeded_and_bounded() -> None:
    from pybuzz.physics.wind import CombinedWind, GustTrain

    a = GustTrain(rate=1.0, peak=0.4, duration=0.5, seed=3)
    b = GustTrain(rate=1.0, peak=0.4, duration=0.5, seed=3)
    va = np.array([a.advance(0.01) for _ in range(3000)])
    vb = np.array([b.advance(0.01) for _ in range(3000)])
    assert np.array_equal(va, vb)
    speed = np.linalg.norm(va, axis=1)
    assert speed.max() > 0.2  # some gusts happened (about 30 in 30 s)
    assert np.all(va[:, 2] == 0.0)
    # gusts may overlap, but three at full peak at once is already generous
    assert speed.max() <= 3 * 0.4
    assert np.mean(speed == 0.0) > 0.3  # calm between gusts
    c = CombinedWind(SteadyWind((1.0, 0.0, 0.0)), GustTrain(rate=0.0))
    assert c.advance(0.1).tolist() == [1.0, 0.0, 0.0]


def test_scene_checks_its_inputs() -> None:
    from pybuzz.physics.uav import CrazyflieBody

    c = Cloth.triangle(4, 0.3, 0.005)
    c.attach(c.corners["a"], 0.05)
    with pytest.raises(ValueError, match="2 bodies but 1 lines"):
        FabricScene([CrazyflieBody(), CrazyflieBody()], c)


def test_fabric_payload_stiffness_vs_catenary_kp() -> None:
    """k_p = dT_x/dx0 of the simulated fabric (finite difference between
    corners at 68 % and 72 % of L, 7 nodes per side) vs the catenary's closed
    form: the sheet is stiffer (measured +37 %; stated band 1.0-1.6x), and
    the spring-damper tuned on the catenary k_p stays within 0.85-1.0 of
    critical damping along x on the fabric."""
    from pybuzz.experiments.fabric.tuning import damping_ratios, tune_critical

    res = []
    for frac in (0.68, 0.72):
        c, Lc = hanging_triangle(7, frac)
        for _ in range(150):
            c.step(0.01)
        c.relax()
        f = c.line_forces()
        corners = list(c.corners.values())
        res.append((float(np.linalg.norm(c.x[corners, :2], axis=1).mean()),
                    float(np.linalg.norm(f[:, :2], axis=1).mean())))
    (x1, t1), (x2, t2) = res
    kp_cloth = (t2 - t1) / (x2 - x1)
    kp_cat = cat.payload_stiffness(c.total_mass, 3, Lc, 0.5 * (x1 + x2))
    assert 1.0 < kp_cloth / kp_cat < 1.6
    th = cat.polygon_angles(3)
    tu = tune_critical(kp_cat, th, 0.027)
    zx, zy = damping_ratios(tu.k, tu.B, kp_cloth, th, 0.027)
    assert 0.85 <= zx < 1.0 and zy == pytest.approx(1.0)


def test_scene_keeps_body_order_and_faces_the_formation() -> None:
    R = 0.2
    pos = [(0.5 + R * math.cos(a), R * math.sin(a), 1.0) for a in (0.3, 0.3 + 2.1, 0.3 + 4.2)]
    sc = FabricScene.triangle(pos)
    for i, b in enumerate(sc.bodies):
        assert b.position.tolist() == list(pos[i])
        corner = sc.cloth.x[sc.cloth.line_particle[i]]
        # each line is taut, hangs from its own body and leans toward the centre
        assert np.linalg.norm(np.array(pos[i]) - corner) == pytest.approx(0.05, abs=1e-4)
        assert 0.03 < pos[i][2] - corner[2] < 0.05
        outward = np.array(pos[i][:2]) - np.array([0.5, 0.0])
        assert np.dot(corner[:2] - np.array(pos[i][:2]), outward) < 0
