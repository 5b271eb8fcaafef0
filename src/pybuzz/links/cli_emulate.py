"""``pybuzz emulate crazyflie --count N --port 19850``: serve emulated Crazyflies.

Vehicle ``k`` answers on ``udp://127.0.0.1:<port+k>`` (cflib's UDP driver) until
Ctrl-C, so cflib's own examples fly it unchanged.
"""
from __future__ import annotations

import argparse
import logging
import threading
from typing import Any, Optional

from ..cliutil import int_range, nonneg_float, port, positive_int

__all__ = ["add_parser", "run"]

logger = logging.getLogger(__name__)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``emulate`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("emulate", help="serve emulated vehicles on loopback UDP",
                              description="Serve emulated Crazyflies on loopback UDP: vehicle "
                                          "k answers on udp://127.0.0.1:PORT+k until Ctrl-C, "
                                          "so that cflib's own examples fly it.")
    p.add_argument("vehicle", choices=["crazyflie"], help="vehicle type to emulate")
    p.add_argument("--count", type=positive_int, default=1, help="number of vehicles (default 1)")
    p.add_argument("--port", type=port, default=19850,
                   help="UDP port of vehicle 0; vehicle k uses port+k (default 19850)")
    p.add_argument("--spacing", type=nonneg_float, default=0.5,
                   help="vehicles start on the x axis this far apart (m, default 0.5)")
    p.add_argument("--protocol-version", type=int_range(4, 12), default=12,
                   help="CRTP protocol version to report (4..12; <= 8 makes cflib use "
                        "legacy setpoint encodings; default 12)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace, stop: Optional[threading.Event] = None) -> int:
    """Serve until Ctrl-C (or until ``stop`` is set); return the exit status."""
    from .emulated import EmulatedCrazyflie, EmulatorRunner, UdpCrazyflieServer
    if args.count < 1:
        print("pybuzz emulate: --count must be at least 1")
        return 2
    vehicles = [EmulatedCrazyflie(k, position=(k * args.spacing, 0.0, 0.0),
                                  protocol_version=args.protocol_version)
                for k in range(args.count)]
    server = UdpCrazyflieServer(vehicles, base_port=args.port)
    try:
        server.start()
    except OSError as exc:
        print(f"pybuzz emulate: cannot bind UDP ports {args.port}..{args.port + args.count - 1}: "
              f"{exc.strerror or exc}")
        return 1
    runner = EmulatorRunner(vehicles).start()
    for k in range(args.count):
        print(f"crazyflie {k}: {server.uri(k)}", flush=True)
    ev = stop or threading.Event()
    try:
        while not ev.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        runner.stop()
        server.stop()
    return 0
