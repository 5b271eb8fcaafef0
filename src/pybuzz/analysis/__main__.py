"""``python -m pybuzz.analysis``: the study's table (and figures) from
motion-capture CSV logs.

::

    python -m pybuzz.analysis -c "No Fabric" nofab.csv \\
        -c Spring-Damper sd1.csv sd2.csv -c Lennard-Jones lj1.csv \\
        [--window 5,12 | --duration 7 [--min-height 0.5]] [--csv table.csv] [--plots DIR]

Each ``-c NAME FILE...`` names a condition and its flights (CSV format:
:mod:`pybuzz.analysis.mocap`).  ``--window START,END`` analyses that time
window of every flight (``pybuzz experiment fabric`` analyses ``5,12``: its
table is reproduced from its trajectories with it); without it the
steadiest ``--duration``-second window of translation is searched.  The Markdown table goes to standard output;
``--csv`` also writes the CSV table; ``--plots DIR`` writes, per flight, the
trajectory and x/y deviation PNGs of its translation window.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Optional, Sequence

from .mocap import flight_cooperation, load_csv, translation_window
from .plots import deviation_plot, trajectory_plot
from .tables import csv_table, markdown_table


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START,END in seconds, got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
        raise argparse.ArgumentTypeError(f"expected 0 <= START < END, got {text!r}")
    return a, b


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m pybuzz.analysis``; returns the exit status."""
    from ..cliutil import Parser, positive_float  # noqa: I001 - the CLI helpers, lazily

    ap = Parser(prog="python -m pybuzz.analysis",
                description="Cooperation table of fabric-transport flights.")
    ap.add_argument("-c", "--condition", nargs="+", action="append", required=True,
                    metavar=("NAME", "FILE"), help="a condition name followed by its CSV logs")
    ap.add_argument("--window", type=_window, default=None, metavar="START,END",
                    help="analyse this time window of every flight, in seconds (pybuzz "
                         "experiment fabric uses 5,12; default: the steadiest --duration "
                         "seconds of translation)")
    ap.add_argument("--duration", type=positive_float, default=7.0,
                    help="length of the searched window (s), default 7")
    ap.add_argument("--min-height", type=float, default=None,
                    help="only windows with every robot above this height (m)")
    ap.add_argument("--csv", type=Path, default=None, help="also write the CSV table here")
    ap.add_argument("--plots", type=Path, default=None, help="write PNG figures to this directory")
    args = ap.parse_args(argv)
    from ..cliutil import UsageError, check_output_dir, check_output_file

    try:
        if args.csv is not None:
            check_output_file(str(args.csv), "--csv")
        if args.plots is not None:
            check_output_dir(str(args.plots), "--plots")
    except UsageError as exc:
        sys.stderr.write(f"python -m pybuzz.analysis: {exc}\n")
        return 2
    results = {}
    for group in args.condition:
        if len(group) < 2:
            ap.error(f"condition {group[0]!r} has no log file")
        name, files = group[0], group[1:]
        results[name] = []
        for k, f in enumerate(files, start=1):
            try:
                flight = load_csv(f)
                if args.window is not None:
                    start, duration = args.window[0], args.window[1] - args.window[0]
                else:
                    duration = args.duration
                    start = translation_window(flight, duration, args.min_height)
            except OSError as exc:
                sys.stderr.write(f"python -m pybuzz.analysis: {f}: {exc.strerror or exc}\n")
                return 1
            except ValueError as exc:
                sys.stderr.write(f"python -m pybuzz.analysis: {f}: {exc}\n")
                return 1
            results[name].append(flight_cooperation(flight, start, duration))
            if args.plots is not None:
                args.plots.mkdir(parents=True, exist_ok=True)
                w = flight.window(start, duration)
                stem = f"{name.replace(' ', '_')}_{k}"
                trajectory_plot(w.t, w.positions, args.plots / f"{stem}_trajectory.png",
                                robots=w.robots, title=f"{name} #{k}")
                for axis in (0, 1):
                    deviation_plot(w.t, w.positions, args.plots / f"{stem}_deviation_{'xy'[axis]}.png",
                                   axis=axis, robots=w.robots)
    sys.stdout.write(markdown_table(results))
    if args.csv is not None:
        args.csv.write_text(csv_table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
