"""``pybuzz fly SCRIPT --uris URI [URI ...]``: fly a Buzz script on a swarm.

Crazyflie URIs (``radio://``, ``udp://``, ``usb://``, ``emu://N``) go through
cflib, MAVLink ones (``udpout:``, ``udpin:``, ``tcp:``, ``serial:``, or any
URI prefixed ``mavlink+``) through pymavlink.  ``emu://N`` vehicles are
created in-process (started on the x axis 0.5 m apart unless ``--start``
says otherwise) and, when all vehicles are emulated, flown on a virtual
clock.  A status line per vehicle is refreshed while flying; the script's
``log()`` lines are printed as ``[R<id>] ...``; Ctrl-C lands every vehicle.
Errors are one line on standard error (cflib's own log lines only with
``pybuzz -vv``).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from typing import Any, List, Optional, Sequence, TextIO

from ..cliutil import nonneg_float, positive_float

__all__ = ["add_parser", "run", "is_mavlink_uri"]

logger = logging.getLogger(__name__)

#: The description shown by ``pybuzz fly --help`` (plain text).
DESCRIPTION = (
    "Fly a Buzz script on a swarm. Crazyflie URIs (radio://, udp://, usb://, emu://N) go "
    "through cflib, MAVLink ones (udpout:, udpin:, tcp:, serial:, or any URI prefixed "
    "mavlink+) through pymavlink. emu://N vehicles are emulated in-process (started on "
    "the x axis 0.5 m apart unless --start says otherwise) and, when all vehicles are "
    "emulated, flown on a virtual clock. A status line per vehicle is refreshed while "
    "flying, the script's log() lines are printed as [R<id>] ...; Ctrl-C lands every "
    "vehicle.")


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
    box = _floats(text, 6, "the geofence")
    if any(box[i + 3] - box[i] <= 0.2 for i in range(3)):
        raise argparse.ArgumentTypeError(
            f"the geofence X0,Y0,Z0,X1,Y1,Z1 needs X1 > X0, Y1 > Y0 and Z1 > Z0 (by more than "
            f"twice its 0.1 m margin), got {text!r}")
    return box


_CF_SCHEMES = ("radio://", "udp://", "usb://", "emu://", "debug://")


def _uri(text: str) -> str:
    """An argparse ``type``: a Crazyflie or MAVLink URI, checked before anything connects."""
    if is_mavlink_uri(text):
        return text
    if text.startswith("emu://"):
        if not text[len("emu://"):].isdigit():
            raise argparse.ArgumentTypeError(
                f"{text!r}: an emulated Crazyflie is emu://N with N a number (emu://0, emu://1, ...)")
        return text
    if not text.startswith(_CF_SCHEMES):
        raise argparse.ArgumentTypeError(
            f"{text!r}: not a vehicle URI (radio://0/80/2M/E7E7E7E701, udp://HOST:PORT, usb://0, "
            "emu://N, or a MAVLink connection string such as udpout:127.0.0.1:14551)")
    return text


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``fly`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("fly", help="fly a Buzz script on Crazyflies / MAVLink vehicles",
                              description=DESCRIPTION)
    p.add_argument("script", help="the Buzz script (.bzz or .bo)")
    p.add_argument("--uris", nargs="+", required=True, metavar="URI", type=_uri,
                   help="one URI per vehicle; vehicle k gets robot id k")
    p.add_argument("--rate", type=positive_float, default=20.0, help="loop rate in Hz")
    p.add_argument("--duration", type=positive_float, default=30.0,
                   help="seconds of Buzz behaviour between take-off and landing")
    p.add_argument("--range", dest="comm_range", type=positive_float, default=2.0,
                   help="communication range in metres")
    p.add_argument("--height", type=positive_float, default=0.5,
                   help="take-off height in metres (inside the geofence)")
    p.add_argument("--start", type=_xyz, action="append", default=[], metavar="X,Y,Z",
                   help="start position of each vehicle, in --uris order (repeatable; "
                        "needed for mocap marker assignment; default: emu://N vehicles on "
                        "the x axis 0.5 m apart, others from their own position)")
    p.add_argument("--clock", choices=["auto", "wall", "virtual"], default="auto",
                   help="auto: virtual when every vehicle is emulated")
    p.add_argument("--max-speed", type=positive_float, default=1.0, help="speed clamp (m/s)")
    p.add_argument("--min-separation", type=nonneg_float, default=0.3,
                   help="minimum distance between vehicles (m)")
    p.add_argument("--fence", type=_box, default=None, metavar="X0,Y0,Z0,X1,Y1,Z1",
                   help="geofence box in metres (default: -5,-5,0,5,5,2.5)")
    p.add_argument("--timeout", type=positive_float, default=5.0,
                   help="seconds a vehicle may take to answer")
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


def explain_link_error(text: str) -> str:
    """A cflib connection failure in words a user can act on."""
    if "No module named 'cflib'" in text:
        return "Crazyflie URIs need cflib: pip install 'pybuzz[crazyflie]'"
    if "No module named 'pymavlink'" in text:
        return "MAVLink URIs need pymavlink: pip install 'pybuzz[mavlink]'"
    if "Cannot find a Crazyradio Dongle" in text:
        return (text.split(": ", 1)[0] + ": no Crazyradio dongle found (plug one in; "
                "emu://N flies an emulated Crazyflie)")
    if "Error communicating with the Crazyflie" in text and "udp://" in text:
        return (text.split(": ", 1)[0] + ": nothing answers on this UDP port (is "
                "'pybuzz emulate crazyflie' running there?)")
    if "Could not open usb://" in text:
        return text.split(": ", 1)[0] + ": no Crazyflie connected by USB"
    if "No driver found or malformed URI" in text:
        return text.split(": ", 1)[0] + ": malformed URI"
    return text


_ROBOT_TAG = re.compile(r"\[R\d+\] ")


class _FlyLogFilter(logging.Filter):
    """Each problem once: drops the station's connection-failure records when
    the failure is reported as the command's error anyway, the hub's copy of a
    script error (the station reports it), and the same message about another
    vehicle (remembered in :attr:`repeats`, summed up at the end)."""

    def __init__(self, reraised: bool) -> None:
        super().__init__()
        self.reraised = reraised
        #: first vehicle name of each message -> the other vehicles it was about
        self.repeats: dict[str, list[str]] = {}
        self._seen: dict[tuple[str, str], str] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args if isinstance(record.args, tuple) else ()
        if any(type(a).__name__ == "RobotError" for a in args):
            return False
        if self.reraised and any(isinstance(a, BaseException) for a in args):
            return False
        if record.levelno >= logging.WARNING and args and isinstance(args[0], str) \
                and record.msg.startswith("%s: "):
            rest = _ROBOT_TAG.sub("", record.msg % (("",) + args[1:]))
            key = (record.msg, rest)
            first = self._seen.get(key)
            if first is None:
                self._seen[key] = args[0]
                return True
            others = self.repeats.setdefault(first, [])
            if args[0] not in others:
                others.append(args[0])
            return False
        return True


class _LogSetup:
    """While flying: pybuzz's warnings as ``pybuzz fly: ...`` lines on ``err``,
    cflib's own log kept out (shown with ``pybuzz -vv``)."""

    def __init__(self, err: TextIO, verbose: int, reraised: bool) -> None:
        self.handler = logging.StreamHandler(err)
        self.handler.setFormatter(logging.Formatter("pybuzz fly: %(message)s"))
        self.filter = _FlyLogFilter(reraised)
        self.handler.addFilter(self.filter)
        self.err = err
        self.handler.setLevel(logging.INFO if verbose else logging.WARNING)
        self.verbose = verbose
        self.saved: list[tuple[logging.Logger, int, bool]] = []

    def __enter__(self) -> "_LogSetup":
        pb = logging.getLogger("pybuzz")
        cf = logging.getLogger("cflib")
        self.saved = [(pb, pb.level, pb.propagate), (cf, cf.level, cf.propagate)]
        pb.addHandler(self.handler)
        pb.propagate = False
        if pb.level == logging.NOTSET or pb.level > self.handler.level:
            pb.setLevel(self.handler.level)
        if self.verbose < 2:
            cf.setLevel(logging.CRITICAL + 1)
        return self

    def __exit__(self, *exc: Any) -> None:
        logging.getLogger("pybuzz").removeHandler(self.handler)
        for first, others in self.filter.repeats.items():
            self.err.write(f"pybuzz fly: {', '.join(others)}: the same as {first}\n")
        for lg, level, prop in self.saved:
            lg.setLevel(level)
            lg.propagate = prop


