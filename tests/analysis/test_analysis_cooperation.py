"""Deviation detrending, pairwise correlations and the study table."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.analysis import (STUDY_RESULTS, Cooperation, cooperation, correlation_tolerance,
                             csv_table, detrend, group_stats, markdown_table,
                             mean_pairwise_correlation, pairwise_correlations, pearson)


def test_detrend_removes_exactly_the_best_line() -> None:
    t = np.linspace(0.0, 7.0, 701)
    wiggle = np.sin(2 * np.pi * t / 7.0 * 3)
    y = np.stack([3.0 + 0.5 * t + wiggle, -1.0 - 2.0 * t + 2 * wiggle], axis=1)
    d = detrend(t, y)
    assert d.shape == y.shape
    assert np.abs(d.mean(axis=0)).max() < 1e-12
    assert np.abs(np.polyfit(t, d, 1)[0]).max() < 1e-12  # zero slope
    # a pure line detrends to zero
    assert np.abs(detrend(t, 4.0 - 0.3 * t)).max() < 1e-12
    # the residual of a line + sine is the sine minus its own best line
    assert d[:, 1] == pytest.approx(2 * detrend(t, wiggle), abs=1e-12)
    with pytest.raises(ValueError, match="first axes must match"):
        detrend(t, y[:-1])
    with pytest.raises(ValueError, match="at least 3 samples"):
        detrend(t[:2], y[:2])


def test_pearson_basics() -> None:
    a = np.array([1.0, 2.0, 3.0, 5.0])
    assert pearson(a, 2 * a + 1) == pytest.approx(1.0)
    assert pearson(a, -a) == pytest.approx(-1.0)
    assert math.isnan(pearson(a, np.ones(4)))
    d = np.stack([a, -a, 3 * a], axis=1)
    pc = pairwise_correlations(d)
    assert list(pc) == [(0, 1), (0, 2), (1, 2)]
    assert [round(v, 12) for v in pc.values()] == [-1.0, 1.0, -1.0]
    assert mean_pairwise_correlation(d) == pytest.approx(-1.0 / 3.0)
    with pytest.raises(ValueError, match="at least two robots"):
        pairwise_correlations(a[:, None])


@pytest.mark.parametrize("rho_x,rho_y", [(0.6, 0.2), (0.0, 0.8), (0.3, -0.0)])
def test_shared_signal_plus_noise_gives_predicted_rho(rho_x: float, rho_y: float) -> None:
    """x_i = trend_i + s + e_i with var(s) / (var(s) + var(e)) = rho: every
    pairwise correlation of the deviations is rho; the mean of the three is
    within 4 standard errors ((1 - rho^2) / sqrt(N - 3)) of it."""
    rng = np.random.default_rng(42)
    N, R = 700, 3  # 7 s at 100 Hz, three robots
    t = np.arange(N) * 0.01
    pos = np.zeros((N, R, 3))
    for axis, rho in ((0, rho_x), (1, rho_y)):
        s = rng.standard_normal(N) * math.sqrt(rho)
        for r in range(R):
            e = rng.standard_normal(N) * math.sqrt(1 - rho)
            # different constant velocities and offsets per robot
            pos[:, r, axis] = 0.1 * (r + 1) + (0.2 + 0.05 * r) * t + 0.01 * (s + e)
    c = cooperation(t, pos)
    assert c.rho_x == pytest.approx(rho_x, abs=correlation_tolerance(rho_x, N))
    assert c.rho_y == pytest.approx(rho_y, abs=correlation_tolerance(rho_y, N))
    assert c.mean == pytest.approx(0.5 * (c.rho_x + c.rho_y))
    assert correlation_tolerance(0.5, 700) == pytest.approx(4 * 0.75 / math.sqrt(697))


def test_study_table_reproduces_the_papers_statistics() -> None:
    sd = group_stats(STUDY_RESULTS["Spring-Damper"])
    lj = group_stats(STUDY_RESULTS["Lennard-Jones"])
    assert (round(sd.mu, 2), round(sd.sigma, 2)) == (0.33, 0.20)
    assert (round(lj.mu, 2), round(lj.sigma, 2)) == (0.34, 0.20)
    # the paper's third column, which it rounds half up (0.115 -> 0.12)
    means = [f.mean for f in STUDY_RESULTS["Spring-Damper"]]
    assert means == pytest.approx([0.59, 0.48, 0.29, 0.17, 0.12], abs=0.0051)
    means = [f.mean for f in STUDY_RESULTS["Lennard-Jones"]]
    assert means == pytest.approx([0.57, 0.17, 0.44, 0.41, 0.10], abs=0.0051)
    assert round(STUDY_RESULTS["No Fabric"][0].mean, 2) == 0.01


def test_markdown_and_csv_layout() -> None:
    res = {"No Fabric": [Cooperation(0.19, -0.17)],
           "Spring-Damper": [Cooperation(0.74, 0.44), Cooperation(0.66, 0.31)]}
    md = markdown_table(res)
    assert md == (
        "| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |\n"
        "|---|---|---|---|\n"
        "| No Fabric | 0.19 | -0.17 | 0.01 |\n"
        "| Spring-Damper | 0.74 | 0.44 | 0.59 |\n"
        "|  | 0.66 | 0.31 | 0.48 |\n"
        "\n"
        "- Spring-Damper: μ = 0.54, σ = 0.07 (n = 2)\n")
    assert csv_table(res, digits=3) == (
        "condition,flight,rho_x,rho_y,rho_mean\n"
        "No Fabric,1,0.190,-0.170,0.010\n"
        "Spring-Damper,1,0.740,0.440,0.590\n"
        "Spring-Damper,2,0.660,0.310,0.485\n"
        "Spring-Damper,mu,,,0.537\n"
        "Spring-Damper,sigma,,,0.074\n")
    full = markdown_table(STUDY_RESULTS)
    assert "- Spring-Damper: μ = 0.33, σ = 0.20 (n = 5)" in full
    assert "- Lennard-Jones: μ = 0.34, σ = 0.20 (n = 5)" in full
    assert full.count("\n|") == 12  # header rule + 11 flights


def test_study_published_means_give_the_papers_mu_and_sigma() -> None:
    from pybuzz.analysis.tables import STUDY_MEANS
    assert STUDY_MEANS["Spring-Damper"] == [0.59, 0.48, 0.29, 0.17, 0.12]
    assert STUDY_MEANS["Lennard-Jones"] == [0.57, 0.17, 0.44, 0.41, 0.10]
    for name, mu, sigma in (("Spring-Damper", 0.33, 0.20), ("Lennard-Jones", 0.34, 0.20)):
        vals = np.asarray(STUDY_MEANS[name])
        assert round(float(vals.mean()), 2) == mu
        assert round(float(vals.std(ddof=1)), 2) == sigma
    # the published column is the mean of rho_x and rho_y up to the authors' rounding
    for name, flights in STUDY_RESULTS.items():
        for coop, published in zip(flights, STUDY_MEANS[name]):
            assert abs(coop.mean - published) <= 0.005 + 1e-12
