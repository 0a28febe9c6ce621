"""The flight controller's math, without a simulator: mixer, limits, modes."""

from __future__ import annotations

import numpy as np
import pytest

from fieldbci.dynamics import airframe as af
from fieldbci.dynamics.controller import MIX, UNMIX, ControllerLimits, FlightController, Mode


def _hover_state(n: int) -> tuple[np.ndarray, ...]:
    z = np.zeros((n, 3))
    pos = z.copy()
    pos[:, 2] = -10.0
    return pos, z.copy(), z.copy(), z.copy(), np.zeros(n, dtype=bool)


def test_mixer_inverts_and_has_the_x_quad_signs() -> None:
    np.testing.assert_allclose(MIX @ UNMIX, np.eye(4), atol=1e-12)
    # Positive roll torque (right wing down) comes from the left rotors (AL, FL).
    t = UNMIX @ np.array([4.0, 0.1, 0.0, 0.0])
    assert t[1] > 1.0 and t[2] > 1.0 and t[0] < 1.0 and t[3] < 1.0
    # Positive pitch (nose up) from the front rotors (FR, FL).
    t = UNMIX @ np.array([4.0, 0.0, 0.1, 0.0])
    assert t[0] > 1.0 and t[2] > 1.0
    # Positive yaw from the rotors whose reaction yaws right (FR, AL).
    t = UNMIX @ np.array([4.0, 0.0, 0.0, 0.01])
    assert t[0] > 1.0 and t[1] > 1.0 and t[2] < 1.0


def test_hover_commands_the_hover_throttle_on_all_motors() -> None:
    c = FlightController(3)
    for k in range(3):
        c.arm(k)
        c.set_position(k, [0.0, 0.0, -10.0], yaw_rad=0.0)
    cmd = c.compute(*_hover_state(3))
    hover_u = float(af.throttle_for_thrust(np.array(af.HOVER_THRUST_N)))
    np.testing.assert_allclose(cmd, hover_u, atol=1e-9)
    assert 0.40 < hover_u < 0.43  # the JSBSim F450 hovers at about 0.412


def test_tilt_and_speed_limits_hold_for_huge_errors() -> None:
    lim = ControllerLimits()
    c = FlightController(2, limits=lim)
    c.arm(0)
    c.arm(1)
    c.set_position(0, [1000.0, 1000.0, -10.0], yaw_rad=0.0)
    c.set_velocity(1, [50.0, 0.0, -20.0], yaw_rad=0.0)
    c.compute(*_hover_state(2))
    tilt = np.arccos(np.cos(c.att_sp[:, 0]) * np.cos(c.att_sp[:, 1]))
    assert np.all(tilt <= lim.max_tilt_rad + 1e-9)
    assert tilt[0] == pytest.approx(lim.max_tilt_rad, abs=1e-6)
    assert np.all(c.motor_cmd <= af.throttle_for_thrust(np.array(lim.max_thrust_n)) + 1e-9)


def test_modes_and_arming() -> None:
    c = FlightController(2)
    assert c.mode(0) == Mode.DISARMED
    c.arm(0)
    assert c.mode(0) == Mode.IDLE
    cmd = c.compute(*_hover_state(2))
    assert cmd[0] == pytest.approx([ControllerLimits().idle_throttle] * 4)
    assert np.all(cmd[1] == 0.0)
    c.set_velocity(0, [1.0, 0.0, 0.0])
    assert c.mode(0) == Mode.VELOCITY
    c.land(0)
    assert c.mode(0) == Mode.LAND
    c.disarm(0)
    assert c.mode(0) == Mode.DISARMED
    with pytest.raises(RuntimeError, match="vehicle 1 is disarmed"):
        c.set_position(1, [0.0, 0.0, -5.0])
