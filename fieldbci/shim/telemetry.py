"""The telemetry set MAVSDK's telemetry plugin reads, its default rates, and the builders.

Stream rates are in simulation time, as PX4 SITL's are in lockstep: at `--speed 5` a 20 Hz
stream arrives 100 times a wall second, so a controller sees the world at the rate it runs
in. HEARTBEAT alone is on wall time (MAVSDK's connection timeout is wall time), and is not
a stream here. All SI -> MAVLink integer scaling of the shim happens in this module and in
`codec`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.frames import euler_to_quaternion
from fieldbci.core.rates import GPS_FIX_HZ
from fieldbci.shim.codec import MAVLinkMessage, cdeg_heading, cms, lat_e7, mm

if TYPE_CHECKING:
    from fieldbci.shim.vehicle import Vehicle

M = mavlink2

# Default rates in Hz of sim time (about 100 messages per sim second per vehicle).
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: GPS_FIX_HZ,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
}
MAX_RATE_HZ = 400.0
MAX_INTERVAL_US = 100e6  # slower than one per 100 s is refused (and MESSAGE_INTERVAL is int32)  # one per physics step at most; the loop sends at most once per tick

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
)
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK

GPS_SATELLITES = 14
GPS_HDOP = 0.7


@dataclass
class Stream:
    msg_id: int
    interval_ns: int  # 0: off
    next_ns: int = 0


def interval_ns_from_hz(rate_hz: float) -> int:
    return 0 if rate_hz <= 0 else int(round(1e9 / min(rate_hz, MAX_RATE_HZ)))


class StreamTable:
    """Which messages are due; SET_MESSAGE_INTERVAL edits it."""

    def __init__(self) -> None:
        self.streams = {mid: Stream(mid, interval_ns_from_hz(hz)) for mid, hz in DEFAULT_RATES_HZ.items()}

    def supports(self, msg_id: int) -> bool:
        return msg_id in self.streams

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAVLink semantics: -1 off, 0 default, >0 the interval in microseconds."""
        s = self.streams.get(msg_id)
        if s is None or not math.isfinite(interval_us) or interval_us > MAX_INTERVAL_US:
            return False
        if interval_us < 0:
            s.interval_ns = 0
        elif interval_us == 0:
            s.interval_ns = interval_ns_from_hz(DEFAULT_RATES_HZ[msg_id])
        else:
            s.interval_ns = max(int(interval_us * 1000), interval_ns_from_hz(MAX_RATE_HZ))
        s.next_ns = 0
        return True

    def interval_us(self, msg_id: int) -> int:
        s = self.streams.get(msg_id)
        return -1 if s is None or s.interval_ns == 0 else s.interval_ns // 1000

    def due(self, t_ns: int) -> list[int]:
        out = []
        for s in self.streams.values():
            if s.interval_ns and t_ns >= s.next_ns:
                out.append(s.msg_id)
                # Stay on the grid, but never queue up a burst after a pause.
                s.next_ns = max(s.next_ns + s.interval_ns, t_ns - s.interval_ns + 1)
        return out


def build(v: Vehicle, msg_id: int) -> MAVLinkMessage | None:
    """The message `msg_id` describing vehicle `v` now, or None if the shim cannot build it."""
    fn = _BUILDERS.get(msg_id)
    return None if fn is None else fn(v)


