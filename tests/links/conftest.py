"""Fixtures for the link tests: emulated vehicles on loopback only."""
from __future__ import annotations

from typing import Iterator, List

import pytest


@pytest.fixture
def emu_swarm(request) -> Iterator[List]:
    """Three emulated Crazyflies attached as emu://100.. and stepped in real time."""
    pytest.importorskip("cflib")
    from pybuzz.links.emulated import EmulatedCrazyflie, EmulatorRunner
    from pybuzz.links.emulated import driver
    from pybuzz.links.crazyflie import init_cflib
    init_cflib()
    vs = [EmulatedCrazyflie(100 + k, position=(0.5 * k, 0.0, 0.0)) for k in range(3)]
    for v in vs:
        driver.attach(v)
    runner = EmulatorRunner(vs).start()
    yield vs
    runner.stop()
    for v in vs:
        driver.detach(v.index)
