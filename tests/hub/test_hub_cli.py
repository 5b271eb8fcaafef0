"""``pybuzz swarm`` (pybuzz.hub.cli): layouts, kinematics, logs, saved trajectories."""
from __future__ import annotations

import argparse
import io
import os

import numpy as np
import pytest

from pybuzz.robot import commands
from pybuzz.hub.cli import Kinematics, add_parser, layout_positions, run

from hub_helpers import SCRIPTS


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="pybuzz")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    return parser.parse_args(["swarm", *argv])


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    rc = run(_args(*argv), stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def test_parser_defaults():
    a = _args("x.bzz")
    assert (a.robots, a.steps, a.comm_range, a.layout, a.seed, a.save, a.unit) == \
        (50, 500, 1.5, "grid", 1, None, "m")
    assert a.func is run


def test_layouts():
    rng = np.random.default_rng(0)
    g = layout_positions(5, "grid", 2.0, rng)
    assert g[:, :2].tolist() == [[0, 0], [2, 0], [4, 0], [0, 2], [2, 2]]
    assert layout_positions(3, "line", 1.0, rng, altitude=1.5).tolist() == \
        [[0, 0, 1.5], [1, 0, 1.5], [2, 0, 1.5]]
    r = layout_positions(100, "random", 1.0, rng)
    assert r.shape == (100, 3) and r[:, :2].max() <= 10.0 and r[:, 2].max() == 0
    with pytest.raises(ValueError, match="unknown layout"):
        layout_positions(3, "ring", 1.0, rng)


def test_kinematics_goto_and_velocity():
    k = Kinematics(np.zeros((2, 3)), dt=0.5, max_speed=1.0, scale=100.0)   # cm scripts
    k.command(0, commands([("goto", (30.0, 40.0))]))       # 0.5 m away: reached in one step
    k.command(1, commands([("velocity", (0.0, 400.0))]))   # 4 m/s: clipped to 1 m/s
    k.advance()
    assert k.pos[0].tolist() == pytest.approx([0.3, 0.4, 0])
    assert k.pos[1].tolist() == pytest.approx([0, 0.5, 0])
    k.command(0, commands([("goto", (300.0, 0.0))]))
    k.advance()
    k.advance()
    assert k.pos[0].tolist() == pytest.approx([1.3, 0.4, 0])
    assert k.pos[1].tolist() == pytest.approx([0, 1.5, 0])
    np.testing.assert_allclose(k.last_vel[1], [0, 1.0, 0])


def test_kinematics_take_off_fly_and_land_as_a_vehicle():
    k = Kinematics(np.zeros((1, 3)), dt=0.5, max_speed=1.0, scale=1.0)
    assert k.status.tolist() == [[0, 0]]
    k.command(0, commands([("takeoff", (0.5,))]))
    assert k.status.tolist() == [[1, 1]]                    # flying and armed
    k.advance()
    assert k.pos[0].tolist() == pytest.approx([0, 0, 0.5])
    k.command(0, commands([("goto_abs", (1.0, 0.0, 0.5))]))
    k.advance()
    assert k.pos[0].tolist() == pytest.approx([0.5, 0, 0.5])  # half-way at 1 m/s
    k.command(0, commands([("land", ())]))                  # replaces the target
    k.advance()
    assert k.pos[0].tolist() == pytest.approx([0.5, 0, 0.0])
    assert k.status.tolist() == [[0, 1]]                    # landed, still armed
    k.command(0, commands([("disarm", ())]))
    assert k.status.tolist() == [[0, 0]]


def test_log_lines_are_prefixed_and_summary_printed(tmp_path):
    script = tmp_path / "hello.bzz"
    script.write_text('t = 0\nfunction init() {}\n'
                      'function step() { t = t + 1  if (t == 2) log("n=", neighbors.count()) }\n')
    rc, out, err = _run(str(script), "--robots", "3", "--steps", "3", "--layout", "line",
                        "--range", "1.5", "--spacing", "1.0", "--no-progress")
    assert rc == 0
    assert out == "[R0] n=1\n[R1] n=2\n[R2] n=1\n"
    assert err == ("global           robots           min         mean          max\n"
                   "t                     3             3            3            3\n"
                   "pybuzz swarm: 3 robots, 3 steps, 0 failed; messages sent 0, "
                   "delivered 0, dropped 0, oversized 0\n")


def test_progress_bar_on_stderr(tmp_path):
    script = tmp_path / "idle.bzz"
    script.write_text("function init() {}\nfunction step() {}\n")
    rc, out, err = _run(str(script), "--robots", "2", "--steps", "20")
    assert rc == 0 and out == ""
    assert "0/20 [" in err and "step/s" in err        # tqdm's bar was drawn
    rc, out, err = _run(str(script), "--robots", "2", "--steps", "20", "--no-progress")
    assert rc == 0 and "/20 [" not in err and "step/s" not in err


def test_flocking_saves_trajectories(tmp_path):
    npz = tmp_path / "traj.npz"
    rc, out, err = _run(os.path.join(SCRIPTS, "flocking.bzz"), "--robots", "12", "--steps", "30",
                        "--layout", "random", "--seed", "4", "--save", str(npz), "--no-progress")
    assert rc == 0, err
    d = np.load(npz)
    assert d["positions"].shape == (31, 12, 3) and d["ids"].tolist() == list(range(12))
    assert float(d["dt"]) == 0.1
    assert not np.array_equal(d["positions"][0], d["positions"][-1])    # they moved
    step = np.linalg.norm(np.diff(d["positions"], axis=0), axis=2)
    assert step.max() <= 0.5 * 0.1 + 1e-9                              # max speed x dt
    csv = tmp_path / "traj.csv"
    rc2, _, _ = _run(os.path.join(SCRIPTS, "flocking.bzz"), "--robots", "12", "--steps", "30",
                     "--layout", "random", "--seed", "4", "--save", str(csv), "--no-progress")
    rows = csv.read_text().splitlines()
    assert rc2 == 0 and rows[0] == "step,time,robot,x,y,z" and len(rows) == 1 + 31 * 12
    last = np.array([[float(v) for v in r.split(",")[3:]] for r in rows[-12:]])
    np.testing.assert_allclose(last, d["positions"][-1], rtol=1e-7)     # same seed, same run


def test_failed_robot_gives_status_1(tmp_path):
    script = tmp_path / "bad.bzz"
    script.write_text("function init() {}\nfunction step() { if (id == 1) nothere() }\n")
    rc, out, err = _run(str(script), "--robots", "2", "--steps", "2", "--no-progress")
    assert rc == 1
    assert err.splitlines() == [
        f"pybuzz swarm: {script}:2:31: warning: 'nothere' is called but never assigned by "
        "the script nor provided by the host (a typo or a missing hook?)",
        f"[R1] step 1 (step): {script}:2:31: type mismatch: expected closure, got nil "
        "('nothere' is not defined)",
        "pybuzz swarm: 2 robots, 2 steps, 1 failed; messages sent 0, delivered 0, "
        "dropped 0, oversized 0"]


def test_identical_errors_of_many_robots_are_reported_once(tmp_path):
    script = tmp_path / "typo.bzz"
    script.write_text("function init() {}\nfunction step() { velocty(1, 0) }\n")
    rc, _, err = _run(str(script), "--robots", "20", "--steps", "3", "--no-progress")
    assert rc == 1
    lines = err.splitlines()
    assert lines[1] == (f"[R0-R19] step 1 (step): {script}:2:18: type mismatch: expected "
                        "closure, got nil ('velocty' is not defined)")
    assert len(lines) == 3 and lines[2].startswith("pybuzz swarm: 20 robots, 3 steps, 20 failed")


def test_bad_hook_arguments_are_named_once(tmp_path):
    script = tmp_path / "g.bzz"
    script.write_text("function init() {}\nfunction step() { goto(1) }\n")
    rc, _, err = _run(str(script), "--robots", "3", "--steps", "4", "--no-progress")
    # a bad hook call is a script error at the call, as under pybuzz fly
    # (the robot I/O contract), reported once for the robots it hit
    assert rc == 1
    assert err.splitlines()[0] == (f"[R0-R2] step 1 (step): {script}:2:18: wrong number of "
                                   "local variables: goto(1): expected 2 or 3 numbers")


def test_report_and_globals(tmp_path):
    import json

    script = tmp_path / "c.bzz"
    script.write_text('function init() { n = 0 tag = "r" t = {} }\n'
                      "function step() { n = n + id }\n")
    rep = tmp_path / "final.csv"
    rc, _, err = _run(str(script), "--robots", "3", "--steps", "2", "--no-progress",
                      "--report", str(rep))
    assert rc == 0
    assert rep.read_text() == "robot,n,tag\n0,0,r\n1,2,r\n2,4,r\n"
    assert err.splitlines()[:3] == [
        "global           robots           min         mean          max",
        "n                     3             0            2            4",
        "tag                   3  r"]
    rep = tmp_path / "final.json"
    rc, _, _ = _run(str(script), "--robots", "2", "--steps", "1", "--no-progress",
                    "--report", str(rep), "--globals", "n")
    assert rc == 0
    assert json.loads(rep.read_text()) == [{"robot": 0, "n": 0}, {"robot": 1, "n": 1}]


def test_save_holds_calls_and_logs(tmp_path):
    script = tmp_path / "m.bzz"
    script.write_text('function init() {}\nfunction step() { goto(1, 2)  log("hi ", id) }\n')
    npz = tmp_path / "t.npz"
    rc, out, _ = _run(str(script), "--robots", "2", "--steps", "2", "--no-progress",
                      "--save", str(npz))
    assert rc == 0 and out == "[R0] hi 0\n[R1] hi 1\n[R0] hi 0\n[R1] hi 1\n"
    d = np.load(npz)
    assert d["positions"].shape == (3, 2, 3)
    assert d["call_step"].tolist() == [1, 1, 2, 2] and d["call_robot"].tolist() == [0, 1, 0, 1]
    assert d["call_name"].tolist() == ["goto"] * 4 and d["call_args"][0] == "[1, 2]"
    assert d["log_step"].tolist() == [1, 1, 2, 2] and d["log_line"].tolist()[1] == "hi 1"
    csv = tmp_path / "t.csv"
    rc, _, _ = _run(str(script), "--robots", "2", "--steps", "1", "--no-progress",
                    "--save", str(csv))
    assert (tmp_path / "t.events.csv").read_text().splitlines() == [
        "step,time,robot,kind,name,text",
        '1,0.1,0,call,goto,"[1, 2]"', "1,0.1,0,log,,hi 0",
        '1,0.1,1,call,goto,"[1, 2]"', "1,0.1,1,log,,hi 1"]


def test_usage_errors(tmp_path):
    with pytest.raises(SystemExit):
        _args("x.bzz", "--robots", "0")
    script = tmp_path / "s.bzz"
    script.write_text("function init() {}\nfunction step() {}\n")
    rc, _, err = _run(str(script), "--save", "out.txt")
    assert (rc, err) == (2, "pybuzz swarm: --save out.txt: needs a .npz or .csv file name\n")
    rc, _, err = _run(str(script), "--save", str(tmp_path / "no" / "t.npz"))
    assert (rc, err) == (2, f"pybuzz swarm: --save {tmp_path}/no/t.npz: directory "
                            f"{tmp_path}/no does not exist\n")
    rc, _, err = _run(str(tmp_path / "nofile.bzz"))
    assert (rc, err) == (1, f"pybuzz swarm: {tmp_path}/nofile.bzz: no such file\n")
