"""Fault injection: whatever one robot's script or vehicle does, the others fly on.

Each case flies three emulated Crazyflies (real cflib, ``emu://``) in a
triangle; robot 1 misbehaves after 40 steps (2 s).  It must end isolated and
landed, the two others must finish their flight and land on request, and
the report, the errors and the logs must say so.  Most cases run on the
virtual clock (deterministic, fast); a few run on the wall clock, where the
setpoint stream of the healthy vehicles is checked against the Crazyflie
firmware's watchdog (level after 0.5 s without a setpoint).
"""
from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from typing import Any, Dict, List

import numpy as np
import pytest

from gs_helpers import STARTS, FakeLink

pytest.importorskip("cflib")

import pybuzz  # noqa: E402
from pybuzz.groundstation import GroundStation, SafetyConfig, VirtualClock  # noqa: E402

pytestmark = pytest.mark.flight

#: the triangle formation of the flight tests, with a fault for robot 1
SCRIPT = """
TARGET = 0.5
steps = 0
function init() {}
function fault() {}
function step() {
  steps = steps + 1
  if (steps % 20 == 0) log("step ", steps)
  if (id == 1 and steps > 40) fault()
  var acc = {.x = 0.0, .y = 0.0}
  neighbors.foreach(function(rid, data) {
    var e = data.distance - TARGET
    acc.x = acc.x + 0.6 * e * math.cos(data.azimuth)
    acc.y = acc.y + 0.6 * e * math.sin(data.azimuth)
  })
  goto(acc.x, acc.y)
}
"""

FAULTS: Dict[str, Any] = {
    "runaway loop": ("function fault() { while (1) { steps = steps + 0 } }",
                     pybuzz.BuzzBudgetError, {}),
    "runaway recursion": ("function deep(n) { return deep(n + 1) + 1 }\n"
                          "function fault() { deep(0) }", pybuzz.BuzzStackError, {}),
    "memory cap": ("big = {}\nfunction fault() { while (1) { big[size(big)] = {.a = 1} } }",
                   pybuzz.BuzzMemoryError, {"vm_kwargs": {"memory_limit": 1 << 20}}),
    "exception in a hook": ("function fault() { probe() }", pybuzz.BuzzHostError,
                            {"hooks": {"probe": lambda: 1 / 0}}),
}


class FaultyTelemetry(FakeLink):
    """A FakeLink whose telemetry goes wrong (:meth:`fault`) after ``after``
    seconds of its own, virtual time."""

    after = 2.0
    t = 0.0

    def step(self, dt: float) -> None:
        super().step(dt)
        self.t += dt

    @property
    def state(self) -> Any:  # type: ignore[override]
        st = super().state
        return self.fault(st) if self.t > self.after else st

    def fault(self, st: Any) -> Any:
        raise NotImplementedError


def _script(fault: str) -> str:
    return SCRIPT.replace("function fault() {}", fault)


def _station(emu_index: Any, script: str, lines: List[Any], **kw: Any) -> GroundStation:
    gs = GroundStation(script, comm_range=2.0, rate_hz=20,
                       log=lambda rid, line: lines.append((rid, line)), **kw)
    for k, start in enumerate(STARTS):
        gs.add_crazyflie(f"emu://{emu_index()}", start=start, robot_id=k)
    return gs


def _check_isolated(gs: GroundStation, report: Any, error: type, lines: List[Any]) -> None:
    bad = gs.vehicle(1)
    assert report.failed == (1,)
    assert not report and "R1 landed (script error: " in str(report)
    assert bad.status == "landed" and bad.reason.startswith("script error: <string>:")
    assert isinstance(bad.script_error, error)
    assert not bad.emulator.motors_on and bad.emulator.position[2] < 0.02
    assert [e.robot_id for e in gs.hub.errors] == [1]            # reported once
    for rid in (0, 2):
        v = gs.vehicle(rid)
        assert v.ok and v.status == "landed" and v.reason == "landing requested"
        assert v.emulator.watchdog == "ok"          # its setpoints never stopped
        # its log is complete: a line every 20 steps of the 6 s flight
        assert [line for r, line in lines if r == rid] == [f"step {n}"
                                                           for n in range(20, 121, 20)]
    # robot 1 logged until its fault
    assert [line for r, line in lines if r == 1] == ["step 20", "step 40"]


@pytest.mark.parametrize("name", list(FAULTS))
def test_one_faulty_script_is_isolated_on_the_virtual_clock(emu_index, name, caplog) -> None:
    fault, error, kw = FAULTS[name]
    lines: List[Any] = []
    gs = _station(emu_index, _script(fault), lines, **kw)
    report = gs.run(duration=6)
    assert gs.clock.virtual
    _check_isolated(gs, report, error, lines)
    # logged once, with its script position
    errors = [m for m in caplog.messages if "script error, isolated" in m]
    assert len(errors) == 1 and "holding 1 s, then landing" in errors[0]
    assert "<string>:" in errors[0]


def test_hold_policy_keeps_the_faulty_vehicle_in_place(emu_index) -> None:
    lines: List[Any] = []
    gs = _station(emu_index, _script(FAULTS["runaway loop"][0]), lines, on_script_error="hold")
    heights: List[float] = []
    gs.status_cb = lambda g: heights.append(g.vehicle(1).emulator.position[2]) \
        if g.phase == "flying" else None
    report = gs.run(duration=6)
    assert report.failed == (1,)
    # it held its altitude until the end of the flight, then landed with the others
    assert min(heights[60:]) > 0.45
    assert gs.vehicle(1).status == "landed"


def test_unknown_position_is_nobodys_neighbour_and_lands_after_the_timeout() -> None:
    clk = VirtualClock()

    class NanLink(FaultyTelemetry):
        """Telemetry whose position becomes NaN (a lost estimate) after 2 s."""

        def fault(self, st: Any) -> Any:
            return dataclasses.replace(st, position=np.full(3, np.nan))

    links = [FakeLink("fake://0", (0, 0, 0)), NanLink("fake://1", (0.3, 0, 0)),
             FakeLink("fake://2", (4, 0, 0))]
    for f in links:
        clk.add(f.step)
    script = """function init() {}
function step() { n = neighbors.count()  known = (pose != nil) }"""
    gs = GroundStation(script, clock=clk, comm_range=1.0,
                       safety=SafetyConfig(min_separation=0.1))
    for f in links:
        gs.add_link(f)
    seen = []
    gs.status_cb = lambda g: seen.append((g.elapsed, g.vehicle(0).vm.globals.get("n"),
                                          g.vehicle(1).vm.globals.get("known"))) \
        if g.phase == "flying" and g.vehicle(1).in_hub else None
    report = gs.run(duration=5)
    before = [(n, k) for t, n, k in seen if t < 2.0]
    after = [(n, k) for t, n, k in seen if t > 2.2]
    assert before and set(before) == {(1, 1)}
    # lost: robot 0 no longer counts it (it did not become a robot at the origin)
    # and its own VM sees no pose, until the link timeout lands it
    assert after and set(after) == {(0, 0)}
    bad = gs.vehicle(1)
    assert bad.status == "landed" and bad.reason.startswith("no position update for ")
    assert report.failed == (1,)


def test_stale_telemetry_lands_that_vehicle() -> None:
    clk = VirtualClock()

    class Frozen(FaultyTelemetry):
        """Telemetry that stops coming after 1.5 s (the same timestamp forever)."""

        after = 1.5
        stamp = None

        def fault(self, st: Any) -> Any:
            if self.stamp is None:
                self.stamp = st.timestamp
            return dataclasses.replace(st, timestamp=self.stamp)

    a, b = FakeLink("fake://0", (0, 0, 0)), Frozen("fake://1", (1.2, 0, 0))
    for f in (a, b):
        clk.add(f.step)
    gs = GroundStation("function init() {}\nfunction step() { hover() }", clock=clk)
    gs.add_link(a)
    gs.add_link(b)
    report = gs.run(duration=4)
    assert gs.vehicle(1).reason.startswith("no position update for ")
    assert report.failed == (1,) and gs.vehicle(0).ok


def test_no_vehicle_flew_is_an_error(emu_index) -> None:
    from pybuzz.groundstation import GroundStationError
    gs = GroundStation("x = nil + 1\nfunction init() {}\nfunction step() {}")
    gs.add_crazyflie(f"emu://{emu_index()}", start=(0, 0, 0))
    with pytest.raises(GroundStationError, match=r"^no vehicle flew: R\d+ failed \(script "
                                                 r"error: <string>:1:8: type mismatch"):
        gs.run(duration=1)


def test_vehicles_sharing_a_start_are_refused(emu_index) -> None:
    from pybuzz.groundstation import GroundStationError
    gs = GroundStation("function init() {}\nfunction step() {}")
    a = gs.add_crazyflie(f"emu://{emu_index()}")
    b = gs.add_crazyflie(f"emu://{emu_index()}")
    with pytest.raises(GroundStationError) as info:
        gs.run(duration=1)
    assert str(info.value) == (
        f"{a.name} and {b.name} start 0.00 m apart, near (0.00, 0.00, 0.00): give each "
        "vehicle its own start= (at least 0.30 m apart, the minimum separation)")
    assert all(v.status == "idle" and not v.link.is_open for v in gs.vehicles)


def test_a_missing_script_file_is_not_compiled_as_source() -> None:
    with pytest.raises(pybuzz.BuzzCompileError) as info:
        GroundStation("missing.bzz")
    assert str(info.value) == "missing.bzz: no such file"


# ------------------------------------------------------------------ wall clock
def _watch_setpoints(em: Any) -> List[float]:
    """Wall times at which the emulator got a streamed setpoint."""
    times: List[float] = []
    record = em._record

    def spy(item: Any) -> None:
        kind = item[0] if isinstance(item, tuple) else getattr(item, "kind", "")
        if kind in ("position", "velocity", "hover"):
            times.append(time.monotonic())
        record(item)

    em._record = spy
    return times


@pytest.mark.slow
def test_runaway_script_on_the_wall_clock_never_stalls_the_others(emu_index) -> None:
    lines: List[Any] = []
    gs = _station(emu_index, _script(FAULTS["runaway loop"][0]), lines, clock="wall")
    gs.connect()
    assert not gs.clock.virtual
    times = {v.robot_id: _watch_setpoints(v.emulator) for v in gs.vehicles}
    report = gs.run(duration=6)
    assert report.failed == (1,)
    assert isinstance(gs.vehicle(1).script_error, pybuzz.BuzzBudgetError)
    for rid in (0, 2):
        t = np.array(times[rid])
        assert len(t) > 60
        # the firmware levels a Crazyflie after 0.5 s without a setpoint: the
        # stream to a healthy vehicle must never come near that
        assert np.diff(t).max() < 0.5, np.diff(t).max()
        assert gs.vehicle(rid).ok


def _cli(*args: str) -> List[str]:
    return [sys.executable, "-c", "import sys; from pybuzz.cli import main; "
            "sys.exit(main(sys.argv[1:]))", *args]


@pytest.mark.slow
def test_ctrl_c_during_a_runaway_step_lands_every_vehicle(tmp_path) -> None:
    script = tmp_path / "spin.bzz"
    script.write_text("steps = 0\nfunction init() {}\nfunction step() {\n  steps = steps + 1\n"
                      "  if (steps > 30) { while (1) {} }\n  hover()\n}\n")
    proc = subprocess.Popen(_cli("fly", str(script), "--uris", "emu://0", "emu://1", "--clock",
                                 "wall", "--duration", "60", "--budget", "0", "--watchdog", "0"),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    out = []
    for line in proc.stdout:                  # until the behaviour runs
        out.append(line)
        if "phase=flying" in line:
            break
    time.sleep(2.0)                           # well into the runaway steps
    proc.send_signal(signal.SIGINT)
    rest, _ = proc.communicate(timeout=120)   # a hang guard, not a timing
    text = "".join(out) + rest
    assert proc.returncode == 130, text
    assert "pybuzz fly: interrupted, every vehicle landed" in text


def test_ctrl_c_stops_pybuzz_run_with_status_130(tmp_path) -> None:
    script = tmp_path / "fib.bzz"
    script.write_text("function fib(n) { if (n < 2) return n\nreturn fib(n - 1) + fib(n - 2) }\n"
                      "log(fib(60))\n")
    script.write_text('log("start")\n' + script.read_text())
    proc = subprocess.Popen(_cli("run", str(script)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.stdout is not None
    assert proc.stdout.readline() == "start\n"     # the VM runs fib(60) now
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert err == "pybuzz run: interrupted\n" and out == ""
