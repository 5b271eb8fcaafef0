"""``pybuzz emulate crazyflie|mavlink``: serve emulated vehicles on loopback UDP.

* ``pybuzz emulate crazyflie --count N --port 19850 [--deck flow2]``: Crazyflie
  ``k`` answers cflib on ``udp://127.0.0.1:<port+k>``, so cflib's own examples
  fly it unchanged (``CFLIB_URI=udp://127.0.0.1:19850``);
* ``pybuzz emulate mavlink --count N --port 14560``: copter ``k`` (system id
  ``k+1``) listens on ``127.0.0.1:<port+k>`` for MAVProxy
  (``--master=udpout:127.0.0.1:14560``), QGroundControl (a UDP comm link to
  that server) or pymavlink (``mavlink_connection('udpout:127.0.0.1:14560')``,
  which must send first, e.g. a heartbeat); ``--out udp:HOST:PORT`` also
  pushes its telemetry to a ground station that listens (QGroundControl's
  14550, or a script's ``udpin:``), as a simulator's ``--out`` does.

Both serve until Ctrl-C.  Each printed line is one vehicle's connection string.
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading
from typing import Any, List, Optional

from ..cliutil import int_range, nonneg_float, port, positive_int

__all__ = ["add_parser", "run"]

logger = logging.getLogger(__name__)

_EPILOG = """\
crazyflie: --deck picks the expansion decks the emulated Crazyflie reports in
its deck.* parameters (repeatable or comma-separated: flow2, flow, zranger2,
multiranger, lighthouse4, locodeck, ledring, ai, or none; default flow2).
mavlink: MAVProxy --master=udpout:127.0.0.1:PORT, QGroundControl UDP link to
127.0.0.1:PORT, pymavlink mavlink_connection('udpout:127.0.0.1:PORT') (send a
heartbeat first); --out udp:127.0.0.1:14550 also pushes to a listening GCS.
"""

_DEFAULT_PORT = {"crazyflie": 19850, "mavlink": 14560}


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``emulate`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("emulate", help="serve emulated vehicles on loopback UDP",
                              epilog=_EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("vehicle", choices=["crazyflie", "mavlink"], help="vehicle type to emulate")
    p.add_argument("--count", type=positive_int, default=1, help="number of vehicles (default 1)")
    p.add_argument("--port", type=port, default=None,
                   help="UDP port of vehicle 0; vehicle k uses port+k "
                        "(default 19850 crazyflie, 14560 mavlink)")
    p.add_argument("--spacing", type=nonneg_float, default=0.5,
                   help="vehicles start this far apart (m, default 0.5; crazyflies on the x "
                        "axis, copters to the east)")
    p.add_argument("--protocol-version", type=int_range(4, 12), default=None,
                   help="crazyflie: CRTP protocol version to report (4..12, default 12; "
                        "<= 8 makes cflib use legacy setpoint encodings)")
    p.add_argument("--deck", action="append", default=None, metavar="DECK",
                   help="crazyflie: fitted expansion deck(s) (default flow2; 'none' for none)")
    p.add_argument("--system-id", type=int_range(1, 255), default=None,
                   help="mavlink: system id of copter 0; copter k has id+k (default 1)")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                   help="mavlink: home of copter 0 (degrees, metres above sea level; "
                        "default -35.363261,149.165230,584)")
    p.add_argument("--out", action="append", default=None, metavar="udp:HOST:PORT",
                   help="mavlink: also send each copter's telemetry to this listening "
                        "ground station (repeatable; loopback only)")
    p.set_defaults(func=run)
    return p


def _fail(message: str, status: int = 2) -> int:
    sys.stderr.write(f"pybuzz emulate: {message}\n")
    return status


def run(args: argparse.Namespace, stop: Optional[threading.Event] = None) -> int:
    """Serve until Ctrl-C (or until ``stop`` is set); return the exit status."""
    if args.count < 1:
        return _fail("--count must be at least 1")
    port = _DEFAULT_PORT[args.vehicle] if args.port is None else args.port
    if not 0 <= port <= 65535 - (args.count - 1) or (port == 0 and args.count > 1):
        return _fail(f"--port {port}: the ports {port}..{port + args.count - 1} "
                     "must lie in 1..65535")
    if args.vehicle == "crazyflie":
        for opt, val in (("--system-id", args.system_id), ("--home", args.home),
                         ("--out", args.out)):
            if val is not None:
                return _fail(f"{opt} applies to 'emulate mavlink' only")
        return _run_crazyflie(args, port, stop)
    for opt, val in (("--deck", args.deck), ("--protocol-version", args.protocol_version)):
        if val is not None:
            return _fail(f"{opt} applies to 'emulate crazyflie' only")
    return _run_mavlink(args, port, stop)


def _wait(stop: Optional[threading.Event]) -> None:
    ev = stop or threading.Event()
    try:
        while not ev.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass


def _run_crazyflie(args: argparse.Namespace, port: int,
                   stop: Optional[threading.Event]) -> int:
    from .emulated import EmulatedCrazyflie, EmulatorRunner, UdpCrazyflieServer
    from .emulated.decks import DEFAULT_DECKS, parse_decks
    version = 12 if args.protocol_version is None else args.protocol_version
    if not 4 <= version <= 12:
        return _fail(f"--protocol-version {version}: must be in 4..12")
    try:
        decks = DEFAULT_DECKS if args.deck is None else parse_decks(args.deck)
    except ValueError as exc:
        return _fail(f"--deck: {exc}")
    vehicles = [EmulatedCrazyflie(k, position=(k * args.spacing, 0.0, 0.0),
                                  protocol_version=version, decks=decks)
                for k in range(args.count)]
    server = UdpCrazyflieServer(vehicles, base_port=port)
    try:
        server.start()
    except OSError as exc:
        return _fail(f"cannot bind UDP ports {port}..{port + args.count - 1}: "
                     f"{exc.strerror or exc}", 1)
    runner = EmulatorRunner(vehicles).start()
    logger.info("decks fitted: %s", ", ".join(decks) or "none")
    for k in range(args.count):
        print(f"crazyflie {k}: {server.uri(k)}", flush=True)
    try:
        _wait(stop)
    finally:
        runner.stop()
        server.stop()
    return 0


def _parse_out(spec: str) -> str:
    """``udp:HOST:PORT`` (or ``HOST:PORT``) -> pymavlink's ``udpout:HOST:PORT``."""
    text = spec
    for prefix in ("udpout:", "udp:"):
        if spec.startswith(prefix):
            text = spec[len(prefix):]
            break
    host, _, port_text = text.rpartition(":")
    if not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ValueError(f"--out {spec}: expected udp:HOST:PORT")
    if not (host.startswith("127.") or host == "localhost"):
        raise ValueError(f"--out {spec}: the emulator talks to loopback addresses only")
    return f"udpout:{host}:{int(port_text)}"


