"""Controller tuning and the distance-rate estimator
(pybuzz.experiments.fabric.tuning)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.experiments.fabric.tuning import (DistanceRateEstimator, damping_ratios, script_globals,
                                              to_script_units, tune_critical, tune_for_payload)
from pybuzz.physics.catenary import CatenaryPayload, polygon_angles


def test_three_robot_equilateral_is_exactly_critical() -> None:
    """theta = ±30°: C = 3/2, S = 1/2 -> k = k_p / 3, B = 2 sqrt(2 M k)."""
    k_p, M = 0.224, 0.027
    tu = tune_critical(k_p, polygon_angles(3), M)
    assert tu.k == pytest.approx(k_p / 3)
    assert tu.B == pytest.approx(2 * math.sqrt(2 * M * k_p / 3))
    assert (tu.zeta_x, tu.zeta_y) == pytest.approx((1.0, 1.0), abs=1e-12)
    # the x axis (payload + springs) is 3x stiffer relative to its damper than y
    assert tu.omega_x == pytest.approx(3 * tu.omega_y)


def test_tuning_from_the_catenary_model_and_damping_band() -> None:
    L = 0.5 / math.sqrt(3)
    for mass_model, M in (("uav", 0.027), ("loaded", 0.027 + 0.004)):
        tu = tune_for_payload(0.012, L, 0.7 * L, mass_model=mass_model)
        assert tu.mass == pytest.approx(M)
        assert tu.k_p == pytest.approx(CatenaryPayload(0.012, 3, L).k_p(0.7 * L))
        # damping ratios of the linearised robot within [0.95, 1.05]
        zx, zy = damping_ratios(tu.k, tu.B, tu.k_p, polygon_angles(3), M)
        assert 0.95 <= zx <= 1.05 and 0.95 <= zy <= 1.05
        # +-10 % on the payload stiffness keeps both within [0.85, 1.15]
        for f in (0.9, 1.1):
            zx, zy = damping_ratios(tu.k, tu.B, f * tu.k_p, polygon_angles(3), M)
            assert 0.85 <= zx <= 1.15 and 0.85 <= zy <= 1.15
    with pytest.raises(ValueError, match="unknown mass_model"):
        tune_for_payload(0.012, L, 0.7 * L, mass_model="heavy")


def test_formation_without_exact_solution_gets_a_compromise() -> None:
    # a robot with neighbours mostly sideways (C < S): both axes can't be critical
    th = np.radians([70.0, -70.0])
    tu = tune_critical(0.2, th, 0.027)
    assert tu.k == pytest.approx(0.2)
    assert tu.zeta_x * tu.zeta_y == pytest.approx(1.0)
    C, S = 2 * math.cos(th[0]) ** 2, 2 * math.sin(th[0]) ** 2
    assert tu.zeta_x / tu.zeta_y < math.sqrt(C / S)  # the bound that rules out (1, 1)
    assert 0.3 < tu.zeta_x < 1.0 < tu.zeta_y < 3.0
    with pytest.raises(ValueError, match="no spring"):
        tune_critical(0.2, [0.0, math.pi], 0.027)


def test_script_units() -> None:
    tu = tune_critical(0.3, polygon_angles(3), 0.027)
    g = to_script_units(tu, gain=2.0)
    assert g == pytest.approx({"k": 2 * tu.k, "B": 2 * tu.B, "eps": 2 * tu.k})
    full = script_globals(tu, 0.35, gain=2.0, tau=0.4, dt=0.05, length_unit=100.0)
    assert full == pytest.approx({"k": 2 * tu.k, "B": 2 * tu.B, "eps": 2 * tu.k, "l0": 35.0,
                                  "sigma": 35.0, "tau": 0.4, "dt": 0.05})


def test_fixed_dt_estimator_recovers_a_constant_rate() -> None:
    """Fixed period: after the transient w^n the estimate is exact:
    d'_n = v (1 - w^n)."""
    tau, dt, v = 0.5, 0.01, 0.37
    est = DistanceRateEstimator(tau, fixed_dt=dt)
    t = np.arange(600) * dt
    r = est.run(t, 1.0 + v * t)
    w = math.exp(-dt / tau)
    n = np.arange(600)
    assert r == pytest.approx(v * (1 - w ** n), rel=1e-9, abs=1e-12)
    assert r[-1] == pytest.approx(v, rel=1e-5)


def test_irregular_estimator_recovers_a_constant_rate() -> None:
    """Irregular sampling (dt in [5, 20] ms, tau = 1 s): (d - d~) / tau is within
    max(dt) / tau of the true rate once the transient has decayed."""
    rng = np.random.default_rng(3)
    tau, v = 1.0, -0.2
    t = np.cumsum(rng.uniform(0.005, 0.02, 2000))
    est = DistanceRateEstimator(tau)
    r = est.run(t, 2.0 + v * t)
    late = t > 8 * tau
    assert np.abs(r[late] - v).max() <= abs(v) * 0.02
    # a constant distance has rate 0; the first sample gives 0
    est2 = DistanceRateEstimator(0.3)
    assert est2.update(0.0, 5.0) == 0.0
    assert est2.update(0.1, 5.0) == 0.0
    with pytest.raises(ValueError, match="must not decrease"):
        est2.update(0.05, 5.0)
    with pytest.raises(ValueError, match="tau must be > 0"):
        DistanceRateEstimator(0.0)


def test_fixed_formula_beats_the_irregular_one_at_coarse_sampling() -> None:
    tau, dt, v = 0.3, 0.1, 1.0
    t = np.arange(200) * dt
    fixed = DistanceRateEstimator(tau, fixed_dt=dt).run(t, v * t)[-1]
    irregular = DistanceRateEstimator(tau).run(t, v * t)[-1]
    assert fixed == pytest.approx(v, rel=1e-9)
    # (d - d~)/tau = v w dt / ((1 - w) tau): about 15 % low at dt/tau = 1/3
    w = math.exp(-dt / tau)
    assert irregular == pytest.approx(v * w * dt / ((1 - w) * tau), rel=1e-9)
    assert abs(irregular - v) > 0.1
