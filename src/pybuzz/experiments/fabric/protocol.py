"""The study's protocol: 11 flights, the correlation table, plots and logs.

``run_protocol(flights=5, seed=S)`` flies 1 flight without fabric nor
formation control, ``flights`` with the spring-damper controller and
``flights`` with the Lennard-Jones controller (the study: 1 + 5 + 5), each
a pure function of its :class:`FlightConfig` and a seed derived from ``S``
and the flight's index (:func:`.config.flight_seed`), so the flights can be
farmed out to processes (``jobs``) with identical results.

:func:`write_outputs` writes into a directory:

* ``table.md`` / ``table.csv`` -- the correlation table in the study's
  layout (:func:`pybuzz.analysis.markdown_table` / ``csv_table``) with the
  per-controller mean and sample standard deviation;
* ``summary.json`` -- per flight: seed, rho_x, rho_y, mean, minimum
  separation, thrust/tilt saturation, spacing; per controller mu and sigma;
  the study's values; runtime;
* ``trajectories/<flight>.csv`` -- the raw trajectories (the loader's format,
  :func:`pybuzz.analysis.load_csv`);
* ``plots/<flight>_trajectory.png`` (the analysed window's paths with the
  formation triangle every 2 s), ``plots/<flight>_deviation_x.png`` and
  ``_deviation_y.png`` (deviation from constant velocity against time).
"""
from __future__ import annotations

import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ...analysis.deviation import Cooperation
from ...analysis.mocap import FlightLog, write_csv
from ...analysis.tables import STUDY_MEANS, csv_table, group_stats, markdown_table
from .config import CONDITIONS, FlightConfig, FlightResult, check_payload, flight_seed
from .flight import run_flight, script_path

__all__ = ["ProtocolResult", "protocol_flights", "run_protocol", "write_outputs", "slug",
           "study_comparison", "comparison_notes"]

logger = logging.getLogger(__name__)

PathLike = Union[str, "os.PathLike[str]"]


def slug(condition: str, index: int) -> str:
    """File stem of flight ``index`` (1-based) of ``condition``: ``spring_damper_3``."""
    return f"{condition.lower().replace('-', '_').replace(' ', '_')}_{index}"


def protocol_flights(flights: int = 5, seed: int = 0, base: Optional[FlightConfig] = None
                     ) -> List[Tuple[str, FlightConfig, int]]:
    """``(condition, config, seed)`` of every flight, in the study's order."""
    if flights < 1:
        raise ValueError("flights must be >= 1")
    b = base if base is not None else FlightConfig()
    plan: List[Tuple[str, FlightConfig, int]] = []
    for name, (controller, fabric) in CONDITIONS.items():
        n = 1 if controller == "none" else flights
        cfg = b.with_(controller=controller, fabric=fabric)
        for _ in range(n):
            plan.append((name, cfg, flight_seed(seed, len(plan))))
    return plan


@dataclass
class ProtocolResult:
    """The flights of one protocol run, grouped by condition (study order)."""

    flights: Dict[str, List[FlightResult]] = field(default_factory=dict)
    seed: int = 0
    wall_time: float = 0.0

    @property
    def table(self) -> Dict[str, List[Cooperation]]:
        """``{condition: [Cooperation]}`` for the analysis tables."""
        return {name: [f.cooperation for f in fl] for name, fl in self.flights.items()}

    def stats(self) -> Dict[str, Tuple[float, float]]:
        """``{condition: (mu, sigma)}`` of the per-flight means (groups of 2+)."""
        out = {}
        for name, fl in self.flights.items():
            if len(fl) > 1:
                st = group_stats([f.cooperation for f in fl])
                out[name] = (st.mu, st.sigma)
        return out


def _run(item: Tuple[str, FlightConfig, int, Optional[str]]) -> Tuple[str, FlightResult]:
    name, cfg, s, scripts_dir = item
    return name, run_flight(cfg, s, scripts_dir)