def _warn_undefined(script: str, include: Optional[List[str]], errs: TextIO) -> None:
    """Warn about calls to globals that neither the script, the VM nor the
    robot I/O contract's hooks define (a typo, a hook the station lacks)."""
    from ..compiler import compile_file
    from ..compiler.lint import builtin_names, undefined_calls
    from ..errors import BuzzError
    from ..robot import HOOK_NAMES, SENSOR_GLOBALS

    if script.endswith(".bo"):
        return
    try:
        data = compile_file(script, include_path=include)
    except (BuzzError, OSError):
        return                      # reported when the station compiles it
    provided = builtin_names() | {c for c, _, _ in HOOK_NAMES} | set(SENSOR_GLOBALS)
    for u in undefined_calls(data, provided):
        errs.write(f"pybuzz fly: {u}\n")


def run(args: argparse.Namespace, out: Optional[TextIO] = None,
        err: Optional[TextIO] = None) -> int:
    """Fly; return the exit status (0 ok, 1 error, 2 usage error, 130 interrupted).

    Status lines and ``log()`` lines go to ``out`` (standard output), errors
    to ``err`` (standard error; ``out`` when only ``out`` is given)."""
    from ..cliutil import CommandError, check_input_file
    from ..errors import BuzzCompileError
    from ..links.base import LinkError
    from .safety import SafetyConfig
    from .station import GroundStation, GroundStationError

    stream = out if out is not None else sys.stdout
    errs = err if err is not None else (out if out is not None else sys.stderr)
    uris: Sequence[str] = args.uris
    if args.start and len(args.start) != len(uris):
        errs.write(f"pybuzz fly: {len(args.start)} --start for {len(uris)} URIs\n")
        return 2
    fence = args.fence or [-5.0, -5.0, 0.0, 5.0, 5.0, 2.5]
    if not fence[2] < args.height <= fence[5] - 0.1:
        errs.write(f"pybuzz fly: --height {args.height:g} is outside the geofence "
                   f"(z from {fence[2]:g} to {fence[5]:g} m with a 0.1 m margin; see --fence)\n")
        return 2
    try:
        safety = SafetyConfig(fence_min=tuple(fence[:3]), fence_max=tuple(fence[3:]),
                              max_speed=args.max_speed, min_separation=args.min_separation)
        check_input_file(args.script)
    except ValueError as exc:
        errs.write(f"pybuzz fly: {exc}\n")
        return 2
    except CommandError as exc:
        errs.write(f"pybuzz fly: {exc}\n")
        return 1
    _warn_undefined(args.script, args.include or None, errs)
    printer = _StatusPrinter(stream, every=int(round(args.rate / 4)) or 1)
    with _LogSetup(errs, int(getattr(args, "verbose", 0) or 0), not args.skip_unreachable):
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
            errs.write(f"pybuzz fly: {exc}\n")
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
            errs.write("pybuzz fly: interrupted, every vehicle landed\n")
            return 130
        except (LinkError, GroundStationError, ValueError, ImportError) as exc:
            errs.write(f"pybuzz fly: {explain_link_error(str(exc))}\n")
            return 1
    printer.lines = 0
    stream.write(gs.status_line() + "\n")
    if not report:
        errs.write(f"pybuzz fly: {len(report.failed)} of {len(gs.vehicles)} vehicles "
                   f"failed: {report}\n")
        return 1
    return 0
