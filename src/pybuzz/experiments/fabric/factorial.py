"""The controlled design: fabric {with, without} x controller {none, SD, LJ}.

The study's protocol (:mod:`.protocol`) compares a flight *without fabric
and without formation control* against flights *with fabric and with a
formation controller*: fabric and controller change together, so a
difference cannot be attributed to either.  :func:`run_factorial` flies all
six cells of the 2 x 3 design on **common seeds** (flight ``i`` of every
cell uses the same seed, hence the same placement errors, air and
per-vehicle disturbances), so that differences can be taken flight by
flight (paired), which removes most of the seed-to-seed variance.

:func:`write_factorial` writes into a directory

* ``factorial.csv`` -- one row per flight: ``fabric`` (0/1), ``controller``,
  ``seed``, ``rho_x``, ``rho_y``, ``rho``, ``min_separation`` (m),
  ``thrust_limited`` (0/1);
* ``factorial.md`` -- per cell: n, mean rho with its 95 % t-interval, mean
  rho_x, rho_y, closest approach; then the paired differences that answer
  "does the fabric couple the robots?" (with - without fabric, per
  controller) and "do SD and LJ differ?" (SD - LJ, with and without fabric),
  and the fabric x controller interaction;
* ``plots/factorial.png`` -- cell means with 95 % intervals and the flights,
  and the paired differences with their intervals.
"""
from __future__ import annotations

import csv
import logging
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from .config import FlightConfig, FlightResult, check_payload, flight_seed
from .flight import run_flight, script_path

__all__ = ["FACTORIAL_CONTROLLERS", "FactorialResult", "Interval", "factorial_plan",
           "run_factorial", "write_factorial", "t_interval", "paired_differences",
           "factorial_markdown"]

logger = logging.getLogger(__name__)

PathLike = Union[str, "os.PathLike[str]"]

#: the controller levels of the design, in report order
FACTORIAL_CONTROLLERS = ("none", "spring_damper", "lennard_jones")
#: short labels for tables and plots
LABELS = {"none": "none", "spring_damper": "SD", "lennard_jones": "LJ"}

Cell = Tuple[bool, str]


@dataclass(frozen=True)
class Interval:
    """Mean of ``n`` values with its two-sided 95 % Student-t interval."""

    n: int
    mean: float
    low: float
    high: float
    std: float

    @property
    def excludes_zero(self) -> bool:
        """Whether 0 lies outside the interval."""
        return self.low > 0.0 or self.high < 0.0


def t_interval(values: Sequence[float], level: float = 0.95) -> Interval:
    """Mean and Student-t interval of ``values`` (NaN bounds for n < 2)."""
    from scipy.stats import t as student_t

    x = np.asarray(values, dtype=float)
    n = int(x.size)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan, math.nan)
    m = float(x.mean())
    if n < 2:
        return Interval(n, m, math.nan, math.nan, math.nan)
    s = float(x.std(ddof=1))
    h = float(student_t.ppf(0.5 + level / 2.0, n - 1)) * s / math.sqrt(n)
    return Interval(n, m, m - h, m + h, s)


def factorial_plan(flights: int = 5, seed: int = 0, base: Optional[FlightConfig] = None
                   ) -> List[Tuple[Cell, FlightConfig, int]]:
    """``((fabric, controller), config, seed)`` of every flight: ``flights`` per
    cell, the same ``flights`` seeds in every cell (common random numbers)."""
    if flights < 1:
        raise ValueError("flights must be >= 1")
    b = base if base is not None else FlightConfig()
    seeds = [flight_seed(seed, i) for i in range(flights)]
    plan: List[Tuple[Cell, FlightConfig, int]] = []
    for fabric in (True, False):
        for controller in FACTORIAL_CONTROLLERS:
            cfg = b.with_(controller=controller, fabric=fabric)
            plan.extend(((fabric, controller), cfg, s) for s in seeds)
    return plan


@dataclass
class FactorialResult:
    """The flights of a factorial run, per cell, in seed order."""

    cells: Dict[Cell, List[FlightResult]] = field(default_factory=dict)
    seed: int = 0
    wall_time: float = 0.0

    def rho(self, fabric: bool, controller: str) -> np.ndarray:
        """Per-flight mean correlation of one cell (seed order)."""
        return np.array([f.cooperation.mean for f in self.cells[(fabric, controller)]])

    def rows(self) -> List[Dict[str, Any]]:
        """One dict per flight (the columns of ``factorial.csv``)."""
        out = []
        for (fabric, controller), fl in self.cells.items():
            for f in fl:
                c = f.cooperation
                out.append({"fabric": int(fabric), "controller": controller, "seed": f.seed,
                            "rho_x": c.rho_x, "rho_y": c.rho_y, "rho": c.mean,
                            "min_separation": f.min_separation,
                            "thrust_limited": int(f.thrust_limited)})
        return out


