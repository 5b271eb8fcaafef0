"""The Link base class: held setpoints re-sent at the link's rate; optional deps stay optional."""
from __future__ import annotations

import subprocess
import sys

import pytest

from pybuzz.links.base import Link, LinkClosedError, Setpoint, VehicleState


class _Recorder(Link):
    def __init__(self) -> None:
        super().__init__("test://0", rate=10.0)
        self.sent: list = []
        self.ended = 0

    def open(self, timeout: float = 5.0) -> None:
        self._open = True

    def _do_close(self, timeout: float) -> None:
        pass

    def arm(self, timeout=2.0): pass
    def disarm(self, timeout=2.0): pass
    def takeoff(self, height, duration=None): self._end_streaming_for_command()
    def land(self, height=0.0, duration=None): self._end_streaming_for_command()
    def go_to(self, position, yaw=None, duration=None, relative=False): pass
    def send_external_position(self, position, orientation=None): pass
    def set_param(self, name, value, timeout=2.0): pass
    def get_param(self, name, timeout=2.0): return None

    @property
    def state(self) -> VehicleState:
        return VehicleState()

    def _send_setpoint(self, sp: Setpoint) -> None:
        self.sent.append(sp)

    def _end_streaming(self) -> None:
        self.ended += 1


def test_update_resends_at_rate_and_commands_end_streaming() -> None:
    link = _Recorder()
    with pytest.raises(LinkClosedError, match="link test://0 is not open"):
        link.set_position_setpoint((0, 0, 1))
    link.open()
    link.set_position_setpoint((1, 2, 3), yaw=0.5)
    assert link.sent == [Setpoint("position", (1.0, 2.0, 3.0), 0.5)]
    t0 = link._last_sent
    assert link.update(t0 + 0.05) is False
    assert link.update(t0 + 0.1) is True
    assert link.update(t0 + 0.15) is False
    assert link.update(t0 + 0.2) is True
    assert len(link.sent) == 3
    link.takeoff(1.0)
    assert link.setpoint is None and link.ended == 1
    assert link.update(t0 + 10) is False
    with pytest.raises(ValueError, match=r"velocity must be 3 finite numbers, got \(1, 2\)"):
        link.set_velocity_setpoint((1, 2))
    link.close()
    assert not link.is_open


def test_core_imports_without_optional_libraries() -> None:
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('cflib', 'pymavlink'):\n"
        "            raise ImportError('blocked ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import pybuzz, pybuzz.links, pybuzz.links.crazyflie, pybuzz.links.mavlink\n"
        "import pybuzz.links.emulated, pybuzz.links.cli_emulate\n"
        "try:\n"
        "    pybuzz.links.crazyflie.CrazyflieLink('emu://0').open(0.1)\n"
        "except ImportError as e:\n"
        "    print(e)\n"
        "try:\n"
        "    pybuzz.links.mavlink.MavlinkLink('udpout:127.0.0.1:9').open(0.1)\n"
        "except ImportError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ("CrazyflieLink needs cflib: pip install 'pybuzz[crazyflie]'\n"
                          "MavlinkLink needs pymavlink: pip install 'pybuzz[mavlink]'\n")
