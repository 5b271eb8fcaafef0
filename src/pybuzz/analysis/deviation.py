"""Cooperation metric of the fabric study.

For each flight, take a window of linear translation (7 s in the study).  For
every robot, its ``x(t)`` (and ``y(t)``) minus the best-fitting straight line
(least squares; the zeroth and first order removed) is its *deviation* from a
constant-velocity trajectory.  Cooperation is the mean of the Pearson
correlation coefficients of all pairs of robots' deviations, ``rho_x`` and
``rho_y``, and their average ``(rho_x + rho_y) / 2``.
"""
from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
import numpy as np
from numpy.typing import ArrayLike

__all__ = ["detrend", "pearson", "pairwise_correlations", "mean_pairwise_correlation",
           "Cooperation", "cooperation", "correlation_tolerance"]

log = logging.getLogger(__name__)


def detrend(t: ArrayLike, values: ArrayLike) -> np.ndarray:
    """Remove the least-squares line ``c0 + c1 t`` from each column.

    ``values`` has shape (T,) or (T, R) (one column per robot); the result has
    the same shape, zero mean and zero slope against ``t`` per column.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or y.shape[0] != t.shape[0]:
        raise ValueError(f"time has shape {t.shape}, values {y.shape}: first axes must match")
    if t.shape[0] < 3:
        raise ValueError("need at least 3 samples to detrend")
    tc = t - t.mean()
    A = np.stack([np.ones_like(tc), tc], axis=1)
    coef, *_ = np.linalg.lstsq(A, y.reshape(t.shape[0], -1), rcond=None)
    return (y.reshape(t.shape[0], -1) - A @ coef).reshape(y.shape)


def pearson(a: ArrayLike, b: ArrayLike) -> float:
    """Pearson correlation of two samples; ``nan`` if either is constant."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt(np.dot(a, a) * np.dot(b, b))
    if den == 0.0 or not np.isfinite(den):
        return float("nan")
    return float(np.dot(a, b) / den)


def pairwise_correlations(deviations: ArrayLike) -> dict[tuple[int, int], float]:
    """Pearson ``rho`` of every pair of columns ``(i, j)``, ``i < j``."""
    d = np.asarray(deviations, dtype=float)
    if d.ndim != 2 or d.shape[1] < 2:
        raise ValueError("need a (T, R) array with at least two robots")
    return {(i, j): pearson(d[:, i], d[:, j])
            for i, j in itertools.combinations(range(d.shape[1]), 2)}


def mean_pairwise_correlation(deviations: ArrayLike) -> float:
    """Mean of the pairwise Pearson correlations (the study's ``rho-bar``)."""
    return float(np.mean(list(pairwise_correlations(deviations).values())))


@dataclass(frozen=True)
class Cooperation:
    """``rho_x``, ``rho_y`` and their mean for one flight."""

    rho_x: float
    rho_y: float

    @property
    def mean(self) -> float:
        return 0.5 * (self.rho_x + self.rho_y)


def cooperation(t: ArrayLike, positions: ArrayLike) -> Cooperation:
    """The study's metric for one window.

    ``positions`` has shape (T, R, 2+) (time, robot, x/y[/z]); only x and y are
    used.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[2] < 2:
        raise ValueError("positions must have shape (T, robots, >=2)")
    dx = detrend(t, p[:, :, 0])
    dy = detrend(t, p[:, :, 1])
    return Cooperation(mean_pairwise_correlation(dx), mean_pairwise_correlation(dy))


def correlation_tolerance(rho: float, n_samples: int, n_sigma: float = 4.0,
                          n_fit: int = 2) -> float:
    """``n_sigma`` standard errors of a sample Pearson coefficient with true
    value ``rho`` from ``n_samples`` independent samples after removing
    ``n_fit`` fitted parameters: ``(1 - rho^2) / sqrt(N - n_fit - 1)``."""
    return n_sigma * (1.0 - rho * rho) / np.sqrt(max(n_samples - n_fit - 1, 1))
