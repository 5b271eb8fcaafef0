"""``pybuzz fly`` (the subcommand module; the lead wires it into pybuzz.cli)."""
from __future__ import annotations

import argparse
import io

import pytest

from gs_helpers import TRIANGLE

pytest.importorskip("cflib")

from pybuzz.groundstation import cli_fly  # noqa: E402


def parse(argv):
    p = argparse.ArgumentParser(prog="pybuzz")
    cli_fly.add_parser(p.add_subparsers(dest="command"))
    return p.parse_args(argv)


def test_uri_kinds() -> None:
    assert cli_fly.is_mavlink_uri("udpout:127.0.0.1:14551")
    assert cli_fly.is_mavlink_uri("mavlink+udp://127.0.0.1:14551")
    assert cli_fly.is_mavlink_uri("tcp:127.0.0.1:5760")
    assert not cli_fly.is_mavlink_uri("udp://127.0.0.1:19850")
    assert not cli_fly.is_mavlink_uri("emu://3")
    assert not cli_fly.is_mavlink_uri("radio://0/80/2M/E7E7E7E701")


def test_fly_emulated_swarm(emu_index) -> None:
    idx = [emu_index() for _ in range(3)]
    uris = [f"emu://{i}" for i in idx]
    args = parse(["fly", TRIANGLE, "--uris", *uris, "--duration", "4", "--rate", "20",
                  "--range", "2.0", "--start", "0,0,0", "--start", "1.2,0,0",
                  "--start", "0.3,0.9,0"])
    assert args.func is cli_fly.run
    out = io.StringIO()
    assert cli_fly.run(args, out=out) == 0
    text = out.getvalue()
    lines = text.splitlines()
    assert lines[0] == "t=   0.00s  phase=takeoff"
    # emu://N flies as robot N
    assert lines[1].startswith(f"  R{idx[0]} taking off (+0.00,+0.00,+0.00) mocap=tracking")
    assert any(line.startswith(f"  R{idx[2]} flying ") for line in lines)
    final = lines[-1]
    assert final.count("landed") == 3 and final.count("[landing requested]") == 3


def test_fly_argument_errors() -> None:
    out = io.StringIO()
    args = parse(["fly", TRIANGLE, "--uris", "emu://1", "emu://2", "--start", "0,0,0"])
    assert cli_fly.run(args, out=out) == 2
    assert out.getvalue() == "pybuzz fly: 1 --start for 2 URIs\n"
    with pytest.raises(SystemExit):
        parse(["fly", TRIANGLE, "--uris", "emu://1", "--start", "0,0"])
    with pytest.raises(SystemExit):
        parse(["fly", TRIANGLE, "--uris", "emu://1", "--fence", "0,0,0,0.1,1,1"])
    with pytest.raises(SystemExit):
        parse(["fly", TRIANGLE, "--uris", "emu://x"])
    out = io.StringIO()
    args = parse(["fly", TRIANGLE, "--uris", "emu://1", "--height", "10"])
    assert cli_fly.run(args, out=out) == 2
    assert out.getvalue() == ("pybuzz fly: --height 10 is outside the geofence (z from 0 to "
                              "2.5 m with a 0.1 m margin; see --fence)\n")


def test_fly_unreachable_vehicle_exit_status(emu_index) -> None:
    from pybuzz.links.emulated import EmulatedCrazyflie, driver
    mute = EmulatedCrazyflie(emu_index(), responsive=False)
    driver.attach(mute)
    try:
        out = io.StringIO()
        args = parse(["fly", TRIANGLE, "--uris", f"emu://{mute.index}", "--timeout", "0.5",
                      "--start", "0,0,0"])
        assert cli_fly.run(args, out=out) == 1
        assert out.getvalue() == f"pybuzz fly: emu://{mute.index}: no answer within 0.5 s\n"
    finally:
        driver.detach(mute.index)
