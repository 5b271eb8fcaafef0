"""The memory subsystem and uploaded trajectories, through cflib's public API (issue 20)."""
from __future__ import annotations

import errno
import math
import struct
import threading
import time
from typing import List, Tuple

import numpy as np
import pytest

from links_helpers import near, wait_for

from pybuzz.links.emulated import memory
from pybuzz.links.emulated.trajectory import (POLY4D_SIZE, PiecewiseTrajectory,
                                              Poly4DSegment, parse_compressed, parse_poly4d)


# ---------------------------------------------------------------- pure layout tests
def test_memory_subsystem_packets() -> None:
    sub = memory.MemorySubsystem(memory.default_memories())
    assert sub.handle(0, bytes([1])) == bytes([1, 3])
    reply = sub.handle(0, bytes([2, 1]))
    assert reply is not None
    assert struct.unpack("<BBBI", reply[:7]) == (2, 1, memory.TYPE_TRAJ, 4096)
    assert reply[7:] == bytes(8) and sub.handle(0, bytes([2, 3])) is None
    # write then read back, reply headers echo id + address
    assert sub.handle(2, struct.pack("<BI", 1, 100) + b"abc") == struct.pack("<BIB", 1, 100, 0)
    assert sub.handle(1, struct.pack("<BIB", 1, 99, 5)) == struct.pack("<BIB", 1, 99, 0) + b"\0abc\0"
    # out of range, read-only, unknown id: EIO and no data
    assert sub.handle(2, struct.pack("<BI", 1, 4095) + b"ab")[-1] == errno.EIO
    assert sub.handle(1, struct.pack("<BIB", 1, 4090, 8))[-1] == errno.EIO
    assert sub.handle(2, struct.pack("<BI", 2, 0) + b"x")[-1] == errno.EIO
    assert sub.handle(1, struct.pack("<BIB", 9, 0, 1)) == struct.pack("<BIB", 9, 0, errno.EIO)
    # the EEPROM holds a valid version-1 configuration block
    eeprom = sub.handle(1, struct.pack("<BIB", 0, 0, 21))[6:]
    assert eeprom[:4] == b"0xBC" and eeprom[4] == 1 and sum(eeprom[:20]) % 256 == eeprom[20]
    assert sub.handle(1, struct.pack("<BIB", 2, 0, 2))[6:] == bytes([3, 0])


def _poly_bytes(duration: float, rows: List[List[float]]) -> bytes:
    flat = [c for row in rows for c in (row + [0.0] * 8)[:8]]
    return struct.pack("<32ff", *flat, duration)


def test_poly4d_layout_and_evaluation() -> None:
    mem = bytes(4) + _poly_bytes(1.0, [[0, 1], [1], [0, 0, 1], [0.5]]) + \
        _poly_bytes(2.0, [[1], [1, -0.5], [1], [0.5, 0.25]])
    segs = parse_poly4d(mem, 4, 2)
    assert len(segs) == 2 and POLY4D_SIZE == 132
    p, yaw, v, w = segs[0].eval(0.5)
    assert np.allclose(p, (0.5, 1.0, 0.25)) and yaw == 0.5 and np.allclose(v, (1, 0, 1))
    tr = PiecewiseTrajectory(segs, t_begin=10.0)
    assert tr.duration == 3.0
    pos, vel, yaw, done = tr.sample(12.0)                # 1 s into segment 2
    assert np.allclose(pos, (1.0, 0.5, 1.0)) and np.allclose(vel, (0, -0.5, 0)) and not done
    assert yaw == pytest.approx(0.75)
    pos, vel, _y, done = tr.sample(99.0)
    assert done and np.allclose(pos, (1.0, 0.0, 1.0)) and not vel.any()
    slow = PiecewiseTrajectory(segs, 0.0, time_scale=2.0)   # twice as long
    pos, vel, _y, _d = slow.sample(1.0)
    assert np.allclose(pos, (0.5, 1.0, 0.25)) and np.allclose(vel, (0.5, 0, 0.5))
    back = PiecewiseTrajectory(segs, 0.0, reversed=True)    # from the end, backwards
    assert np.allclose(back.sample(0.0)[0], (1.0, 0.0, 1.0))
    assert np.allclose(back.sample(1.0)[0], (1.0, 0.5, 1.0))
    assert np.allclose(back.sample(1.0)[1], (0, 0.5, 0))
    assert np.allclose(back.sample(2.5)[0], (0.5, 1.0, 0.25))
    assert np.allclose(back.sample(5.0)[0], (0.0, 1.0, 0.0)) and back.sample(5.0)[3]
    rel = PiecewiseTrajectory(segs, 0.0)
    rel.make_relative(np.array([2.0, 2.0, 1.0]), 0.0, relative_yaw=False)
    assert np.allclose(rel.sample(0.0)[0], (2.0, 2.0, 1.0))
    assert np.allclose(rel.sample(1.0)[0], (3.0, 2.0, 2.0))
    turned = PiecewiseTrajectory(segs, 0.0)
    turned.make_relative(np.zeros(3), 0.5 + math.pi / 2, relative_yaw=True)
    assert np.allclose(turned.sample(1.0)[0], (0.0, 1.0, 1.0))   # +x turned to +y
    assert turned.sample(1.0)[2] == pytest.approx(0.5 + math.pi / 2)
    with pytest.raises(ValueError, match="3 segments at offset 4 end at byte 400, past the "
                                         "268-byte trajectory memory"):
        parse_poly4d(mem, 4, 3)
    with pytest.raises(ValueError, match="segment 0: duration 0.0 is not a positive number"):
        parse_poly4d(bytes(200), 0, 1)


