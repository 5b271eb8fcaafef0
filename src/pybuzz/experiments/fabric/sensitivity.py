"""One-at-a-time sensitivity of the fabric study around the default flight.

A *plan* (a TOML file, e.g. ``examples/fabric_sensitivity.toml``, or
:data:`DEFAULT_PLAN`) names the seeds, the controllers, fixed ``[base]``
fields of :class:`.config.FlightConfig`, and ``[factors]``: for each factor
a list of levels, or a table ``{values = [...], with = {...}}`` whose
``with`` fields are set for that factor's flights only (e.g. the payload
stiffness ``k_p_source`` only matters with ``tuning = "study"``)::

    seeds = 6
    seed = 0
    controllers = ["spring_damper", "lennard_jones"]
    [base]
    station = "direct"
    [factors]
    gain = [15.0, 30.0, 60.0]
    k_p_source = { values = ["catenary", "measured"], with = { tuning = "study" } }

Every factor is varied alone, the others at their base values; every level
of every factor flies the same seeds (common random numbers), and a
configuration met twice (the base level of several factors) is flown once.
:func:`write_sensitivity` writes ``sensitivity.csv`` (one row per flight),
``sensitivity.md`` (per factor and level: mean rho with its 95 % interval,
closest approach, the flights at the thrust limit or closer than 10 cm)
and, per factor, ``plots/sensitivity_<factor>.png``: rho and the minimum
separation against the level, per controller, with the 10 cm safety
distance, the levels where a flight lost separation or hit the thrust limit
shaded as beyond the stability/safety boundary, and for ``gain`` the
linear model's stability limit of the spring-damper (:mod:`.loop`).
"""
from __future__ import annotations

import csv
import logging
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .config import FlightConfig, FlightResult, check_payload, flight_seed
from .factorial import LABELS, t_interval
from .flight import run_flight

__all__ = ["DEFAULT_PLAN", "SensitivityPlan", "SensitivityResult", "load_plan", "plan_from_dict",
           "run_sensitivity", "write_sensitivity", "sensitivity_markdown"]

logger = logging.getLogger(__name__)

PathLike = Union[str, "os.PathLike[str]"]

#: the ground station's safety distance (m)
SAFE_SEPARATION = 0.10

#: the plan of ``examples/fabric_sensitivity.toml``
DEFAULT_PLAN: Dict[str, Any] = {
    "seeds": 6, "seed": 0, "controllers": ["spring_damper", "lennard_jones"],
    "base": {"station": "direct"},
    "factors": {
        "gain": [7.5, 15.0, 30.0, 60.0, 90.0, 135.0, 180.0, 240.0],
        "wind_scale": [0.0, 0.5, 1.0, 2.0, 3.0],
        "fabric_mass": [0.005, 0.01, 0.02, 0.03, 0.04],
        "k_p_source": {"values": ["catenary", "measured"], "with": {"tuning": "study"}},
        "tuning": ["flown", "study"],
        "downwash": [0.0, 0.25, 0.5, 0.75, 1.0],
        "air_on_uavs": [False, True],
    },
}


