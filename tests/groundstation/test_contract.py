"""One script, one meaning: the robot I/O contract under every host.

The same script and seed give the same commands under ``pybuzz swarm``'s
kinematic bodies and through the ground station with emulated Crazyflies;
every shipped script runs under both.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest

import pybuzz
from pybuzz.cli import build_parser
from pybuzz.hub.cli import Kinematics
from pybuzz.robot import Command

pytest.importorskip("cflib")

from pybuzz.groundstation import GroundStation  # noqa: E402

SHIPPED = sorted((Path(pybuzz.__file__).parent / "buzz_scripts").glob("*.bzz")) or \
    sorted((Path(__file__).parents[2] / "buzz_scripts").glob("*.bzz"))

#: commands that depend only on the step count and math.rng (not on the bodies)
SCRIPT = """
steps = 0
function init() {}
function step() {
  steps = steps + 1
  var r = math.rng.uniform(-0.1, 0.1)
  if (steps % 7 == 0) { velocity(r, -r) }
  else if (steps % 5 == 0) { set_velocity(0.0, r, 0.0) }
  else if (steps % 11 == 0) { hover() }
  else { uav_moveto(r, 0.05 * id) }
}
"""
STARTS = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]
STEPS = 40


def swarm_commands(seed: int) -> Dict[int, List[Command]]:
    hub = pybuzz.CommHub(comm_range=2.0)
    hub.spawn(range(3), SCRIPT, seed=seed)
    body = Kinematics(np.array(STARTS), dt=0.05, max_speed=1.0, scale=1.0)
    out: Dict[int, List[Command]] = {rid: [] for rid in range(3)}
    for _ in range(STEPS):
        hub.step(body.pos, velocities=body.last_vel, status=body.status)
        for k, rid in enumerate(hub.ids):
            cmds = hub.commands(rid)
            out[rid] += cmds
            body.command(k, cmds)
        body.advance()
    return out


def station_commands(emu_index, seed: int) -> Dict[int, List[Command]]:
    gs = GroundStation(SCRIPT, comm_range=2.0, vm_kwargs={"seed": seed})
    for k, s in enumerate(STARTS):
        gs.add_crazyflie(f"emu://{emu_index()}", start=s, robot_id=k)
    gs.connect()
    gs.takeoff()
    gs.fly(STEPS * gs.dt - 1e-6)
    gs.land_all()
    gs.close()
    return {v.robot_id: v.history for v in gs.vehicles}


def test_same_script_and_seed_give_the_same_commands_in_swarm_and_in_flight(emu_index) -> None:
    swarm = swarm_commands(seed=5)
    flight = station_commands(emu_index, seed=5)
    for rid in range(3):
        assert len(swarm[rid]) == STEPS
        assert flight[rid] == swarm[rid]
    assert swarm[0][6] == Command("set_velocity", swarm[0][6].args)      # velocity() alias
    assert len(swarm[0][6].args) == 2
    assert swarm_commands(seed=6) != swarm


@pytest.mark.parametrize("script", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_script_runs_under_pybuzz_swarm(script: Path, capsys) -> None:
    args = build_parser().parse_args(["swarm", str(script), "--robots", "6", "--steps", "30",
                                      "--no-progress"])
    assert args.func(args) == 0
    assert " 0 failed;" in capsys.readouterr().err


@pytest.mark.flight
@pytest.mark.parametrize("script", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_script_flies_with_emulated_crazyflies(script: Path, emu_index) -> None:
    gs = GroundStation(str(script), comm_range=2.0, log=lambda rid, line: None,
                       status=lambda g: None)
    for k, s in enumerate(STARTS):
        gs.add_crazyflie(f"emu://{emu_index()}", start=s, robot_id=k)
    report = gs.run(duration=3)
    assert report, report
    assert gs.hub is not None and gs.hub.errors == []


def test_pybuzz_fly_exits_1_when_a_vehicle_failed(emu_index, tmp_path) -> None:
    script = tmp_path / "one_bad.bzz"
    script.write_text("function init() {}\nfunction step() { if (id == 1) { nope() } hover() }\n")
    args = build_parser().parse_args(["fly", str(script), "--uris", f"emu://{emu_index()}",
                                      "emu://1", "--duration", "2"])
    out = io.StringIO()
    from pybuzz.groundstation import cli_fly
    assert cli_fly.run(args, out=out) == 1
    last = out.getvalue().splitlines()[-1]
    assert last.startswith("pybuzz fly: 1 of 2 vehicles failed: ")
    assert "R1 landed (script error: " in last