def run_protocol(flights: int = 5, seed: int = 0, base: Optional[FlightConfig] = None,
                 jobs: int = 1, progress: bool = True,
                 on_flight: Optional[Callable[[str, FlightResult], None]] = None,
                 scripts_dir: Optional[PathLike] = None) -> ProtocolResult:
    """Fly the protocol (see the module docstring); ``jobs > 1`` runs the
    flights in that many processes (same results).  ``scripts_dir``: the
    directory of the Buzz controllers (default: see :func:`.flight.script_path`)."""
    sd = None if scripts_dir is None else os.fspath(scripts_dir)
    plan = [(name, cfg, s, sd) for name, cfg, s in protocol_flights(flights, seed, base)]
    for _, cfg, _, _ in plan:        # refuse before anything flies
        check_payload(cfg)
        script_path(cfg, sd)
    t0 = time.perf_counter()
    res = ProtocolResult({name: [] for name in CONDITIONS}, seed)
    bar: Any = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(plan), desc="fabric flights", unit="flight", leave=False)
    try:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                outcomes = ex.map(_run, plan)
                for name, fr in outcomes:
                    res.flights[name].append(fr)
                    if on_flight is not None:
                        on_flight(name, fr)
                    if bar is not None:
                        bar.update(1)
        else:
            for item in plan:
                name, fr = _run(item)
                res.flights[name].append(fr)
                if on_flight is not None:
                    on_flight(name, fr)
                if bar is not None:
                    bar.set_postfix_str(f"{name} rho={fr.cooperation.mean:+.2f}")
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    res.wall_time = time.perf_counter() - t0
    return res


def _flight_summary(name: str, index: int, fr: FlightResult) -> Dict[str, Any]:
    c = fr.cooperation
    return {"condition": name, "flight": index, "file": slug(name, index), "seed": fr.seed,
            "rho_x": c.rho_x, "rho_y": c.rho_y, "rho_mean": c.mean,
            "window": [fr.window_start, fr.window_end],
            "min_separation_m": fr.min_separation,
            "thrust_limited_steps": list(fr.thrust_limited_steps),
            "saturated_steps": list(fr.saturated_steps),
            "max_thrust_fraction": fr.max_thrust_fraction,
            "spacing_range_m": list(fr.spacing_range), "control_steps": fr.control_steps,
            "station": fr.station, "wall_time_s": fr.wall_time,
            "script_errors": list(fr.scripts_errors)}


def study_comparison(result: ProtocolResult, digits: int = 2) -> str:
    """Markdown: this run's per-flight means and mu/sigma beside the study's."""
    lines = ["| Condition | this run: (ρ̄x + ρ̄y)/2 | μ | σ | study: (ρ̄x + ρ̄y)/2 | μ | σ |",
             "|---|---|---|---|---|---|---|"]
    def cells(means: Sequence[float]) -> Tuple[str, str, str]:
        if not means:
            return "", "", ""
        text = ", ".join(f"{m:.{digits}f}" for m in means)
        if len(means) < 2:
            return text, "", ""
        arr = np.asarray(means, dtype=float)
        return text, f"{arr.mean():.{digits}f}", f"{arr.std(ddof=1):.{digits}f}"

    for name, fl in result.flights.items():
        ours = [f.cooperation.mean for f in fl]
        theirs = STUDY_MEANS.get(name, [])
        lines.append(f"| {name} | " + " | ".join(cells(ours)) + " | "
                     + " | ".join(cells(theirs)) + " |")
    return "\n".join(lines) + "\n"


def comparison_notes(result: ProtocolResult) -> str:
    """Markdown: what this emulated run shows and what it cannot (written
    below the table in ``comparison.md``)."""
    from .flight import controller_globals, flown_loop

    fl = next(iter(f for f in result.flights.values() if f))
    cfg = fl[0].config
    g = controller_globals(cfg.with_(controller="spring_damper"))
    loop = flown_loop(cfg)
    modes = (1.5, 2.0, 3.0)
    lim_sd = min(loop.stability_limit(g["k"], g["B"], lam) for lam in modes)
    lim_lj = min(loop.stability_limit(g["eps"], 0.0, lam) for lam in modes)
    base = result.flights.get("No Fabric", [])
    base_txt = (f"ρ̄ = {base[0].cooperation.mean:+.2f} for this run's seed" if base else "")
    return "\n".join([
        "## What this emulation shows, and what it cannot", "",
        "* **Nothing is fitted to Table I.** The level of ρ̄ follows from disturbance "
        "levels the study does not give and this emulation chooses: the arena's air "
        f"(turbulence σ = {cfg.turbulence[0] * cfg.wind_scale:g} m/s, gusts up to "
        f"{cfg.gust_peak * cfg.wind_scale:g} m/s, acting on the sheet"
        + (" and on the Crazyflies" if cfg.air_on_uavs else "") + "), each Crazyflie's own "
        f"disturbance force (σ = {cfg.uav_disturbance[0] * 1000:g} mN), the rotors' downwash "
        f"on the sheet ({cfg.downwash:g} × momentum theory), the fabric's mass "
        f"({cfg.fabric_mass * 1000:g} g). `pybuzz experiment fabric --design sensitivity` "
        "shows how ρ̄ moves with each of them.",
        "* **The formation output is read as a velocity setpoint.** The study gives a force "
        "law; here the force, times a gain of "
        f"{cfg.gain:g} (m/s)/N, is the velocity setpoint that the on-board controller "
        "tracks. With the study's closed forms (k, B critical for a force on the 27 g "
        "Crazyflie; `tuning = \"study\"`) that loop is not critically damped: its linear "
        "model (`loop.FlownLoop`) puts the triangle's breathing mode just past the "
        "stability limit at the default gain and a pair's at 1.4× (flown pairs agree), "
        "so the study's flights there ride on a slow oscillation. This run uses "
        f"`tuning = \"{cfg.tuning}\"`"
        + (f": k = {g['k']:.3f} 1/s, B = {g['B']:.3f}, ε = {g['eps']:.3f} 1/s (script "
           "units), the fastest no-overshoot response of the loop as flown; its linear "
           f"model goes unstable at {lim_sd:.1f}× the gain (spring-damper) and "
           f"{lim_lj:.1f}× (Lennard-Jones)." if cfg.tuning == "flown" else "."),
        "* **One baseline flight, and a confounded contrast.** As in the study, the "
        "No Fabric row is a single flight (" + base_txt + "); a single flight's ρ̄ "
        "varies by several tenths from seed to seed. And it differs from the other rows in "
        "two ways at once (no fabric *and* no formation controller), so the table cannot say "
        "whether the fabric couples the robots. `pybuzz experiment fabric --design "
        "factorial` flies fabric {with, without} × controller {none, SD, LJ} on common "
        "seeds and answers that with paired differences.",
        "* **An emulation.** Point-mass Crazyflies with the firmware's cascaded controller "
        "structure, a mass-spring cloth, an idealised motion capture and radio; no "
        "battery sag, rotor dynamics or estimator errors beyond the disturbance force.",
        ""])