@dataclass(frozen=True)
class Factor:
    name: str
    values: Tuple[Any, ...]
    with_: Tuple[Tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class SensitivityPlan:
    seeds: Tuple[int, ...]
    controllers: Tuple[str, ...]
    base: Tuple[Tuple[str, Any], ...]
    factors: Tuple[Factor, ...]
    seed: int = 0

    def config(self, controller: str, factor: Factor, value: Any) -> FlightConfig:
        changes = dict(self.base)
        changes.update(dict(factor.with_))
        changes[factor.name] = value
        changes["controller"] = controller
        changes.setdefault("fabric", True)
        return FlightConfig(**changes)

    def flights(self) -> List[Tuple[str, str, Any, FlightConfig, int]]:
        """``(controller, factor, level, config, seed)`` of every flight."""
        out = []
        for f in self.factors:
            for v in f.values:
                for c in self.controllers:
                    cfg = self.config(c, f, v)
                    out.extend((c, f.name, v, cfg, s) for s in self.seeds)
        return out


def plan_from_dict(data: Mapping[str, Any]) -> SensitivityPlan:
    """Check and build a plan (``ValueError`` naming the bad key)."""
    known = {"seeds", "seed", "controllers", "base", "factors"}
    bad = set(data) - known
    if bad:
        raise ValueError(f"unknown key(s) {', '.join(sorted(bad))} (use {', '.join(sorted(known))})")
    base_seed = int(data.get("seed", 0))
    seeds_v = data.get("seeds", 6)
    seeds = (tuple(int(s) for s in seeds_v) if isinstance(seeds_v, (list, tuple))
             else tuple(flight_seed(base_seed, i) for i in range(int(seeds_v))))
    if not seeds:
        raise ValueError("seeds: at least one")
    controllers = tuple(data.get("controllers", ("spring_damper", "lennard_jones")))
    names = {f.name for f in fields(FlightConfig)}
    base = dict(data.get("base", {}))
    for k in base:
        if k not in names:
            raise ValueError(f"base.{k}: not a FlightConfig field")
    factors = []
    for name, spec in dict(data.get("factors", {})).items():
        if name not in names:
            raise ValueError(f"factors.{name}: not a FlightConfig field")
        if isinstance(spec, Mapping):
            values, with_ = spec.get("values"), dict(spec.get("with", {}))
        else:
            values, with_ = spec, {}
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(f"factors.{name}: a non-empty list of levels")
        for k in with_:
            if k not in names:
                raise ValueError(f"factors.{name}.with.{k}: not a FlightConfig field")
        factors.append(Factor(name, tuple(values), tuple(sorted(with_.items()))))
    plan = SensitivityPlan(seeds, controllers, tuple(sorted(base.items())), tuple(factors),
                           base_seed)
    for c, fname, v, cfg, _ in plan.flights():      # every config valid before anything flies
        check_payload(cfg)
    return plan


def load_plan(path: Optional[PathLike] = None) -> SensitivityPlan:
    """The plan in the TOML file ``path`` (None: :data:`DEFAULT_PLAN`)."""
    if path is None:
        return plan_from_dict(DEFAULT_PLAN)
    if sys.version_info >= (3, 11):
        import tomllib
    else:                                    # pragma: no cover
        import tomli as tomllib
    with open(path, "rb") as f:
        return plan_from_dict(tomllib.load(f))


@dataclass
class SensitivityResult:
    plan: SensitivityPlan
    #: (controller, factor, level) -> flights (seed order)
    flights: Dict[Tuple[str, str, Any], List[FlightResult]] = field(default_factory=dict)
    wall_time: float = 0.0
    #: flights actually flown (configurations shared between factors fly once)
    flown: int = 0


def _run(item: Tuple[FlightConfig, int]) -> FlightResult:
    cfg, s = item
    return run_flight(cfg, s)


def run_sensitivity(plan: SensitivityPlan, jobs: int = 1, progress: bool = True
                    ) -> SensitivityResult:
    """Fly the plan (unique configurations once each)."""
    items = plan.flights()
    unique: Dict[Tuple[FlightConfig, int], Optional[FlightResult]] = {}
    for _, _, _, cfg, s in items:
        unique.setdefault((cfg, s), None)
    keys = list(unique)
    t0 = time.perf_counter()
    bar: Any = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(keys), desc="sensitivity flights", unit="flight", leave=False)
    try:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                for k, fr in zip(keys, ex.map(_run, keys, chunksize=2)):
                    unique[k] = fr
                    if bar is not None:
                        bar.update(1)
        else:
            for k in keys:
                unique[k] = _run(k)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    res = SensitivityResult(plan, {}, time.perf_counter() - t0, len(keys))
    for c, fname, v, cfg, s in items:
        fr = unique[(cfg, s)]
        assert fr is not None
        res.flights.setdefault((c, fname, v), []).append(fr)
    return res


def _unsafe(fl: Sequence[FlightResult]) -> int:
    return sum(1 for f in fl if f.min_separation < SAFE_SEPARATION or f.thrust_limited)


