"""CrazyflieBody: point mass + yaw with the on-board cascaded controller."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pybuzz.physics.catenary import G
from pybuzz.physics.uav import CrazyflieBody, CrazyflieParams

DT = 0.01


def run(body: CrazyflieBody, seconds: float, force=None) -> np.ndarray:
    out = []
    for _ in range(int(round(seconds / DT))):
        body.step(DT, force)
        out.append(np.r_[body.position, body.velocity])
    return np.array(out)


def test_constants_and_initial_state() -> None:
    b = CrazyflieBody((1.0, 2.0, 0.0), yaw=0.5)
    assert CrazyflieBody.MASS == 0.027 and CrazyflieBody.MAX_TAKEOFF_MASS == 0.042
    assert b.params.max_thrust == pytest.approx(0.042 * G)
    assert b.position.tolist() == [1.0, 2.0, 0.0] and b.velocity.tolist() == [0.0, 0.0, 0.0]
    assert b.motors_on is False and b.thrust == 0.0 and b.thrust_saturated is False
    run(b, 1.0)  # motors off on the ground: stays put
    assert b.position.tolist() == [1.0, 2.0, 0.0]
    b.set_position_setpoint((1.0, 2.0, 0.5))
    assert b.motors_on is True


def test_take_off_and_hover_hold() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.0))
    b.set_position_setpoint((0.0, 0.0, 0.8))
    tr = run(b, 6.0)
    assert tr[:, 2].max() < 0.8 + 0.01  # no overshoot beyond 1 cm
    assert b.position == pytest.approx([0.0, 0.0, 0.8], abs=3e-3)
    hold = run(b, 3.0)
    assert np.abs(hold[:, 2] - 0.8).max() < 3e-3
    assert b.thrust == pytest.approx(CrazyflieBody.MASS * G, rel=1e-3)
    assert not b.thrust_saturated


def test_step_response_settles_without_overshoot() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_position_setpoint((1.0, 0.0, 0.8))
    tr = run(b, 5.0)
    t = np.arange(1, len(tr) + 1) * DT
    assert tr[:, 0].max() < 1.0 + 0.02  # overshoot below 2 cm
    outside = np.nonzero(np.abs(tr[:, 0] - 1.0) > 0.02)[0]
    assert t[outside[-1]] < 2.5  # within 2 cm of the target after 2.5 s
    assert np.abs(tr[:, 2] - 0.8).max() < 1e-3


def test_velocity_limit_respected() -> None:
    """The firmware limits the velocity *setpoint* (xyVelMax = zVelMax = 1 m/s);
    the tracked velocity may exceed it by the PI loop's small overshoot (< 2 %)."""
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_position_setpoint((3.0, 4.0, 0.8))
    tr = run(b, 6.0)
    vxy = np.hypot(tr[:, 3], tr[:, 4])
    assert vxy.max() <= 1.02
    assert vxy.max() > 0.95  # it does cruise at the limit
    b.set_velocity_setpoint((2.0, 0.0, 3.0))
    tr = run(b, 3.0)
    assert np.hypot(tr[:, 3], tr[:, 4]).max() <= 1.02
    assert tr[:, 5].max() <= 1.02
    assert b.velocity[0] == pytest.approx(1.0, abs=0.02)


def test_velocity_feed_forward_tracks_a_moving_setpoint() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    v = 0.3
    for k in range(400):
        t = k * DT
        b.set_position_setpoint((v * t, 0.0, 0.8), velocity_ff=(v, 0.0, 0.0))
        b.step(DT)
    assert b.velocity[0] == pytest.approx(v, abs=0.01)
    assert b.position[0] == pytest.approx(v * 399 * DT, abs=0.02)


def test_payload_within_margin_is_carried() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_position_setpoint((0.0, 0.0, 0.8))
    run(b, 5.0, (0.0, 0.0, -0.010 * G))  # 10 g hanging weight
    assert b.position[2] == pytest.approx(0.8, abs=0.01)
    assert not b.thrust_saturated
    assert b.thrust == pytest.approx(0.037 * G, rel=1e-2)


def test_payload_beyond_margin_saturates_and_sinks() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_position_setpoint((0.0, 0.0, 0.8))
    sat = []
    for _ in range(300):  # 20 g: 5 g more than the 15 g margin
        b.step(DT, (0.0, 0.0, -0.020 * G))
        sat.append(b.thrust_saturated)
    assert all(sat[50:])
    assert b.thrust == pytest.approx(b.params.max_thrust, rel=1e-6)
    assert b.position[2] < 0.8 - 0.3
    assert b.velocity[2] < 0 or b.position[2] == 0.0


def test_tilt_limit_bounds_horizontal_acceleration() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_velocity_setpoint((1.0, 0.0, 0.0))
    tr = run(b, 0.3)
    acc = np.diff(tr[:, 3]) / DT
    assert acc.max() <= G * math.tan(b.params.max_tilt) * 1.001


def test_stop_cuts_motors_and_falls_to_the_ground() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.stop()
    assert b.motors_on is False
    tr = run(b, 1.0)
    assert b.thrust == 0.0
    assert b.position[2] == 0.0 and b.velocity.tolist() == [0.0, 0.0, 0.0]
    # free fall first: z = 0.8 - g t^2 / 2 (drag is tiny)
    assert tr[19, 2] == pytest.approx(0.8 - 0.5 * G * 0.2 ** 2, abs=0.01)


def test_yaw_setpoint_and_rate() -> None:
    b = CrazyflieBody((0.0, 0.0, 0.8))
    b.start_hovering()
    b.set_position_setpoint((0.0, 0.0, 0.8), yaw=1.0)
    run(b, 3.0)
    assert b.yaw == pytest.approx(1.0, abs=1e-3)
    b.set_velocity_setpoint((0.0, 0.0, 0.0), yaw_rate=0.5)
    run(b, 1.0)
    assert b.yaw == pytest.approx(1.5, abs=1e-4)
    with pytest.raises(ValueError, match="dt must be > 0"):
        b.step(0.0)


def test_custom_params() -> None:
    b = CrazyflieBody(params=CrazyflieParams(max_velocity_xy=0.5, ground_z=None))
    b.stop()
    run(b, 0.5)
    assert b.position[2] < -1.0  # no ground: keeps falling
    b2 = CrazyflieBody((0.0, 0.0, 1.0), params=CrazyflieParams(max_velocity_xy=0.5))
    b2.start_hovering()
    b2.set_position_setpoint((5.0, 0.0, 1.0))
    tr = run(b2, 3.0)
    assert np.hypot(tr[:, 3], tr[:, 4]).max() <= 0.51
