"""``pybuzz fly SCRIPT --uris URI [URI ...]``: fly a Buzz script on a swarm.

Crazyflie URIs (``radio://``, ``udp://``, ``usb://``, ``emu://N``) go through
cflib, MAVLink ones (``udpout:``, ``udpin:``, ``tcp:``, ``serial:``, or any
URI prefixed ``mavlink+``) through pymavlink.  ``emu://N`` vehicles are
created in-process (started on the x axis 0.5 m apart unless ``--start``
says otherwise) and, when all vehicles are emulated, flown on a virtual
clock.  A status line per vehicle is refreshed while flying; Ctrl-C lands
every vehicle.
"""
from __future__ import annotations

import argparse
import logging
import sys
from typing import Any, List, Optional, Sequence, TextIO

__all__ = ["add_parser", "run", "is_mavlink_uri"]

logger = logging.getLogger(__name__)


def is_mavlink_uri(uri: str) -> bool:
    """True for the MAVLink connection strings (same rule as ``pybuzz.links.open_link``)."""
    if uri.startswith("mavlink+"):
        return True
    return uri.split(":", 1)[0] in ("udpin", "udpout", "udp", "tcp", "serial") and "://" not in uri


def _floats(text: str, n: int, what: str) -> List[float]:
    try:
        vals = [float(c) for c in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers: {text!r}")
    if len(vals) != n:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers: {text!r}")
    return vals


def _xyz(text: str) -> List[float]:
    return _floats(text, 3, "a position")


def _box(text: str) -> List[float]:
    return _floats(text, 6, "the geofence")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``fly`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("fly", help="fly a Buzz script on Crazyflies / MAVLink vehicles",
                              description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("script", help="the Buzz script (.bzz or .bo)")
    p.add_argument("--uris", nargs="+", required=True, metavar="URI",
                   help="one URI per vehicle; vehicle k gets robot id k")
    p.add_argument("--rate", type=float, default=20.0, help="loop rate in Hz (default 20)")
    p.add_argument("--duration", type=float, default=30.0,
                   help="seconds of Buzz behaviour between take-off and landing (default 30)")
    p.add_argument("--range", dest="comm_range", type=float, default=2.0,
                   help="communication range in metres (default 2.0)")
    p.add_argument("--height", type=float, default=0.5, help="take-off height (m, default 0.5)")
    p.add_argument("--start", type=_xyz, action="append", default=[], metavar="X,Y,Z",
                   help="start position of each vehicle, in --uris order (repeatable; "
                        "needed for mocap marker assignment)")
    p.add_argument("--clock", choices=["auto", "wall", "virtual"], default="auto",
                   help="auto: virtual when every vehicle is emulated (default)")
    p.add_argument("--max-speed", type=float, default=1.0, help="speed clamp (m/s, default 1)")
    p.add_argument("--min-separation", type=float, default=0.3,
                   help="minimum distance between vehicles (m, default 0.3)")
    p.add_argument("--fence", type=_box, default=None, metavar="X0,Y0,Z0,X1,Y1,Z1",
                   help="geofence box (default -5,-5,0,5,5,2.5)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds a vehicle may take to answer (default 5)")
    p.add_argument("--skip-unreachable", action="store_true",
                   help="fly without the vehicles that do not answer (default: abort)")
    p.add_argument("--budget", type=int, default=5_000_000, metavar="N",
                   help="instructions each robot's VM may run per call (0: unlimited; "
                        "default 5000000): a runaway script stops, its vehicle lands")
    p.add_argument("--watchdog", type=float, default=None, metavar="S",
                   help="wall time (s) each robot's step may take (0: unlimited; default "
                        "0.1 s shared among the vehicles, at most 0.05 s each)")
    p.add_argument("--on-script-error", choices=["land", "hold"], default="land",
                   help="what a vehicle whose script failed does: hold 1 s then land "
                        "(default), or hold until the others land")
    p.add_argument("-I", "--include", action="append", default=[], metavar="DIR",
                   help="directory searched by include (repeatable)")
    p.set_defaults(func=run)
    return p


class _StatusPrinter:
    """Refreshes one status line per vehicle (in place on a terminal)."""

    def __init__(self, out: TextIO, every: int) -> None:
        self.out = out
        self.every = max(1, every)
        self.tty = out.isatty()
        self.lines = 0

    def log(self, rid: int, line: str) -> None:
        """A script's ``log()`` line, printed below the status block."""
        self.out.write(f"[R{rid}] {line}\n")
        self.lines = 0

    def __call__(self, gs: Any) -> None:
        if (gs.ticks - 1) % self.every:          # the first tick, then every `every`
            return
        rows = [f"t={gs.elapsed:7.2f}s  phase={gs.phase}"] + \
            [f"  {v.status_text()}" for v in gs.vehicles]
        if self.tty and self.lines:
            self.out.write(f"\x1b[{self.lines}F")
        for r in rows:
            self.out.write(("\x1b[2K" if self.tty else "") + r + "\n")
        self.lines = len(rows)
        self.out.flush()


def run(args: argparse.Namespace, out: Optional[TextIO] = None) -> int:
    """Fly; return the exit status (0 ok, 1 error, 130 interrupted)."""
    from ..errors import BuzzCompileError
    from ..links.base import LinkError
    from .safety import SafetyConfig
    from .station import GroundStation, GroundStationError

    stream = out if out is not None else sys.stdout
    uris: Sequence[str] = args.uris
    if args.start and len(args.start) != len(uris):
        stream.write(f"pybuzz fly: {len(args.start)} --start for {len(uris)} URIs\n")
        return 2
    fence = args.fence or [-5.0, -5.0, 0.0, 5.0, 5.0, 2.5]
    try:
        safety = SafetyConfig(fence_min=tuple(fence[:3]), fence_max=tuple(fence[3:]),
                              max_speed=args.max_speed, min_separation=args.min_separation)
    except ValueError as exc:
        stream.write(f"pybuzz fly: {exc}\n")
        return 2
    printer = _StatusPrinter(stream, every=int(round(args.rate / 4)) or 1)
    try:
        gs = GroundStation(args.script, comm_range=args.comm_range, rate_hz=args.rate,
                           clock=args.clock, safety=safety, takeoff_height=args.height,
                           connect_timeout=args.timeout,
                           on_connect_error="skip" if args.skip_unreachable else "raise",
                           include_path=args.include or None, status=printer,
                           log=lambda rid, line: printer.log(rid, line),
                           budget=args.budget or None, watchdog=args.watchdog,
                           on_script_error=args.on_script_error)
    except BuzzCompileError:
        raise                                    # the CLI prints compile errors itself
    except OSError as exc:
        stream.write(f"pybuzz fly: {exc}\n")
        return 1
    try:
        for k, uri in enumerate(uris):
            start = args.start[k] if args.start else None
            if is_mavlink_uri(uri):
                gs.add_mavlink(uri, start=start)
            else:
                if start is None and uri.startswith("emu://"):
                    start = [0.5 * k, 0.0, 0.0]
                gs.add_crazyflie(uri, start=start)
        report = gs.run(duration=args.duration)
    except KeyboardInterrupt:
        stream.write("pybuzz fly: interrupted, every vehicle landed\n")
        return 130
    except (LinkError, GroundStationError, ValueError, ImportError) as exc:
        stream.write(f"pybuzz fly: {exc}\n")
        return 1
    printer.lines = 0
    stream.write(gs.status_line() + "\n")
    if not report:
        stream.write(f"pybuzz fly: {len(report.failed)} of {len(gs.vehicles)} vehicles "
                     f"failed: {report}\n")
        return 1
    return 0