def _run(item: Tuple[Cell, FlightConfig, int, Optional[str]]) -> Tuple[Cell, FlightResult]:
    cell, cfg, s, scripts_dir = item
    return cell, run_flight(cfg, s, scripts_dir)


def run_factorial(flights: int = 5, seed: int = 0, base: Optional[FlightConfig] = None,
                  jobs: int = 1, progress: bool = True,
                  scripts_dir: Optional[PathLike] = None) -> FactorialResult:
    """Fly the 2 x 3 design, ``flights`` per cell (see the module docstring);
    ``jobs > 1`` runs the flights in that many processes (same results)."""
    sd = None if scripts_dir is None else os.fspath(scripts_dir)
    plan = [(cell, cfg, s, sd) for cell, cfg, s in factorial_plan(flights, seed, base)]
    for _, cfg, _, _ in plan:        # refuse before anything flies
        check_payload(cfg)
        script_path(cfg, sd)
    res = FactorialResult({cell: [] for cell, _, _, _ in plan}, seed)
    t0 = time.perf_counter()
    bar: Any = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(plan), desc="factorial flights", unit="flight", leave=False)
    try:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                for cell, fr in ex.map(_run, plan):
                    res.cells[cell].append(fr)
                    if bar is not None:
                        bar.update(1)
        else:
            for item in plan:
                cell, fr = _run(item)
                res.cells[cell].append(fr)
                if bar is not None:
                    bar.set_postfix_str(f"{'fabric' if cell[0] else 'no fabric'} "
                                        f"{LABELS[cell[1]]} rho={fr.cooperation.mean:+.2f}")
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    res.wall_time = time.perf_counter() - t0
    return res


def paired_differences(result: FactorialResult) -> List[Tuple[str, str, Interval]]:
    """``(question, contrast, interval)`` of the paired (same-seed) differences
    of rho that the design answers."""
    r = result.rho
    out: List[Tuple[str, str, Interval]] = []
    q1 = "does the fabric couple the robots?"
    for c in FACTORIAL_CONTROLLERS:
        out.append((q1, f"{LABELS[c]}: with − without fabric", t_interval(r(True, c) - r(False, c))))
    q2 = "do SD and LJ differ?"
    for fabric in (True, False):
        out.append((q2, f"SD − LJ, {'with' if fabric else 'without'} fabric",
                    t_interval(r(fabric, "spring_damper") - r(fabric, "lennard_jones"))))
    q3 = "what does the formation controller add?"
    for c in ("spring_damper", "lennard_jones"):
        for fabric in (True, False):
            out.append((q3, f"{LABELS[c]} − none, {'with' if fabric else 'without'} fabric",
                        t_interval(r(fabric, c) - r(fabric, "none"))))
    q4 = "does the fabric's effect depend on the controller?"
    none_eff = r(True, "none") - r(False, "none")
    for c in ("spring_damper", "lennard_jones"):
        out.append((q4, f"(with − without fabric) of {LABELS[c]} minus that of none",
                    t_interval(r(True, c) - r(False, c) - none_eff)))
    q5 = "is the study's contrast confounded?"
    for c in ("spring_damper", "lennard_jones"):
        out.append((q5, f"{LABELS[c]} with fabric − none without fabric (the study's design)",
                    t_interval(r(True, c) - r(False, "none"))))
    return out


def _fmt(iv: Interval, digits: int = 3) -> Tuple[str, str]:
    if not math.isfinite(iv.low):
        return f"{iv.mean:+.{digits}f}", "—"
    return f"{iv.mean:+.{digits}f}", f"[{iv.low:+.{digits}f}, {iv.high:+.{digits}f}]"


def factorial_markdown(result: FactorialResult) -> str:
    """The report ``factorial.md`` (see the module docstring)."""
    n = min(len(fl) for fl in result.cells.values())
    lines = [f"# Fabric x controller: {n} flights per cell on common seeds (seed {result.seed})",
             "",
             "ρ̄ = (ρ̄x + ρ̄y)/2, the study's cooperation metric on the 7 s window; "
             "intervals are two-sided 95 % Student-t intervals over flights.", "",
             "| fabric | controller | n | mean ρ̄ | 95 % interval | ρ̄x | ρ̄y | closest approach (cm) |",
             "|---|---|---:|---:|---|---:|---:|---:|"]
    for (fabric, controller), fl in result.cells.items():
        iv = t_interval([f.cooperation.mean for f in fl])
        m, ci = _fmt(iv)
        rx = float(np.mean([f.cooperation.rho_x for f in fl]))
        ry = float(np.mean([f.cooperation.rho_y for f in fl]))
        sep = min(f.min_separation for f in fl) * 100.0
        lines.append(f"| {'with' if fabric else 'without'} | {LABELS[controller]} | {iv.n} | "
                     f"{m} | {ci} | {rx:+.3f} | {ry:+.3f} | {sep:.1f} |")
    lines += ["", "## Paired differences (same seed in both cells)", "",
              "| question | contrast | n | mean Δρ̄ | 95 % interval | 0 excluded? |",
              "|---|---|---:|---:|---|---|"]
    for question, contrast, iv in paired_differences(result):
        m, ci = _fmt(iv)
        verdict = "—" if not math.isfinite(iv.low) else ("yes" if iv.excludes_zero else "no")
        lines.append(f"| {question} | {contrast} | {iv.n} | {m} | {ci} | {verdict} |")
    lines += ["", "Reading: \"does the fabric couple the robots?\" is answered by the "
              "*none* row of the first question (the fabric is the only coupling there); "
              "the study's own contrast (last question) mixes the fabric's effect with the "
              "formation controller's.", ""]
    return "\n".join(lines)


