"""Safety filter: geofence, speed clamp, minimum separation, vehicle checks."""
from __future__ import annotations

import numpy as np
import pytest

from pybuzz.groundstation.safety import SafetyConfig, SafetyFilter


def make(**kw) -> SafetyFilter:
    base = dict(fence_min=(-1.0, -1.0, 0.0), fence_max=(1.0, 1.0, 2.0), fence_margin=0.1,
                max_speed=0.5, min_separation=0.3)
    base.update(kw)
    return SafetyFilter(SafetyConfig(**base))


def test_fence_clips_targets_into_the_inner_box() -> None:
    s = make()
    np.testing.assert_allclose(s.fence([5.0, -3.0, 2.5]), [0.9, -0.9, 1.9])
    np.testing.assert_allclose(s.fence([0.2, 0.3, 1.0]), [0.2, 0.3, 1.0])
    assert s.clipped == 1


def test_breach_needs_the_tolerance() -> None:
    s = make(breach_tolerance=0.2)
    assert not s.breached([1.15, 0.0, 1.0])
    assert s.breached([1.25, 0.0, 1.0])
    assert s.breached([0.0, 0.0, 2.21])


def test_position_setpoint_moves_at_most_max_speed_per_tick() -> None:
    s = make()
    sp = np.array([0.0, 0.0, 1.0])
    out = []
    for _ in range(20):
        sp = s.position_setpoint(sp, [5.0, 0.0, 1.0], 0.05)
        out.append(sp.copy())
    steps = np.linalg.norm(np.diff(np.array(out), axis=0), axis=1)
    assert np.all(steps <= 0.5 * 0.05 + 1e-12)
    np.testing.assert_allclose(out[0], [0.025, 0.0, 1.0])
    np.testing.assert_allclose(out[-1], [0.5, 0.0, 1.0])
    # then it stops at the fence, not at the target
    for _ in range(40):
        sp = s.position_setpoint(sp, [5.0, 0.0, 1.0], 0.05)
    np.testing.assert_allclose(sp, [0.9, 0.0, 1.0])
    # a near target is reached exactly
    np.testing.assert_allclose(s.position_setpoint(sp, [0.89, 0.0, 1.0], 0.05), [0.89, 0, 1])


def test_velocity_clamp_and_fence() -> None:
    s = make()
    np.testing.assert_allclose(s.velocity_setpoint([3.0, 4.0, 0.0], [0, 0, 1]), [0.3, 0.4, 0])
    # at the +x inner boundary: the outward x component is removed, the rest kept
    np.testing.assert_allclose(s.velocity_setpoint([0.3, 0.2, 0.0], [0.9, 0, 1]), [0, 0.2, 0])
    np.testing.assert_allclose(s.velocity_setpoint([-0.3, 0.2, 0.0], [0.9, 0, 1]),
                               [-0.3, 0.2, 0])
    # on the floor limit, no descending
    np.testing.assert_allclose(s.velocity_setpoint([0, 0, -0.4], [0, 0, 0.05]), [0, 0, 0])


def test_velocity_towards_a_too_close_vehicle_is_removed() -> None:
    s = make()
    v = s.velocity_setpoint([0.4, 0.1, 0.0], [0.0, 0.0, 1.0], others=[[0.2, 0.0, 1.0]])
    np.testing.assert_allclose(v, [0.0, 0.1, 0.0])
    v = s.velocity_setpoint([-0.4, 0.0, 0.0], [0.0, 0.0, 1.0], others=[[0.2, 0.0, 1.0]])
    np.testing.assert_allclose(v, [-0.4, 0.0, 0.0])     # moving away is fine
    assert s.separated == 1


def test_separation_pushes_targets_out_of_the_sphere() -> None:
    s = make()
    pos = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [np.nan, np.nan, np.nan]])
    t = s.separate(0, [0.4, 0.0, 1.0], pos)
    np.testing.assert_allclose(t, [0.2, 0.0, 1.0])
    t = s.separate(0, [0.1, 0.0, 1.0], pos)                 # far enough: unchanged
    np.testing.assert_allclose(t, [0.1, 0.0, 1.0])
    t = s.separate(0, [0.5, 0.0, 1.0], pos)                 # right on it: back towards own
    np.testing.assert_allclose(t, [0.2, 0.0, 1.0])
    assert s.separated == 2


def test_close_pairs() -> None:
    s = make()
    pos = [[0, 0, 1], [0.2, 0, 1], [1, 0, 1], [1.1, 0, 1]]
    assert [(i, j) for i, j, _ in s.close_pairs(pos)] == [(0, 1), (2, 3)]
    assert s.close_pairs(pos)[0][2] == pytest.approx(0.2)
    assert s.close_pairs([[0, 0, 0], [1, 0, 0]]) == []
    assert s.violations == 2


def test_vehicle_problems_have_exact_reasons() -> None:
    s = make(battery_min=3.1, link_timeout=1.0)
    ok = dict(position=[0, 0, 1], connected=True, battery=3.9, age=0.1)
    assert s.vehicle_problem(**ok) is None
    assert s.vehicle_problem(**{**ok, "connected": False}) == "link lost"
    assert s.vehicle_problem(**{**ok, "age": 1.5}) == "no position update for 1.5 s"
    assert s.vehicle_problem(**{**ok, "battery": 3.05}) == "battery low (3.05 V < 3.10 V)"
    assert s.vehicle_problem(**{**ok, "position": [2.0, 0, 1]}) == \
        "geofence breach at (2.00, 0.00, 1.00)"
    assert s.vehicle_problem(**{**ok, "battery": None, "age": None}) is None
    off = make(battery_min=None, link_timeout=None, min_separation=None)
    assert off.vehicle_problem(position=[0, 0, 1], connected=True, battery=1.0,
                               age=99.0) is None
    assert off.separate(0, [0, 0, 1], [[0, 0, 1], [0, 0, 1]]).tolist() == [0, 0, 1]


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="larger than twice its margin"):
        SafetyConfig(fence_min=(0, 0, 0), fence_max=(0.1, 1, 1))
    with pytest.raises(ValueError, match="max_speed must be > 0"):
        SafetyConfig(max_speed=0)
