"""buzz_scripts/spring_damper.bzz and lennard_jones.bzz on a VM with a fake
neighbour table: compile, force signs and magnitudes, the d~ estimator,
fleet translation."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

import pybuzz
from pybuzz.compiler import compile_file
from pybuzz.experiments.fabric.tuning import DistanceRateEstimator

SCRIPTS = Path(__file__).resolve().parents[2] / "buzz_scripts"
SD = SCRIPTS / "spring_damper.bzz"
LJ = SCRIPTS / "lennard_jones.bzz"


class Robot:
    """One VM running a formation script, its velocity() calls recorded."""

    def __init__(self, script: Path, **params: Any) -> None:
        self.out: list[tuple[float, float]] = []
        self.vm = pybuzz.BuzzVM(robot_id=1, log=lambda line: None)
        self.vm.register("velocity", lambda vx, vy: self.out.append((vx, vy)))
        self.vm.load(str(script))
        for k, v in params.items():
            self.vm.globals[k] = v
        self.vm.call("init")

    def step(self, neighbours: dict[int, tuple[float, float]], **globals_: Any) -> tuple[float, float]:
        for k, v in globals_.items():
            self.vm.globals[k] = v
        self.vm.globals["neighbors"]["poses"] = {
            rid: {"distance": d, "azimuth": a, "elevation": 0.0} for rid, (d, a) in neighbours.items()}
        self.vm.step()
        return self.out[-1]


@pytest.mark.parametrize("path", [SD, LJ])
def test_scripts_compile(path: Path) -> None:
    code = compile_file(str(path))
    assert isinstance(code, bytes) and len(code) > 100


def test_spring_damper_signs_and_magnitude() -> None:
    r = Robot(SD, k=2.0, B=0.5, l0=0.4, dt=0.1)
    # neighbour ahead, farther than l0: pulled toward it (+x)
    vx, vy = r.step({2: (0.5, 0.0)})
    assert vx == pytest.approx(2.0 * 0.1, rel=1e-5) and vy == pytest.approx(0.0, abs=1e-6)
    # neighbour to the left, closer than l0: pushed away from it (-y)
    r = Robot(SD, k=2.0, B=0.5, l0=0.4, dt=0.1)
    vx, vy = r.step({3: (0.3, math.pi / 2)})
    assert vy == pytest.approx(-2.0 * 0.1, rel=1e-5) and vx == pytest.approx(0.0, abs=1e-6)
    # two symmetric neighbours at the rest length cancel
    r = Robot(SD, k=2.0, B=0.5, l0=0.4, dt=0.1)
    vx, vy = r.step({2: (0.4, 2.0), 3: (0.4, -2.0)})
    assert (vx, vy) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert r.vm.globals["force_x"] == pytest.approx(0.0, abs=1e-6)


def test_spring_damper_rate_matches_the_reference_estimator() -> None:
    """Distance growing at 0.2 per second, fixed dt: the script's d~ estimate
    equals the Python reference (float32), and the damper opposes the motion."""
    k, B, l0, tau, dt = 1.0, 0.8, 0.4, 0.5, 0.1
    r = Robot(SD, k=k, B=B, l0=l0, tau=tau, dt=dt)
    ref = DistanceRateEstimator(tau, fixed_dt=dt)
    for n in range(40):
        d = 0.4 + 0.02 * n
        vx, _ = r.step({2: (d, 0.0)})
        rate = ref.update(n * dt, d)
        assert r.vm.globals["rates"][2] == pytest.approx(rate, rel=1e-4, abs=1e-6)
        assert vx == pytest.approx(-(-k * (d - l0) - B * rate), rel=1e-4, abs=1e-6)
    assert rate == pytest.approx(0.2, rel=1e-3)


def test_spring_damper_irregular_clock() -> None:
    tau = 0.5
    r = Robot(SD, k=1.0, B=1.0, l0=0.4, tau=tau)
    ref = DistanceRateEstimator(tau)
    t = 0.0
    for n, dt in enumerate([0.05, 0.2, 0.1, 0.03, 0.12, 0.3, 0.07] * 3):
        t += dt
        d = 0.5 - 0.1 * t
        r.step({2: (d, 0.0)}, now=t)
        expected = ref.update(t, d)
        assert r.vm.globals["rates"][2] == pytest.approx(expected, rel=1e-3, abs=1e-6)
    assert expected < 0  # approaching


def test_goal_attraction_and_speed_limit() -> None:
    pose = {"position": {"x": 0.0, "y": 0.0, "z": 0.8}, "orientation": {"yaw": 0.0}}
    r = Robot(SD, goal_x=2.0, goal_y=0.0, speed=0.3)
    assert r.step({}, pose=pose) == pytest.approx((0.3, 0.0), abs=1e-6)
    # facing +y, the goal at +x is on the robot's right (-y in its frame)
    pose["orientation"]["yaw"] = math.pi / 2
    vx, vy = r.step({}, pose=pose)
    assert (vx, vy) == pytest.approx((0.0, -0.3), abs=1e-6)
    # within slow_radius the attraction fades linearly
    pose = {"position": {"x": 1.9, "y": 0.0, "z": 0.8}, "orientation": {"yaw": 0.0}}
    assert r.step({}, pose=pose)[0] == pytest.approx(0.3 * 0.1 / 0.2, rel=1e-5)
    # no pose: no goal term; clamp to max_speed
    r = Robot(SD, k=10.0, l0=0.4, max_speed=0.5)
    vx, vy = r.step({2: (2.0, 0.0)})
    assert math.hypot(vx, vy) == pytest.approx(0.5, rel=1e-5)


def lj_force(d: float, eps: float, sigma: float) -> float:
    return eps * sigma / 2 * ((sigma / d) ** 5 - (sigma / d) ** 3)


def test_lennard_jones_signs_magnitude_and_linearisation() -> None:
    eps, sigma = 0.8, 0.4
    r = Robot(LJ, eps=eps, sigma=sigma, max_speed=1e6)
    assert r.step({2: (sigma, 0.0)}) == pytest.approx((0.0, 0.0), abs=1e-6)
    vx, _ = r.step({2: (0.5, 0.0)})  # farther: attracted forward
    assert vx > 0 and vx == pytest.approx(-lj_force(0.5, eps, sigma), rel=1e-5)
    vx, vy = r.step({2: (0.3, math.pi / 2)})  # closer, on the left: pushed right
    assert vy < 0 and vy == pytest.approx(-lj_force(0.3, eps, sigma), rel=1e-5)
    # first order about sigma: F_rep = -eps (d - sigma)
    delta = 1e-4  # second-order term: 4.5 delta / sigma ~ 0.1 %
    vx, _ = r.step({2: (sigma + delta, 0.0)})
    assert vx == pytest.approx(eps * delta, rel=5e-3)
    # the distance is clamped at min_distance
    vx, _ = r.step({2: (0.01, 0.0)})
    assert vx == pytest.approx(-lj_force(0.05, eps, sigma), rel=1e-5)


def test_lennard_jones_goal_and_formation_weights() -> None:
    pose = {"position": {"x": 0.0, "y": 0.0, "z": 0.8}, "orientation": {"yaw": 0.0}}
    r = Robot(LJ, eps=0.8, sigma=0.4, goal_x=0.0, goal_y=5.0, speed=0.2, w_goal=0.5, w_form=2.0)
    vx, vy = r.step({2: (0.5, 0.0)}, pose=pose)
    assert vx == pytest.approx(2.0 * -lj_force(0.5, 0.8, 0.4), rel=1e-5)
    assert vy == pytest.approx(0.5 * 0.2, rel=1e-5)