def _level(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def sensitivity_markdown(res: SensitivityResult) -> str:
    """The report ``sensitivity.md``."""
    from .flight import controller_globals, flown_loop

    p = res.plan
    lines = [f"# Sensitivity of the fabric study: one factor at a time, {len(p.seeds)} seeds "
             f"per level (common seeds)", "",
             "Base: the default `FlightConfig` with " +
             (", ".join(f"`{k} = {v!r}`" for k, v in p.base) or "no change") + ". "
             "ρ̄ = (ρ̄x + ρ̄y)/2 with its 95 % t-interval over flights; *unsafe*: flights "
             "closer than 10 cm or at the thrust limit.", ""]
    base_cfg = FlightConfig(**dict(p.base))
    loop = flown_loop(base_cfg)
    g = controller_globals(base_cfg)
    lim = min(loop.stability_limit(g["k"], g["B"], lam) for lam in (1.5, 2.0, 3.0))
    lim_lj = min(loop.stability_limit(g["eps"], 0.0, lam) for lam in (1.5, 2.0, 3.0))
    lines += [f"Linear model of the loop as flown (`loop.FlownLoop`): with the default tuning "
              f"the spring-damper goes unstable at {lim:.1f}x the gain "
              f"({lim * base_cfg.gain:.0f} (m/s)/N), Lennard-Jones (linearised) at "
              f"{lim_lj:.1f}x ({lim_lj * base_cfg.gain:.0f} (m/s)/N).", ""]
    for f in p.factors:
        extra = (" (with " + ", ".join(f"`{k} = {v!r}`" for k, v in f.with_) + ")"
                 if f.with_ else "")
        lines += [f"## {f.name}{extra}", "",
                  "| level | controller | mean ρ̄ | 95 % interval | closest approach (cm) | "
                  "mean min. separation (cm) | unsafe |",
                  "|---|---|---:|---|---:|---:|---:|"]
        for v in f.values:
            for c in p.controllers:
                fl = res.flights[(c, f.name, v)]
                iv = t_interval([x.cooperation.mean for x in fl])
                ci = (f"[{iv.low:+.3f}, {iv.high:+.3f}]" if math.isfinite(iv.low) else "—")
                seps = [x.min_separation * 100 for x in fl]
                lines.append(f"| {_level(v)} | {LABELS.get(c, c)} | {iv.mean:+.3f} | {ci} | "
                             f"{min(seps):.1f} | {np.mean(seps):.1f} | {_unsafe(fl)}/{len(fl)} |")
        lines.append("")
    lines.append(f"{res.flown} flights flown in {res.wall_time:.0f} s.")
    return "\n".join(lines) + "\n"


def sensitivity_plot(res: SensitivityResult, factor: Any, path: PathLike) -> None:
    """rho and minimum separation against the levels of ``factor`` (PNG)."""
    from ...analysis.plots import _pyplot
    from .flight import controller_globals, flown_loop

    plt = _pyplot()
    p = res.plan
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in factor.values)
    xs = (np.array(factor.values, dtype=float) if numeric
          else np.arange(len(factor.values), dtype=float))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.0), dpi=100)
    colors = {"spring_damper": "tab:blue", "lennard_jones": "tab:green", "none": "tab:gray"}
    unsafe_x = set()
    for j, c in enumerate(p.controllers):
        m, lo, hi, smin, smean = [], [], [], [], []
        for v, x in zip(factor.values, xs):
            fl = res.flights[(c, factor.name, v)]
            iv = t_interval([f.cooperation.mean for f in fl])
            m.append(iv.mean)
            lo.append(iv.mean - iv.low if math.isfinite(iv.low) else 0.0)
            hi.append(iv.high - iv.mean if math.isfinite(iv.high) else 0.0)
            seps = np.array([f.min_separation for f in fl]) * 100.0
            smin.append(seps.min())
            smean.append(seps.mean())
            if _unsafe(fl):
                unsafe_x.add(float(x))
        off = (j - 0.5 * (len(p.controllers) - 1)) * (0.0 if numeric else 0.08)
        lab = LABELS.get(c, c)
        # categorical levels: markers only (a line between categories means nothing)
        ax.errorbar(xs + off, m, yerr=[lo, hi], fmt="o-" if numeric else "o", capsize=3,
                    color=colors.get(c), label=lab)
        bx.plot(xs + off, smean, "o-" if numeric else "o", color=colors.get(c),
                label=f"{lab}: mean over flights")
        bx.plot(xs + off, smin, "v--" if numeric else "v", color=colors.get(c),
                label=f"{lab}: closest flight")
    bx.axhline(SAFE_SEPARATION * 100, color="tab:red", linewidth=1.0,
               label="10 cm safety distance")
    for axis in (ax, bx):
        for x in sorted(unsafe_x):
            w = (0.5 if not numeric else 0.0)
            if numeric:
                i = int(np.argmin(np.abs(xs - x)))
                left = x - (x - xs[i - 1]) / 2 if i > 0 else x
                right = x + (xs[i + 1] - x) / 2 if i + 1 < xs.size else x
                axis.axvspan(left, right, color="tab:red", alpha=0.12, linewidth=0)
            else:
                axis.axvspan(x - w, x + w, color="tab:red", alpha=0.12, linewidth=0)
    default = getattr(FlightConfig(**{**dict(p.base), **dict(factor.with_)}), factor.name)
    if numeric:
        for axis in (ax, bx):
            axis.axvline(float(default), color="0.5", linestyle="--", linewidth=0.8,
                         label="default" if axis is ax else None)
    if factor.name == "gain":
        base = FlightConfig(**{**dict(p.base), **dict(factor.with_)})
        loop, g = flown_loop(base), controller_globals(base)
        f_sd = min(loop.stability_limit(g["k"], g["B"], lam) for lam in (1.5, 2.0, 3.0))
        for axis in (ax, bx):
            axis.axvline(f_sd * base.gain, color="tab:purple", linestyle=":",
                         label="SD stability limit (linear model)" if axis is bx else None)
        for axis in (ax, bx):
            axis.set_xscale("log")
            axis.set_xticks(xs)
            axis.set_xticklabels([f"{v:g}" for v in factor.values])
            axis.minorticks_off()
    unit = {"gain": " ((m/s)/N)", "wind_scale": " (× default air)", "fabric_mass": " (kg)",
            "downwash": " (× momentum theory)"}.get(factor.name, "")
    for axis in (ax, bx):
        axis.set_xlabel(f"{factor.name}{unit}")
        if not numeric:
            axis.set_xticks(xs)
            axis.set_xticklabels([_level(v) for v in factor.values])
    ax.set_ylabel("ρ̄ = (ρ̄x + ρ̄y)/2 (1), mean and 95 % interval")
    ax.set_ylim(-0.6, 1.0)
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    bx.set_ylabel("minimum separation (cm)")
    bx.set_ylim(bottom=0.0)
    extra = (" with " + ", ".join(f"{k}={v}" for k, v in factor.with_)) if factor.with_ else ""
    ax.set_title(f"ρ̄ against {factor.name}{extra}")
    bx.set_title("closest approach (red: a flight < 10 cm or at the thrust limit)", fontsize=9)
    ax.legend(loc="best", fontsize=8)
    bx.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)


