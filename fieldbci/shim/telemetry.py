"""The telemetry MAVSDK's telemetry plugin reads, and every other message the vehicle builds.

Each builder takes the vehicle's state and its encoder (`mav`) and returns one message; when
a message is due is the stream table's business (`streams`). All SI -> MAVLink integer
scaling of the shim goes through the saturating helpers of `codec`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.frames import euler_to_quaternion, yaw_rotation
from fieldbci.shim.codec import (
    UINT16_UNKNOWN,
    MAVLinkMessage,
    ca_i16,
    cdeg_heading,
    centi_u16,
    cms,
    cms_u16,
    int32,
    lat_e7,
    mm,
    mv_u16,
    percent_i8,
)
from fieldbci.shim.state import VehicleState

M = mavlink2
Builder = Callable[[VehicleState, Any], MAVLinkMessage]

PX4_FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 0xFF  # v1.14.0 release
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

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


def build(v: VehicleState, mav: Any, msg_id: int) -> MAVLinkMessage | None:
    """The message `msg_id` describing vehicle `v` now, or None if the shim cannot build it."""
    fn = _BUILDERS.get(msg_id)
    return None if fn is None else fn(v, mav)


def heartbeat(v: VehicleState, mav: Any) -> MAVLinkMessage:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if v.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
    if v.failsafe.bat_crit:
        status = M.MAV_STATE_CRITICAL
    return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, v.mode.custom_mode, status)


def autopilot_version(v: VehicleState, mav: Any) -> MAVLinkMessage:
    return mav.autopilot_version_encode(
        CAPABILITIES, PX4_FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, v.sysid,
    )


def gps_global_origin(v: VehicleState, mav: Any) -> MAVLinkMessage:
    h = v.config.home
    return mav.gps_global_origin_encode(lat_e7(h.lat_deg), lat_e7(h.lon_deg), mm(h.alt_m), _usec(v))


def _usec(v: VehicleState) -> int:
    return int(v.t_ns // 1000)


def _boot_ms(v: VehicleState) -> int:
    return int(v.t_ns // 1_000_000) & 0xFFFFFFFF


def global_position_int(v: VehicleState, mav: Any) -> MAVLinkMessage:
    lat, lon, alt = v.est_geodetic
    vel = v.est_vel_ned_mps
    return mav.global_position_int_encode(
        _boot_ms(v), lat_e7(lat), lat_e7(lon), mm(alt), mm(alt - v.home_geodetic[2]),
        cms(vel[0]), cms(vel[1]), cms(vel[2]), cdeg_heading(v.rpy_rad[2]),
    )


def local_position_ned(v: VehicleState, mav: Any) -> MAVLinkMessage:
    p, vel = v.est_pos_ned_m, v.est_vel_ned_mps
    return mav.local_position_ned_encode(
        _boot_ms(v), float(p[0]), float(p[1]), float(p[2]), float(vel[0]), float(vel[1]), float(vel[2])
    )


def attitude(v: VehicleState, mav: Any) -> MAVLinkMessage:
    r, w = v.rpy_rad, v.rates_frd_radps
    return mav.attitude_encode(
        _boot_ms(v), float(r[0]), float(r[1]), float(r[2]), float(w[0]), float(w[1]), float(w[2])
    )


def attitude_quaternion(v: VehicleState, mav: Any) -> MAVLinkMessage:
    r, w = v.rpy_rad, v.rates_frd_radps
    q = euler_to_quaternion(r)
    return mav.attitude_quaternion_encode(
        _boot_ms(v), float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(w[0]), float(w[1]), float(w[2])
    )


def extended_sys_state(v: VehicleState, mav: Any) -> MAVLinkMessage:
    return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def sys_status(v: VehicleState, mav: Any) -> MAVLinkMessage:
    b = v.battery
    health = SENSORS | (PREARM if v.prearm_ok() else 0)
    return mav.sys_status_encode(
        SENSORS | PREARM, SENSORS | PREARM, health, 250,
        mv_u16(b.voltage_v), ca_i16(b.current_a), percent_i8(b.remaining),
        0, 0, 0, 0, 0, 0,
    )


def battery_status(v: VehicleState, mav: Any) -> MAVLinkMessage:
    b = v.battery
    cells = [mv_u16(b.cell_voltage_v)] * min(b.n_cells, 10) + [UINT16_UNKNOWN] * (10 - min(b.n_cells, 10))
    charge = M.MAV_BATTERY_CHARGE_STATE_OK
    if b.remaining <= v.params["BAT_CRIT_THR"]:
        charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    elif b.remaining <= v.params["BAT_LOW_THR"]:
        charge = M.MAV_BATTERY_CHARGE_STATE_LOW
    return mav.battery_status_encode(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500, cells,
        ca_i16(b.current_a), int32(b.consumed_mah), -1, percent_i8(b.remaining),
        0, charge,
    )


def gps_raw_int(v: VehicleState, mav: Any) -> MAVLinkMessage:
    lat, lon, alt = v.gps_geodetic()
    vel = v.vel_ned_mps
    speed = math.hypot(float(vel[0]), float(vel[1]))
    cog = cdeg_heading(math.atan2(float(vel[1]), float(vel[0]))) if speed > 0.2 else 65535
    lost = bool(v.est.gps_lost[v.k])  # a gps_loss fault: no fix, no satellites (PX4 SITL `failure gps off`)
    return mav.gps_raw_int_encode(
        _usec(v), M.GPS_FIX_TYPE_NO_FIX if lost else M.GPS_FIX_TYPE_3D_FIX, lat_e7(lat), lat_e7(lon), mm(alt),
        centi_u16(GPS_HDOP), centi_u16(GPS_HDOP), cms_u16(speed), cog, 0 if lost else GPS_SATELLITES,
    )


def home_position(v: VehicleState, mav: Any) -> MAVLinkMessage:
    lat, lon, alt = v.home_geodetic
    x, y, z = (float(a) for a in v.home_ned_m)
    return mav.home_position_encode(
        lat_e7(lat), lat_e7(lon), mm(alt), x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        _usec(v),
    )


def system_time(v: VehicleState, mav: Any) -> MAVLinkMessage:
    return mav.system_time_encode(time.time_ns() // 1000, _boot_ms(v))


def mission_current(v: VehicleState, mav: Any) -> MAVLinkMessage:
    seq, total, state = v.mission_progress()
    return mav.mission_current_encode(seq, total, state, 0)


def odometry(v: VehicleState, mav: Any) -> MAVLinkMessage:
    p, vel, r, w = v.est_pos_ned_m, v.est_vel_ned_mps, v.rpy_rad, v.rates_frd_radps
    q = [float(c) for c in euler_to_quaternion(r)]
    # Velocity in the heading frame (the body frame without roll and pitch), as BODY_FRD asks here.
    vb = yaw_rotation(float(r[2])).T @ vel
    nan21 = [float("nan")] * 21
    return mav.odometry_encode(
        _usec(v), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
        float(p[0]), float(p[1]), float(p[2]), list(q), float(vb[0]), float(vb[1]), float(vb[2]),
        float(w[0]), float(w[1]), float(w[2]), nan21, nan21, 0, M.MAV_ESTIMATOR_TYPE_GPS, 100,
    )


def highres_imu(v: VehicleState, mav: Any) -> MAVLinkMessage:
    a, w = v.accel_frd_mps2, v.rates_frd_radps
    return mav.highres_imu_encode(
        _usec(v), float(a[0]), float(a[1]), float(a[2]), float(w[0]), float(w[1]), float(w[2]),
        0.2, 0.0, 0.4, 1013.25, 0.0, float(-v.pos_ned_m[2]), 25.0, 0x1FFF,
    )


_BUILDERS: dict[int, Builder] = {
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