def factorial_plot(result: FactorialResult, path: PathLike) -> None:
    """Cell means with 95 % intervals (and every flight), and the paired
    differences with their intervals, as the PNG ``path``."""
    from ...analysis.plots import _pyplot

    plt = _pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100,
                                 gridspec_kw={"width_ratios": [1.0, 1.25]})
    width = 0.36
    rng = np.random.default_rng(0)
    for j, fabric in enumerate((True, False)):
        xs, ms, lo, hi = [], [], [], []
        for i, c in enumerate(FACTORIAL_CONTROLLERS):
            vals = result.rho(fabric, c)
            iv = t_interval(vals)
            x = i + (j - 0.5) * width
            xs.append(x)
            ms.append(iv.mean)
            lo.append(iv.mean - iv.low if math.isfinite(iv.low) else 0.0)
            hi.append(iv.high - iv.mean if math.isfinite(iv.high) else 0.0)
            ax.plot(x + rng.uniform(-0.08, 0.08, vals.size), vals, ".", color="0.25",
                    markersize=3, zorder=3)
        ax.bar(xs, ms, width * 0.9, yerr=[lo, hi], capsize=4,
               color="tab:blue" if fabric else "tab:orange",
               label="with fabric" if fabric else "without fabric", alpha=0.8)
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    ax.set_ylim(-1.0, 1.0)          # a correlation: intervals of tiny samples are clipped
    ax.set_xticks(range(len(FACTORIAL_CONTROLLERS)))
    ax.set_xticklabels([f"controller: {LABELS[c]}" for c in FACTORIAL_CONTROLLERS])
    ax.set_ylabel("ρ̄ = (ρ̄x + ρ̄y)/2 (1)")
    ax.set_title("cell means, 95 % t-intervals, flights (dots)")
    ax.legend(loc="upper left")
    diffs = paired_differences(result)
    keep = [d for d in diffs if d[0] in ("does the fabric couple the robots?",
                                         "do SD and LJ differ?",
                                         "is the study's contrast confounded?")]
    ys = np.arange(len(keep))[::-1]
    for y, (_, contrast, iv) in zip(ys, keep):
        err = ([[iv.mean - iv.low], [iv.high - iv.mean]] if math.isfinite(iv.low) else None)
        bx.errorbar([iv.mean], [y], xerr=err, fmt="o", color="tab:red" if iv.excludes_zero
                    else "0.3", capsize=4)
    bx.axvline(0.0, color="0.5", linewidth=0.8)
    lo, hi = max(bx.get_xlim()[0], -2.0), min(bx.get_xlim()[1], 2.0)
    pad = 0.05 * (hi - lo)
    bx.set_xlim(min(lo, -pad), max(hi, pad))        # keep 0 in view
    bx.set_yticks(ys)
    bx.set_yticklabels([c.replace(" (the study's design)", "\n(the study's design)")
                        for _, c, _ in keep], fontsize=8)
    bx.set_xlabel("paired difference Δρ̄ (1), mean and 95 % t-interval")
    bx.set_title("paired differences (red: interval excludes 0)")
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)


def write_factorial(result: FactorialResult, out: PathLike, plots: bool = True
                    ) -> Dict[str, Path]:
    """Write ``factorial.csv``, ``factorial.md`` and (``plots``) ``plots/factorial.png``."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths: Dict[str, Path] = {}
    p = d / "factorial.csv"
    cols = ["fabric", "controller", "seed", "rho_x", "rho_y", "rho", "min_separation",
            "thrust_limited"]
    with open(p, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for row in result.rows():
            w.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in row.items()})
    paths["factorial.csv"] = p
    paths["factorial.md"] = d / "factorial.md"
    paths["factorial.md"].write_text(factorial_markdown(result), encoding="utf-8")
    if plots:
        (d / "plots").mkdir(exist_ok=True)
        q = d / "plots" / "factorial.png"
        factorial_plot(result, q)
        paths["plots/factorial.png"] = q
    return paths