def write_sensitivity(res: SensitivityResult, out: PathLike, plots: bool = True
                      ) -> Dict[str, Path]:
    """Write ``sensitivity.csv``, ``sensitivity.md`` and the plots into ``out``."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths: Dict[str, Path] = {}
    p = d / "sensitivity.csv"
    with open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["factor", "level", "controller", "seed", "rho_x", "rho_y", "rho",
                    "min_separation", "thrust_limited"])
        for (c, fname, v), fl in res.flights.items():
            for f in fl:
                cc = f.cooperation
                w.writerow([fname, _level(v), c, f.seed, f"{cc.rho_x:.6f}", f"{cc.rho_y:.6f}",
                            f"{cc.mean:.6f}", f"{f.min_separation:.6f}", int(f.thrust_limited)])
    paths["sensitivity.csv"] = p
    paths["sensitivity.md"] = d / "sensitivity.md"
    paths["sensitivity.md"].write_text(sensitivity_markdown(res), encoding="utf-8")
    if plots:
        (d / "plots").mkdir(exist_ok=True)
        for f in res.plan.factors:
            q = d / "plots" / f"sensitivity_{f.name}.png"
            sensitivity_plot(res, f, q)
            paths[f"plots/sensitivity_{f.name}.png"] = q
    return paths