def _run_mavlink(args: argparse.Namespace, port: int, stop: Optional[threading.Event]) -> int:
    try:
        from .emulated.mavlink_copter import DEFAULT_HOME, EmulatedCopter
    except ImportError:
        return _fail("pymavlink is not installed (pip install 'pybuzz[mavlink]')", 1)
    sysid = 1 if args.system_id is None else args.system_id
    if not 1 <= sysid <= 255 - (args.count - 1):
        return _fail(f"--system-id {sysid}: the ids {sysid}..{sysid + args.count - 1} "
                     "must lie in 1..255")
    home = DEFAULT_HOME
    if args.home is not None:
        try:
            lat, lon, alt = (float(v) for v in args.home.split(","))
        except ValueError:
            return _fail(f"--home {args.home}: expected LAT,LON,ALT")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return _fail(f"--home {args.home}: latitude or longitude out of range")
        home = (lat, lon, alt)
    try:
        outs = [_parse_out(s) for s in (args.out or [])]
    except ValueError as exc:
        return _fail(str(exc))
    copters: List[Any] = []
    try:
        for k in range(args.count):
            copters.append(EmulatedCopter(port + k, system_id=sysid + k, origin=home,
                                          start_east=k * args.spacing, outputs=outs))
    except OSError as exc:
        for c in copters:
            c.stop()
        return _fail(f"cannot bind UDP port {port + len(copters)}: {exc.strerror or exc}", 1)
    for c in copters:
        c.start()
    for k, c in enumerate(copters):
        print(f"copter {k}: {c.uri} (system id {c.system_id})", flush=True)
    try:
        _wait(stop)
    finally:
        for c in copters:
            c.stop()
    return 0
