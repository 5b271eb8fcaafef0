"""Marker identity: assignment by start position, continuity, loss reporting."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from pybuzz.groundstation.mocap import (COASTING, LOST, TRACKING, UNASSIGNED, IdentityLost,
                                        MarkerTracker, SimulatedMocap)


def test_initial_assignment_uses_nearest_expected_start_whatever_the_marker_order() -> None:
    starts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    tr = MarkerTracker(starts)
    markers = np.array([[0.02, 1.01, 0.0], [0.01, -0.02, 0.0], [0.97, 0.03, 0.0]])
    pos = tr.update(markers, 0.0)
    assert tr.status == [TRACKING] * 3
    np.testing.assert_allclose(pos, markers[[1, 2, 0]])


def test_assignment_is_global_not_greedy() -> None:
    # greedy nearest-first would give marker A (0.45) to vehicle 0 and leave
    # vehicle 1 with B at 0.55 beyond its gate; the optimal assignment gives 0 B, 1 A
    starts = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    tr = MarkerTracker(starts, start_gate=0.3)
    pos = tr.update([[0.3, 0, 0], [-0.1, 0, 0]], 0.0)
    np.testing.assert_allclose(pos, [[-0.1, 0, 0], [0.3, 0, 0]])


def test_a_missing_vehicle_is_not_given_a_far_marker() -> None:
    tr = MarkerTracker([[0, 0, 0], [2, 0, 0]], start_gate=0.3)
    pos = tr.update([[0.05, 0, 0], [1.0, 0, 0]], 0.0)       # no marker near vehicle 1
    assert tr.status == [TRACKING, UNASSIGNED]
    assert np.isnan(pos[1]).all()
    tr.update([[0.05, 0, 0], [2.1, 0, 0]], 0.1)              # it shows up later
    assert tr.status == [TRACKING, TRACKING]


def _crossing(seed: int):
    """Two vehicles fly head-on at 1 m/s and pass 1 cm apart; 5 mm noise per
    axis, markers shuffled every frame, 100 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 2.0, 0.01)
    a = np.column_stack([-1.0 + t, 0.005 + 0 * t, 0.5 + 0 * t])
    b = np.column_stack([1.0 - t, -0.005 + 0 * t, 0.5 + 0 * t])
    frames = [(np.array([a[k], b[k]]) + rng.normal(0, 0.005, (2, 3)))[rng.permutation(2)]
              for k in range(len(t))]
    return t, a, b, frames


@pytest.mark.parametrize("seed", range(10))
def test_crossing_vehicles_keep_their_identity_under_noise(seed: int) -> None:
    t, a, b, frames = _crossing(seed)
    tr = MarkerTracker([a[0], b[0]], gate=0.1)
    for k, tk in enumerate(t):
        pos = tr.update(frames[k], tk)
        assert tr.status == [TRACKING, TRACKING]
        assert np.linalg.norm(pos[0] - a[k]) < 0.03, f"swapped at frame {k}"
        assert np.linalg.norm(pos[1] - b[k]) < 0.03, f"swapped at frame {k}"


def test_a_nearest_neighbour_tracker_would_swap_in_that_scene() -> None:
    """The scene above is hard: matching each vehicle to the marker nearest
    its last position (no prediction, no global assignment) swaps most times."""
    swapped = 0
    for seed in range(10):
        t, a, b, frames = _crossing(seed)
        last = np.array([a[0], b[0]])
        bad = False
        for k in range(len(t)):
            i0 = int(np.argmin(np.linalg.norm(frames[k] - last[0], axis=1)))
            last = np.array([frames[k][i0], frames[k][1 - i0]])
            bad |= bool(np.linalg.norm(last[0] - a[k]) > 0.03)
        swapped += int(bad)
    assert swapped >= 5


def test_lost_marker_coasts_then_is_reported(caplog: pytest.LogCaptureFixture) -> None:
    calls = []
    tr = MarkerTracker([[0, 0, 0], [1, 0, 0]], names=["cf0", "cf1"], max_missing=3,
                       on_lost=lambda k, t: calls.append((k, t.status[k])))
    tr.update([[0, 0, 0], [1, 0, 0]], 0.0)
    tr.update([[0, 0, 0], [1.01, 0, 0]], 0.1)
    with caplog.at_level(logging.WARNING, logger="pybuzz.groundstation.mocap"):
        for k in range(3):
            tr.update([[0, 0, 0]], 0.2 + 0.1 * k)
            assert tr.status == [TRACKING, COASTING]
            assert calls == []
        tr.update([[0, 0, 0], [5.0, 0, 0]], 0.5)       # a far marker does not save it
    assert tr.status == [TRACKING, LOST]
    assert calls == [(1, LOST)]
    assert np.isnan(tr.positions[1]).all()
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["mocap: cf1: no marker within 0.15 m, coasting",
                    "mocap: identity of cf1 lost (no marker within the gate for 4 frames)"]
    # a lost vehicle is not re-acquired silently, even by a marker right there
    tr.update([[0, 0, 0], [1.2, 0, 0]], 0.6)
    assert tr.status == [TRACKING, LOST]
    tr.reacquire(1, [1.2, 0, 0])
    tr.update([[0, 0, 0], [1.2, 0, 0]], 0.7)
    assert tr.status == [TRACKING, TRACKING]


def test_marker_back_within_the_coasting_window_keeps_the_identity() -> None:
    tr = MarkerTracker([[0, 0, 0]], max_missing=5)
    tr.update([[0, 0, 0]], 0.0)
    tr.update([], 0.1)
    tr.update([], 0.2)
    assert tr.status == [COASTING]
    tr.update([[0.02, 0, 0]], 0.3)
    assert tr.status == [TRACKING] and tr.tracks[0].missing == 0


def test_raise_policy() -> None:
    tr = MarkerTracker([[0, 0, 0]], names=["cf7"], max_missing=0, on_lost="raise")
    tr.update([[0, 0, 0]], 0.0)
    with pytest.raises(IdentityLost, match=r"^mocap: identity of cf7 lost \(no marker within "
                                           r"the gate for 1 frames\)$") as info:
        tr.update([], 0.1)
    assert info.value.index == 0 and info.value.name == "cf7"


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="expected positions must have shape"):
        MarkerTracker([0, 0, 0])
    with pytest.raises(ValueError, match="on_lost must be"):
        MarkerTracker([[0, 0, 0]], on_lost="ignore")
    with pytest.raises(ValueError, match="one name per expected position"):
        MarkerTracker([[0, 0, 0]], names=["a", "b"])


def test_simulated_mocap_shuffles_and_hides() -> None:
    src = SimulatedMocap([lambda: (0, 0, 0), lambda: (1, 0, 0), lambda: (2, 0, 0)], seed=3)
    src.hide(1, 1.0, 2.0)
    f0 = src.frame(0.0)
    assert sorted(f0[:, 0].tolist()) == [0.0, 1.0, 2.0]
    assert sorted(src.frame(1.5)[:, 0].tolist()) == [0.0, 2.0]
    assert sorted(src.frame(2.0)[:, 0].tolist()) == [0.0, 1.0, 2.0]
    orders = {tuple(src.frame(0.0)[:, 0].tolist()) for _ in range(20)}
    assert len(orders) > 1
