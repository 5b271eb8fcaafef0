"""Timings of the served emulators, through cflib and pymavlink (loopback UDP).

    python benchmarks/emulators.py [--rounds 3]

Crazyflie (``pybuzz emulate crazyflie`` in-process, default flow deck):
full cflib connect (TOCs, memories, parameter values), a 7-piece Poly4D
trajectory upload and read-back, the worst distance between the body and the
trajectory setpoint while flying a figure-eight, and a connect / take-off /
land / disconnect round (every round must take off: reconnects).
MAVLink (one emulated copter): first heartbeat, GUIDED + arm + take-off to
2 m.  Prints one line per measurement; needs cflib and pymavlink.
"""
from __future__ import annotations

import argparse
import math
import threading
import time
from typing import Callable, List

import numpy as np


def _wait(pred: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def _figure8_pieces(period: float = 6.0, pieces: int = 7) -> list:
    from cflib.crazyflie.mem import Poly4D
    out = []
    d = period / pieces
    w = 2 * math.pi / period
    for k in range(pieces):
        t = np.linspace(0.0, d, 40)
        tt = t + k * d
        rows = [np.polyfit(t, 0.6 * np.sin(w * tt), 7)[::-1],
                np.polyfit(t, 0.3 * np.sin(2 * w * tt), 7)[::-1], np.zeros(8), np.zeros(8)]
        out.append(Poly4D(d, *(Poly4D.Poly([float(c) for c in r]) for r in rows)))
    return out


def crazyflie(rounds: int) -> None:
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.mem import MemoryElement
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    from pybuzz.links.crazyflie import init_cflib
    from pybuzz.links.emulated import EmulatedCrazyflie, EmulatorRunner, UdpCrazyflieServer
    init_cflib()
    v = EmulatedCrazyflie(0, decks=("flow2",))
    server = UdpCrazyflieServer([v], base_port=0).start()
    runner = EmulatorRunner([v]).start()
    uri = server.uri(0)
    try:
        connects: List[float] = []
        for r in range(rounds):
            t0 = time.monotonic()
            with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None)) as scf:
                scf.wait_for_params()
                connects.append(time.monotonic() - t0)
                hl = scf.cf.high_level_commander
                if r == 0:
                    mem = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
                    mem.trajectory = _figure8_pieces()
                    t0 = time.monotonic()
                    assert mem.write_data_sync()
                    up = time.monotonic() - t0
                    size = 132 * len(mem.trajectory)
                    done = threading.Event()
                    scf.cf.mem.mem_read_cb.add_callback(lambda *_a: done.set())
                    t0 = time.monotonic()
                    scf.cf.mem.read(mem, 0, size)
                    done.wait(5.0)
                    back = time.monotonic() - t0
                    print(f"crazyflie: upload {size} B {up * 1000:.0f} ms, "
                          f"read back {back * 1000:.0f} ms")
                    hl.define_trajectory(1, 0, len(mem.trajectory))
                hl.takeoff(1.0, 1.5)
                ok = _wait(lambda: abs(v.position[2] - 1.0) < 0.05, 4.0)
                print(f"crazyflie: round {r + 1}: take-off {'ok' if ok else 'FAILED'}")
                if r == 0:
                    time.sleep(0.5)
                    hl.start_trajectory(1, 1.0, relative_position=True)
                    worst = 0.0
                    end = time.monotonic() + 6.0
                    while time.monotonic() < end:
                        with v.lock:
                            if v.plan is not None:
                                p = v.plan.sample(v.time)[0]
                                worst = max(worst, float(np.linalg.norm(v._estimate() - p)))
                        time.sleep(0.02)
                    print(f"crazyflie: figure-eight tracking error, worst {worst * 100:.1f} cm")
                hl.land(0.0, 1.5)
                _wait(lambda: v.position[2] < 0.02, 4.0)
        print("crazyflie: cflib connect " + ", ".join(f"{c * 1000:.0f}" for c in connects)
              + " ms")
    finally:
        runner.stop()
        server.stop()


def mavlink() -> None:
    from pymavlink import mavutil

    from pybuzz.links.emulated.mavlink_copter import EmulatedCopter
    ml = mavutil.mavlink
    with EmulatedCopter() as cop:
        m = mavutil.mavlink_connection(cop.uri, source_system=255)
        try:
            t0 = time.monotonic()
            m.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
            print(f"mavlink: first heartbeat {(time.monotonic() - t0) * 1000:.0f} ms"
                  f"{'' if hb else ' (none)'}")
            m.target_system = cop.system_id
            t0 = time.monotonic()
            m.set_mode_apm(4)
            m.arducopter_arm()
            m.motors_armed_wait()
            m.mav.command_long_send(cop.system_id, 1, ml.MAV_CMD_NAV_TAKEOFF, 0,
                                    0, 0, 0, 0, 0, 0, 2.0)
            ok = _wait(lambda: abs(cop.position[2] + 2.0) < 0.05, 10.0)
            print(f"mavlink: GUIDED + arm + take-off to 2 m {time.monotonic() - t0:.1f} s"
                  f"{'' if ok else ' (FAILED)'}")
        finally:
            m.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="crazyflie connect rounds")
    args = ap.parse_args()
    crazyflie(args.rounds)
    mavlink()


if __name__ == "__main__":
    main()
