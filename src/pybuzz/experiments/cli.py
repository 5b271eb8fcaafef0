"""``pybuzz experiment``: reproduce the studies in emulation.

::

    pybuzz experiment fabric [--design study|factorial] [--flights 5] [--seed S]
                             [--out DIR] [--jobs N]
                             [--fabric-mass KG] [--measured-payload]
                             [--station groundstation|direct] [--scripts DIR]
                             [--no-plots] [--no-progress]

``fabric`` runs the protocol of "Decentralized collaborative transport of
fabrics using micro-UAVs" (1 flight without fabric nor formation control,
``--flights`` spring-damper, ``--flights`` Lennard-Jones; 3 emulated
Crazyflies each) and writes the correlation table, per-controller mu and
sigma, plots and raw trajectories into ``--out`` (default
``fabric-results``); the table is also printed.  ``--design factorial``
flies instead the controlled 2 x 3 design (fabric with/without x controller
none/spring-damper/Lennard-Jones, ``--flights`` per cell on common seeds,
:mod:`pybuzz.experiments.fabric.factorial`) and writes ``factorial.csv``,
``factorial.md`` (printed too) and ``plots/factorial.png``.  A fabric heavier than the
fleet can lift is refused (exit status 2) before anything flies.

The module exposes :func:`add_parser` (registers ``experiment`` on an
``argparse`` sub-parsers object, with ``func=run``) and :func:`run`.
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
from typing import Optional, TextIO

from ..cliutil import UsageError, check_output_dir, positive_float, positive_int

__all__ = ["add_parser", "run"]


def add_parser(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]"
               ) -> argparse.ArgumentParser:
    """Register ``experiment`` (with its ``fabric`` sub-command), ``func=run``."""
    p = subparsers.add_parser("experiment", help="reproduce a study in emulation",
                              description="Reproduce a study's experiments with emulated "
                                          "vehicles.")
    sub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    sub.required = True
    f = sub.add_parser(
        "fabric", help="collaborative fabric transport by 3 Crazyflies (11 flights)",
        description="The fabric-transport protocol: 1 flight without fabric nor formation "
                    "control, N spring-damper and N Lennard-Jones flights of 3 emulated "
                    "Crazyflies; writes the correlation table, mu/sigma, plots and "
                    "trajectories.")
    f.add_argument("--design", choices=("study", "factorial", "sensitivity"), default="study",
                   help="study: the study's 1 + N + N protocol (default); factorial: fabric "
                        "{with, without} x controller {none, spring_damper, lennard_jones}, "
                        "N flights per cell on common seeds; sensitivity: one factor at a "
                        "time (--plan)")
    f.add_argument("--flights", type=positive_int, default=None,
                   help="flights per formation controller, or per cell of the factorial "
                        "design (default 5), or per level of the sensitivity plan (default: "
                        "the plan's seeds)")
    f.add_argument("--plan", default=None, metavar="TOML",
                   help="sensitivity plan (e.g. examples/fabric_sensitivity.toml; default: "
                        "the same plan built in)")
    f.add_argument("--seed", type=int, default=0,
                   help="protocol seed (default 0; with --design sensitivity it applies "
                        "together with --flights, else the plan's seeds are flown)")
    f.add_argument("--out", default="fabric-results", metavar="DIR",
                   help="output directory (default fabric-results)")
    f.add_argument("--jobs", type=positive_int, default=1,
                   help="flights run in parallel processes (default 1)")
    f.add_argument("--fabric-mass", type=positive_float, default=None, metavar="KG",
                   help="fabric mass in kg (default 0.020)")
    f.add_argument("--measured-payload", action="store_true",
                   help="use the measured 18 g payload per Crazyflie instead of the 15 g "
                        "specification")
    f.add_argument("--station", choices=("groundstation", "direct"), default="groundstation",
                   help="fly through the GroundStation and emulated Crazyflie links "
                        "(default) or set the bodies' setpoints directly")
    f.add_argument("--scripts", default=None, metavar="DIR",
                   help="directory of spring_damper.bzz and lennard_jones.bzz (default: "
                        "$PYBUZZ_SCRIPTS_DIR, else the Buzz scripts shipped with PyBuzz)")
    f.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace, *, stdout: Optional[TextIO] = None,
        stderr: Optional[TextIO] = None) -> int:
    """Execute ``pybuzz experiment ...``; returns the exit status."""
    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    if args.experiment != "fabric":       # pragma: no cover - argparse restricts it
        err.write(f"pybuzz experiment: unknown experiment {args.experiment!r}\n")
        return 2
    from .fabric.config import (CONTROLLERS, PAYLOAD_MEASURED, FlightConfig, PayloadTooHeavy,
                                check_payload)
    from .fabric.flight import script_path
    from .fabric.protocol import run_protocol, study_comparison, write_outputs
    from ..analysis.tables import markdown_table

    if args.design == "sensitivity":
        return _run_sensitivity(args, out, err)
    if args.flights is None:
        args.flights = 5
    if args.flights < 1 or args.jobs < 1:
        err.write("pybuzz experiment fabric: --flights and --jobs must be >= 1\n")
        return 2
    try:
        check_output_dir(args.out, "--out")
    except UsageError as exc:
        err.write(f"pybuzz experiment fabric: {exc}\n")
        return 2
    changes: dict[str, object] = {"station": args.station}
    if args.fabric_mass is not None:
        changes["fabric_mass"] = float(args.fabric_mass)
    if args.measured_payload:
        changes["payload_capacity"] = PAYLOAD_MEASURED
    try:
        base = FlightConfig(**changes)  # type: ignore[arg-type]
        check_payload(base)
        for controller in CONTROLLERS:
            script_path(base.with_(controller=controller), args.scripts)
    except (PayloadTooHeavy, ValueError, FileNotFoundError) as exc:
        err.write(f"pybuzz experiment fabric: {exc}\n")
        return 2
    if args.station == "groundstation" and importlib.util.find_spec("cflib") is None:
        err.write("pybuzz experiment fabric: the ground station flies through cflib: install "
                  "it (pip install 'pybuzz[crazyflie]') or use --station direct\n")
        return 2
    plots = not args.no_plots
    if plots and importlib.util.find_spec("matplotlib") is None:
        err.write("pybuzz experiment fabric: matplotlib is not installed: no plots "
                  "(pip install 'pybuzz[plot]')\n")
        plots = False
    if args.design == "factorial":
        from .fabric.factorial import factorial_markdown, run_factorial, write_factorial

        fres = run_factorial(args.flights, args.seed, base, jobs=args.jobs,
                             progress=not args.no_progress, scripts_dir=args.scripts)
        fpaths = write_factorial(fres, args.out, plots=plots)
        out.write(factorial_markdown(fres))
        n = sum(len(fl) for fl in fres.cells.values())
        out.write(f"\n{n} flights in {fres.wall_time:.1f} s; {len(fpaths)} files in "
                  f"{args.out}\n")
        return 0
    result = run_protocol(args.flights, args.seed, base, jobs=args.jobs,
                          progress=not args.no_progress, scripts_dir=args.scripts)
    paths = write_outputs(result, args.out, plots=plots)
    out.write(markdown_table(result.table))
    out.write("\n")
    out.write(study_comparison(result))
    w0, w1 = base.window_start, base.window_start + base.window
    out.write(f"\nEach flight is analysed from {w0:g} s to {w1:g} s: python -m pybuzz.analysis "
              f"-c NAME {args.out}/trajectories/FILE.csv ... --window {w0:g},{w1:g} computes "
              "the table from the trajectories.\n")
    worst = min(f.min_separation for fl in result.flights.values() for f in fl)
    limited = sum(f.thrust_limited for fl in result.flights.values() for f in fl)
    out.write(f"\n{sum(len(fl) for fl in result.flights.values())} flights in "
              f"{result.wall_time:.1f} s; closest approach {worst * 100:.1f} cm; "
              f"{limited} flight(s) at the thrust limit; {len(paths)} files in {args.out}\n")
    return 0


def _run_sensitivity(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """``--design sensitivity``: fly the plan, write and print the report."""
    import dataclasses

    from .fabric.sensitivity import load_plan, run_sensitivity, write_sensitivity

    if (args.flights is not None and args.flights < 1) or args.jobs < 1:
        err.write("pybuzz experiment fabric: --flights and --jobs must be >= 1\n")
        return 2
    try:
        plan = load_plan(args.plan)
        if args.flights is not None:
            from .fabric.config import flight_seed

            plan = dataclasses.replace(plan, seeds=tuple(flight_seed(args.seed, i)
                                                         for i in range(args.flights)),
                                       seed=args.seed)
        base = dict(plan.base)
        base.setdefault("station", args.station)      # the plan's own station wins
        if args.fabric_mass is not None:
            base["fabric_mass"] = float(args.fabric_mass)
        if args.measured_payload:
            from .fabric.config import PAYLOAD_MEASURED
            base["payload_capacity"] = PAYLOAD_MEASURED
        plan = dataclasses.replace(plan, base=tuple(sorted(base.items())))
        from .fabric.config import check_payload
        for _, _, _, cfg, _ in plan.flights():      # refuse before anything flies
            check_payload(cfg)
    except (OSError, ValueError) as exc:
        err.write(f"pybuzz experiment fabric: {exc}\n")
        return 2
    plots = not args.no_plots
    if plots and importlib.util.find_spec("matplotlib") is None:
        err.write("pybuzz experiment fabric: matplotlib is not installed: no plots\n")
        plots = False
    res = run_sensitivity(plan, jobs=args.jobs, progress=not args.no_progress)
    paths = write_sensitivity(res, args.out, plots=plots)
    from .fabric.sensitivity import sensitivity_markdown

    out.write(sensitivity_markdown(res))
    out.write(f"{len(paths)} files in {args.out}\n")
    return 0