def _boot_ms(v: Vehicle) -> int:
    return int(v.t_ns // 1_000_000) & 0xFFFFFFFF


def global_position_int(v: Vehicle) -> MAVLinkMessage:
    lat, lon, alt = v.est_geodetic
    vel = v.est_vel_ned_mps
    return v.mav.global_position_int_encode(
        _boot_ms(v), lat_e7(lat), lat_e7(lon), mm(alt), mm(alt - v.home_geodetic[2]),
        cms(vel[0]), cms(vel[1]), cms(vel[2]), cdeg_heading(v.rpy_rad[2]),
    )


def local_position_ned(v: Vehicle) -> MAVLinkMessage:
    p, vel = v.est_pos_ned_m, v.est_vel_ned_mps
    return v.mav.local_position_ned_encode(
        _boot_ms(v), float(p[0]), float(p[1]), float(p[2]), float(vel[0]), float(vel[1]), float(vel[2])
    )


def attitude(v: Vehicle) -> MAVLinkMessage:
    r, w = v.rpy_rad, v.rates_frd_radps
    return v.mav.attitude_encode(
        _boot_ms(v), float(r[0]), float(r[1]), float(r[2]), float(w[0]), float(w[1]), float(w[2])
    )


def attitude_quaternion(v: Vehicle) -> MAVLinkMessage:
    r, w = v.rpy_rad, v.rates_frd_radps
    q = euler_to_quaternion(float(r[0]), float(r[1]), float(r[2]))
    return v.mav.attitude_quaternion_encode(
        _boot_ms(v), q[0], q[1], q[2], q[3], float(w[0]), float(w[1]), float(w[2])
    )


def extended_sys_state(v: Vehicle) -> MAVLinkMessage:
    return v.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def sys_status(v: Vehicle) -> MAVLinkMessage:
    b = v.battery
    health = SENSORS | (PREARM if v.prearm_ok() else 0)
    return v.mav.sys_status_encode(
        SENSORS | PREARM, SENSORS | PREARM, health, 250,
        int(b.voltage_v * 1000), int(b.current_a * 100), int(round(b.remaining * 100)),
        0, 0, 0, 0, 0, 0,
    )


def battery_status(v: Vehicle) -> MAVLinkMessage:
    b = v.battery
    cells = [int(b.cell_voltage_v * 1000)] * min(b.n_cells, 10) + [65535] * (10 - min(b.n_cells, 10))
    charge = M.MAV_BATTERY_CHARGE_STATE_OK
    if b.remaining <= v.params["BAT_CRIT_THR"]:
        charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    elif b.remaining <= v.params["BAT_LOW_THR"]:
        charge = M.MAV_BATTERY_CHARGE_STATE_LOW
    return v.mav.battery_status_encode(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500, cells,
        int(b.current_a * 100), int(b.consumed_mah), -1, int(round(b.remaining * 100)),
        0, charge,
    )


def gps_raw_int(v: Vehicle) -> MAVLinkMessage:
    lat, lon, alt = v.gps_geodetic()
    vel = v.vel_ned_mps
    speed = math.hypot(float(vel[0]), float(vel[1]))
    cog = cdeg_heading(math.atan2(float(vel[1]), float(vel[0]))) if speed > 0.2 else 65535
    return v.mav.gps_raw_int_encode(
        int(v.t_ns // 1000), M.GPS_FIX_TYPE_3D_FIX, lat_e7(lat), lat_e7(lon), mm(alt),
        int(GPS_HDOP * 100), int(GPS_HDOP * 100), int(speed * 100), cog, GPS_SATELLITES,
    )


def home_position(v: Vehicle) -> MAVLinkMessage:
    lat, lon, alt = v.home_geodetic
    x, y, z = (float(a) for a in v.home_ned_m)
    return v.mav.home_position_encode(
        lat_e7(lat), lat_e7(lon), mm(alt), x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        int(v.t_ns // 1000),
    )


def system_time(v: Vehicle) -> MAVLinkMessage:
    return v.mav.system_time_encode(int(time.time() * 1e6), _boot_ms(v))


def mission_current(v: Vehicle) -> MAVLinkMessage:
    seq, total, state = v.mission_progress()
    return v.mav.mission_current_encode(seq, total, state, 0)


def odometry(v: Vehicle) -> MAVLinkMessage:
    p, vel, r, w = v.est_pos_ned_m, v.est_vel_ned_mps, v.rpy_rad, v.rates_frd_radps
    q = euler_to_quaternion(float(r[0]), float(r[1]), float(r[2]))
    # Velocity in the body frame, as MAV_FRAME_BODY_FRD asks.
    cy, sy = math.cos(float(r[2])), math.sin(float(r[2]))
    vb = np.array([cy * vel[0] + sy * vel[1], -sy * vel[0] + cy * vel[1], vel[2]])
    nan21 = [float("nan")] * 21
    return v.mav.odometry_encode(
        int(v.t_ns // 1000), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
        float(p[0]), float(p[1]), float(p[2]), list(q), float(vb[0]), float(vb[1]), float(vb[2]),
        float(w[0]), float(w[1]), float(w[2]), nan21, nan21, 0, M.MAV_ESTIMATOR_TYPE_GPS, 100,
    )


def highres_imu(v: Vehicle) -> MAVLinkMessage:
    a, w = v.accel_frd_mps2, v.rates_frd_radps
    return v.mav.highres_imu_encode(
        int(v.t_ns // 1000), float(a[0]), float(a[1]), float(a[2]), float(w[0]), float(w[1]), float(w[2]),
        0.2, 0.0, 0.4, 1013.25, 0.0, float(-v.pos_ned_m[2]), 25.0, 0x1FFF,
    )


_BUILDERS = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_ODOMETRY: odometry,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
}