def test_cflib_packs_match_the_decoders() -> None:
    pytest.importorskip("cflib")
    from cflib.crazyflie.mem import CompressedSegment, CompressedStart, Poly4D
    p = Poly4D(1.5, Poly4D.Poly([1, 2, 3, 4, 5, 6, 7, 8]), Poly4D.Poly([0.5] + [0] * 7),
               Poly4D.Poly([0, 0, 1] + [0] * 5), Poly4D.Poly([0.25] + [0] * 7))
    (seg,) = parse_poly4d(bytes(p.pack()), 0, 1)
    assert seg.duration == 1.5 and seg.coeffs[0].tolist() == [1, 2, 3, 4, 5, 6, 7, 8]
    assert seg.coeffs[3, 0] == 0.25
    data = (CompressedStart(0.0, 0.0, 1.0, 0.0).pack()
            + CompressedSegment(2.0, [1.0], [0.0, 1.0, 1.0], [], [math.pi / 2]).pack()
            + CompressedSegment(1.0, [], [0.0], [0.5], []).pack())
    a, b = parse_compressed(bytes(data) + bytes(8), 0, 3)
    assert (a.duration, b.duration) == (2.0, 1.0)
    p0, y0, _v, _w = a.eval(0.0)
    p1, y1, v1, _w = a.eval(2.0)
    assert np.allclose(p0, (0, 0, 1)) and y0 == 0.0
    assert np.allclose(p1, (1, 1, 1), atol=1e-3) and y1 == pytest.approx(math.pi / 2, abs=1e-3)
    assert np.allclose(a.eval(1.0)[0][:2], (0.5, 0.5), atol=1e-3)   # linear x, cubic y midway
    assert np.allclose(b.eval(1.0)[0], (1.0, 0.0, 0.5), atol=1e-3)
    assert b.eval(0.5)[1] == pytest.approx(math.pi / 2, abs=1e-3)     # yaw holds


# ---------------------------------------------------------------- through cflib
def figure8(period: float = 6.0, pieces: int = 4, a: float = 0.6,
            b: float = 0.3) -> List[Tuple[float, np.ndarray]]:
    """A figure-eight (x = a sin wt, y = b sin 2wt, z = 1) fitted by degree-7 pieces."""
    out = []
    d = period / pieces
    for k in range(pieces):
        t = np.linspace(0.0, d, 40)
        tt = t + k * d
        w = 2 * math.pi / period
        rows = [np.polyfit(t, a * np.sin(w * tt), 7)[::-1],
                np.polyfit(t, b * np.sin(2 * w * tt), 7)[::-1],
                np.eye(8)[0], np.zeros(8)]
        out.append((d, np.array(rows)))
    return out


def _poly4ds(pieces):
    from cflib.crazyflie.mem import Poly4D
    return [Poly4D(d, *(Poly4D.Poly([float(c) for c in row]) for row in rows))
            for d, rows in pieces]


def _read_back(cf, mem, length: int) -> bytes:
    got: List[bytes] = []
    done = threading.Event()

    def cb(m, addr, data) -> None:
        if m.id == mem.id:
            got.append(bytes(data))
            done.set()
    cf.mem.mem_read_cb.add_callback(cb)
    try:
        cf.mem.read(mem, 0, length)
        assert done.wait(3.0)
    finally:
        cf.mem.mem_read_cb.remove_callback(cb)
    return got[0]


def _track(v, plan_seconds: float) -> float:
    """Worst distance between the body and the plan's setpoint while it runs."""
    worst = 0.0
    end = time.monotonic() + plan_seconds
    while time.monotonic() < end:
        with v.lock:
            if v.plan is not None:
                p, _v, _y, _d = v.plan.sample(v.time)
                worst = max(worst, float(np.linalg.norm(v.body.position + v.bias - p)))
        time.sleep(0.05)
    return worst


@pytest.mark.slow
@pytest.mark.slow
def test_upload_figure8_and_fly_it_relative_reversed_and_slowed(emu_swarm) -> None:
    pytest.importorskip("cflib")
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.mem import MemoryElement
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    v = emu_swarm[0]
    pieces = figure8()
    with SyncCrazyflie("emu://100", cf=Crazyflie(rw_cache=None)) as scf:
        cf = scf.cf
        mems = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        assert len(mems) == 1 and mems[0].size == 4096
        assert [m.type for m in cf.mem.mems] == [MemoryElement.TYPE_I2C, MemoryElement.TYPE_TRAJ,
                                                 MemoryElement.TYPE_DECK_MEMORY]
        traj = mems[0]
        traj.trajectory = _poly4ds(pieces)
        assert traj.write_data_sync()
        image = b"".join(bytes(p.pack()) for p in traj.trajectory)
        assert bytes(v.trajectory_memory[:len(image)]) == image
        assert _read_back(cf, traj, len(image)) == image
        hl = cf.high_level_commander
        hl.define_trajectory(3, 0, len(pieces))
        assert wait_for(lambda: v.trajectories.get(3) == (0, 0, 4), 1.0)
        hl.takeoff(1.0, 1.5)
        assert wait_for(lambda: near(v.position, (0, 0, 1.0), 0.05), 3.0)
        # relative: the figure starts where the vehicle is; it passes its own points
        hl.start_trajectory(3, 1.0, relative_position=True)
        assert wait_for(lambda: v.plan is not None and v.plan.kind == "trajectory", 1.0)
        t0 = v.plan.trajectory.t_begin
        seen: List[np.ndarray] = []
        while v.time < t0 + 6.0:
            seen.append(v.position)
            time.sleep(0.05)
        assert max(float(np.max(np.abs(s[:2]))) for s in seen) > 0.5     # it went out
        start = v.plan.sample(t0)[0]
        assert near(start, (0, 0, 1.0), 0.06)                            # where it was
        assert near(v.plan.sample(t0 + 1.5)[0] - start, (0.6, 0.0, 0.0), 1e-3)  # x = a at T/4
        assert wait_for(lambda: near(v.position, (0, 0, 1.0), 0.06)
                        and float(np.linalg.norm(v.body.velocity)) < 0.05, 3.0)
        # absolute + reversed + twice as slow: the setpoint runs backwards at half speed
        hl.start_trajectory(3, 2.0, relative_position=False, reversed=True)
        assert wait_for(lambda: v.plan.trajectory.reversed, 1.0)
        tr = v.plan.trajectory
        assert tr.duration == pytest.approx(12.0)
        assert near(tr.sample(tr.t_begin + 3.0)[0], (-0.6, 0.0, 1.0), 1e-3)  # T/4 from the end
        assert _track(v, 2.0) < 0.15
        hl.land(0.0, 1.5)
        assert wait_for(lambda: v.position[2] < 0.02 and not v.motors_on, 3.0)
        # a trajectory that was never defined is refused, the vehicle stays put
        hl.start_trajectory(7, 1.0)
        time.sleep(0.2)
        assert v.plan is None and not v.motors_on


@pytest.mark.slow
@pytest.mark.slow
def test_compressed_trajectory_through_cflib(emu_swarm) -> None:
    pytest.importorskip("cflib")
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.high_level_commander import HighLevelCommander
    from cflib.crazyflie.mem import CompressedSegment, CompressedStart, MemoryElement
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    v = emu_swarm[1]                                  # starts at (0.5, 0, 0)
    with SyncCrazyflie("emu://101", cf=Crazyflie(rw_cache=None)) as scf:
        traj = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        traj.trajectory = [CompressedStart(0.5, 0.0, 0.5, 0.0),
                           CompressedSegment(1.5, [1.0], [], [], []),           # line to x = 1
                           CompressedSegment(1.5, [1.0, 0.5, 0.5], [0.0, 0.5, 0.5], [], [])]
        assert traj.write_data_sync()
        hl = scf.cf.high_level_commander
        hl.define_trajectory(2, 0, len(traj.trajectory),
                             type=HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED)
        hl.takeoff(0.5, 1.0)
        assert wait_for(lambda: near(v.position, (0.5, 0, 0.5), 0.05), 2.5)
        hl.start_trajectory(2, 2.0)                   # time-scaled: refused
        time.sleep(0.2)
        assert v.plan.kind == "takeoff"
        hl.start_trajectory(2, 1.0)
        assert wait_for(lambda: v.plan.kind == "trajectory", 1.0)
        tr = v.plan.trajectory
        assert tr.duration == pytest.approx(3.0)
        assert near(tr.sample(tr.t_begin + 1.5)[0], (1.0, 0.0, 0.5), 2e-3)
        assert wait_for(lambda: near(v.position, (0.5, 0.5, 0.5), 0.06), 4.5)
        hl.land(0.0, 1.0)
        assert wait_for(lambda: v.position[2] < 0.02, 2.5)