def write_outputs(result: ProtocolResult, out: PathLike, plots: bool = True) -> Dict[str, Path]:
    """Write the tables, summary, raw trajectories and plots into ``out``."""
    d = Path(out)
    (d / "trajectories").mkdir(parents=True, exist_ok=True)
    paths: Dict[str, Path] = {}
    table = result.table
    paths["table.md"] = d / "table.md"
    paths["table.md"].write_text(markdown_table(table), encoding="utf-8")
    paths["table.csv"] = d / "table.csv"
    paths["table.csv"].write_text(csv_table(table), encoding="utf-8")
    paths["comparison.md"] = d / "comparison.md"
    paths["comparison.md"].write_text(study_comparison(result) + "\n" + comparison_notes(result),
                                      encoding="utf-8")
    flights = []
    for name, fl in result.flights.items():
        for i, fr in enumerate(fl, start=1):
            stem = slug(name, i)
            p = d / "trajectories" / f"{stem}.csv"
            write_csv(p, FlightLog(fr.t, fr.positions, list(fr.robots)))
            paths[f"trajectories/{stem}.csv"] = p
            flights.append(_flight_summary(name, i, fr))
    if plots:
        from ...analysis.plots import deviation_plot, trajectory_plot

        (d / "plots").mkdir(exist_ok=True)
        for name, fl in result.flights.items():
            for i, fr in enumerate(fl, start=1):
                stem = slug(name, i)
                sl = fr.window_slice()
                t, p = fr.t[sl], fr.positions[sl]
                c = fr.cooperation
                title = f"{name} {i}: ρ̄x = {c.rho_x:.2f}, ρ̄y = {c.rho_y:.2f}"
                for suffix, fn in (("trajectory", lambda q: trajectory_plot(
                        t, p, q, robots=fr.robots, every=2.0, title=title)),
                                   ("deviation_x", lambda q: deviation_plot(
                        t, p, q, axis=0, robots=fr.robots, title=title)),
                                   ("deviation_y", lambda q: deviation_plot(
                        t, p, q, axis=1, robots=fr.robots, title=title))):
                    q = d / "plots" / f"{stem}_{suffix}.png"
                    fn(q)
                    paths[f"plots/{stem}_{suffix}.png"] = q
    base = next(iter(fl for fl in result.flights.values() if fl))[0].config
    cfg = asdict(base)
    cfg.pop("controller")
    cfg.pop("fabric")
    summary = {
        "seed": result.seed, "wall_time_s": result.wall_time,
        "stats": {k: {"mu": mu, "sigma": s} for k, (mu, s) in result.stats().items()},
        "study": {k: {"rho_mean": vals,
                      **({"mu": float(np.mean(vals)), "sigma": float(np.std(vals, ddof=1))}
                         if len(vals) > 1 else {})}
                  for k, vals in STUDY_MEANS.items()},
        "flights": flights, "config": cfg}
    paths["summary.json"] = d / "summary.json"
    paths["summary.json"].write_text(json.dumps(summary, indent=2, default=_json_default) + "\n",
                                     encoding="utf-8")
    return paths


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
