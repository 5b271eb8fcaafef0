"""``pybuzz emulate crazyflie``: the subcommand serves cflib over loopback UDP."""
from __future__ import annotations

import argparse
import io
import threading
from contextlib import redirect_stdout

import pytest

from links_helpers import free_udp_port, wait_for


def test_emulate_subcommand_serves_cflib() -> None:
    pytest.importorskip("cflib")
    from pybuzz.links import cli_emulate
    from pybuzz.links.crazyflie import CrazyflieLink
    parser = argparse.ArgumentParser(prog="pybuzz")
    cli_emulate.add_parser(parser.add_subparsers(dest="command"))
    port = free_udp_port()
    args = parser.parse_args(["emulate", "crazyflie", "--count", "2", "--port", str(port)])
    stop = threading.Event()
    out = io.StringIO()
    rc = []
    with redirect_stdout(out):
        th = threading.Thread(target=lambda: rc.append(args.func(args, stop)), daemon=True)
        th.start()
        assert wait_for(lambda: out.getvalue().count("\n") == 2, 2.0)
    assert out.getvalue() == (f"crazyflie 0: udp://127.0.0.1:{port}\n"
                              f"crazyflie 1: udp://127.0.0.1:{port + 1}\n")
    try:
        with CrazyflieLink(f"udp://127.0.0.1:{port + 1}", light=False) as link:
            assert wait_for(lambda: abs(link.state.position[0] - 0.5) < 1e-6, 1.0)
            assert link.get_param("stabilizer.estimator") == "2"
            assert link.get_param("deck.bcFlow2") == "1"           # the default deck
            assert link.get_param("deck.bcLighthouse4") == "0"
    finally:
        stop.set()
        th.join(3.0)
    assert rc == [0]
