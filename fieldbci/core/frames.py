"""Frames: local NED about the mission home, body FRD, geodetic WGS-84, ENU for Foxglove.

The local tangent plane uses the WGS-84 radii of curvature at home, which is exact to well
under a centimetre over the few hundred metres a formation mission spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class Geodetic:
    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level


def _radii_m(lat_deg: float) -> tuple[float, float]:
    """Meridian (north) and prime-vertical (east) radii of curvature at a latitude."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    r_n = WGS84_A_M * (1.0 - WGS84_E2) / (w**3)
    r_e = WGS84_A_M / w
    return r_n, r_e


def ned_to_geodetic(home: Geodetic, pos_ned_m: ArrayLike) -> NDArray[np.float64]:
    """Local NED (m, ..., 3) to geodetic (..., 3) as [lat_deg, lon_deg, alt_m]."""
    p = np.asarray(pos_ned_m, dtype=np.float64)
    r_n, r_e = _radii_m(home.lat_deg)
    lat = home.lat_deg + np.degrees(p[..., 0] / r_n)
    lon = home.lon_deg + np.degrees(p[..., 1] / (r_e * math.cos(math.radians(home.lat_deg))))
    alt = home.alt_m - p[..., 2]
    return np.stack([lat, lon, alt], axis=-1)


def geodetic_to_ned(home: Geodetic, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> NDArray[np.float64]:
    """Geodetic to local NED (m) about `home`; inverse of `ned_to_geodetic`."""
    r_n, r_e = _radii_m(home.lat_deg)
    north = np.radians(np.asarray(lat_deg, dtype=np.float64) - home.lat_deg) * r_n
    east = np.radians(np.asarray(lon_deg, dtype=np.float64) - home.lon_deg) * (
        r_e * math.cos(math.radians(home.lat_deg))
    )
    down = home.alt_m - np.asarray(alt_m, dtype=np.float64)
    return np.stack([north, east, down], axis=-1)


def ned_to_enu(v_ned: ArrayLike) -> NDArray[np.float64]:
    """NED vector(s) to ENU: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v_ned, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def yaw_rotation(yaw_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) from the heading frame (forward, right, down) to NED."""
    y = np.asarray(yaw_rad, dtype=np.float64)
    c, s = np.cos(y), np.sin(y)
    z, o = np.zeros_like(y), np.ones_like(y)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], axis=-2
    )


def euler_to_quaternion(rpy_rad: ArrayLike) -> NDArray[np.float64]:
    """ZYX Euler angles (..., 3) [roll, pitch, yaw] of the FRD body in NED -> unit quaternions (..., 4) (w, x, y, z)."""
    h = 0.5 * np.asarray(rpy_rad, dtype=np.float64)
    cr, sr = np.cos(h[..., 0]), np.sin(h[..., 0])
    cp, sp = np.cos(h[..., 1]), np.sin(h[..., 1])
    cy, sy = np.cos(h[..., 2]), np.sin(h[..., 2])
    return np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)


def quaternion_to_euler(q: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions (..., 4) (w, x, y, z) -> ZYX Euler angles (..., 3) (yaw in [-pi, pi))."""
    qa = np.asarray(q, dtype=np.float64)
    w, x, y, z = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.minimum(np.maximum(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = wrap_pi(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    return np.stack([roll, pitch, yaw], axis=-1)


def wrap_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi
