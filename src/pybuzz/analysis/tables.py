"""Per-controller tables in the layout of the study's Table I.

Rows are grouped by condition (``"No Fabric"``, ``"Spring-Damper"``,
``"Lennard-Jones"``, ...), one row per flight with ``rho_x``, ``rho_y`` and
their mean; each group with at least two flights gets the mean ``mu`` and the
sample standard deviation ``sigma`` (ddof = 1, as in the study: its
``sigma_SD = 0.20`` is the sample deviation of 0.59, 0.48, 0.29, 0.17, 0.12)
of the per-flight means.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .deviation import Cooperation

__all__ = ["GroupStats", "group_stats", "markdown_table", "csv_table", "STUDY_RESULTS", "STUDY_MEANS"]

#: The study's reported values (Table I): condition -> list of (rho_x, rho_y).
STUDY_RESULTS: dict[str, list[Cooperation]] = {
    "No Fabric": [Cooperation(0.19, -0.17)],
    "Spring-Damper": [Cooperation(0.74, 0.44), Cooperation(0.66, 0.31), Cooperation(0.60, -0.02),
                      Cooperation(0.31, 0.03), Cooperation(0.29, -0.06)],
    "Lennard-Jones": [Cooperation(0.47, 0.67), Cooperation(0.43, -0.08), Cooperation(0.68, 0.20),
                      Cooperation(0.55, 0.28), Cooperation(0.26, -0.06)],
}

#: The study's published (rho_x + rho_y) / 2 column of Table I. The authors
#: averaged unrounded correlations, so two entries differ in the last digit from
#: the mean of the rounded rho_x and rho_y above (0.12 not 0.115, 0.41 not 0.415).
STUDY_MEANS: dict[str, list[float]] = {
    "No Fabric": [0.01],
    "Spring-Damper": [0.59, 0.48, 0.29, 0.17, 0.12],
    "Lennard-Jones": [0.57, 0.17, 0.44, 0.41, 0.10],
}


@dataclass(frozen=True)
class GroupStats:
    """Mean and sample standard deviation of the per-flight means of a group."""

    n: int
    mu: float
    sigma: float


def group_stats(flights: Sequence[Cooperation]) -> GroupStats:
    means = np.array([f.mean for f in flights], dtype=float)
    if means.size == 0:
        raise ValueError("empty group")
    sigma = float(np.std(means, ddof=1)) if means.size > 1 else float("nan")
    return GroupStats(int(means.size), float(np.mean(means)), sigma)


def _fmt(v: float, digits: int) -> str:
    if not np.isfinite(v):
        return "nan"
    s = f"{v:.{digits}f}"
    return "0." + "0" * digits if s == "-0." + "0" * digits else s


def markdown_table(results: Mapping[str, Sequence[Cooperation]], digits: int = 2) -> str:
    """The study's table as Markdown, followed by the mu/sigma lines."""
    lines = ["| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |", "|---|---|---|---|"]
    for name, flights in results.items():
        for i, f in enumerate(flights):
            label = name if i == 0 else ""
            lines.append(f"| {label} | {_fmt(f.rho_x, digits)} | {_fmt(f.rho_y, digits)} | "
                         f"{_fmt(f.mean, digits)} |")
    stats = [(name, group_stats(fl)) for name, fl in results.items() if len(fl) > 1]
    if stats:
        lines.append("")
        for name, st in stats:
            lines.append(f"- {name}: μ = {_fmt(st.mu, digits)}, σ = {_fmt(st.sigma, digits)} "
                         f"(n = {st.n})")
    return "\n".join(lines) + "\n"


def csv_table(results: Mapping[str, Sequence[Cooperation]], digits: int = 4) -> str:
    """One row per flight: ``condition,flight,rho_x,rho_y,rho_mean``; then one
    row per group: ``condition,mu,,,value`` and ``condition,sigma,,,value``."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["condition", "flight", "rho_x", "rho_y", "rho_mean"])
    for name, flights in results.items():
        for i, f in enumerate(flights, start=1):
            w.writerow([name, i, _fmt(f.rho_x, digits), _fmt(f.rho_y, digits), _fmt(f.mean, digits)])
    for name, flights in results.items():
        if len(flights) > 1:
            st = group_stats(flights)
            w.writerow([name, "mu", "", "", _fmt(st.mu, digits)])
            w.writerow([name, "sigma", "", "", _fmt(st.sigma, digits)])
    return buf.getvalue()
