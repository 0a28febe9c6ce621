"""Frames: geodetic round trip, ENU swap, yaw rotation, quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldbci.core.frames import (
    Geodetic,
    euler_to_quaternion,
    geodetic_to_ned,
    ned_to_enu,
    ned_to_geodetic,
    quaternion_to_euler,
    wrap_pi,
    yaw_rotation,
)
from fieldbci.core.units import s_to_ns

HOME = Geodetic(47.397742, 8.545594, 488.0)


def test_geodetic_round_trip_and_scale() -> None:
    p = np.array([[100.0, -50.0, -30.0], [0.0, 0.0, 0.0]])
    g = ned_to_geodetic(HOME, p)
    assert g[1] == pytest.approx([HOME.lat_deg, HOME.lon_deg, HOME.alt_m])
    assert g[0, 2] == pytest.approx(518.0)
    back = geodetic_to_ned(HOME, g[:, 0], g[:, 1], g[:, 2])
    assert back == pytest.approx(p, abs=1e-9)
    # One degree of latitude at 47.4 deg is about 111.2 km (WGS-84 meridian arc).
    one_deg = geodetic_to_ned(HOME, HOME.lat_deg + 1.0, HOME.lon_deg, HOME.alt_m)
    assert one_deg[0] == pytest.approx(111_200, rel=2e-3)


def test_enu_and_yaw_rotation() -> None:
    assert ned_to_enu([1.0, 2.0, 3.0]) == pytest.approx([2.0, 1.0, -3.0])
    r = yaw_rotation(math.pi / 2)
    assert r @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, 1.0, 0.0])  # forward = east
    assert r @ np.array([0.0, 1.0, 0.0]) == pytest.approx([-1.0, 0.0, 0.0])  # right = south
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_quaternion_of_pure_yaw_and_unit_norm() -> None:
    w, x, y, z = euler_to_quaternion([0.0, 0.0, math.pi / 2])
    assert (w, x, y, z) == pytest.approx((math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))
    q = euler_to_quaternion([0.3, -0.2, 2.0])
    assert float(np.sum(q * q)) == pytest.approx(1.0)
    # Batched: (B, 3) -> (B, 4), each row the scalar call's.
    rpy = np.array([[0.1, -0.2, 3.0], [-0.5, 0.3, -1.0], [0.0, 0.0, 0.0]])
    qs = euler_to_quaternion(rpy)
    assert qs.shape == (3, 4) and np.array_equal(qs[1], euler_to_quaternion(rpy[1]))
    np.testing.assert_allclose(quaternion_to_euler(qs), rpy, atol=1e-12)
    assert quaternion_to_euler(euler_to_quaternion([0.0, 0.0, math.pi]))[2] == pytest.approx(-math.pi)


def test_seconds_to_ns_is_exact_for_physics_step() -> None:
    assert s_to_ns(0.0025) == 2_500_000
    assert s_to_ns(3600.0) == 3_600_000_000_000
