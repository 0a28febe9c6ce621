"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT, checked before they fly.

PX4's rule: OFFBOARD needs a live setpoint stream to be entered and leaves it (failsafe) when
the stream stops for COM_OF_LOSS_T of wall time (of sim time in lockstep). A setpoint with a NaN or infinite field in
a used part is ignored (it does not keep the stream alive); speeds are limited to the
vehicle's envelope; positions are pulled inside the geofence and above the ground.
Accelerations are not supported: a setpoint that only commands acceleration is ignored.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.frames import wrap_pi, yaw_rotation
from fieldbci.shim.codec import MAVLinkMessage, deg_from_e7
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.outbox import Actuator, Outbox
from fieldbci.shim.state import POS_BITS, VEL_BITS, YAW_IGNORE, Setpoint, VehicleState

M = mavlink2
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                          M.MAV_FRAME_BODY_OFFSET_NED})
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT})


def handle_local(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    # Ignored fields may hold NaN or inf; rotating them must not warn (they are dropped later).
    with np.errstate(invalid="ignore", over="ignore"):
        _handle_local(v, out, msg)


def setpoint_key(type_mask: int, pos: tuple[float, float, float], vel: tuple[float, float, float]) -> tuple[object, ...]:
    """What a local setpoint commands, as the float32 values on the wire (yaw left out).

    A lockstep client counts the changes of this key in what it sends, the vehicle in what it
    receives: the world steps on only once every change the client sent has arrived (a
    datagram may reach the vehicle after the client's grant on the side channel).
    """
    key: list[object] = []
    if type_mask & POS_BITS == 0:
        key += ["p", *(float(np.float32(x)) for x in pos)]
    if type_mask & VEL_BITS == 0:
        key += ["v", *(float(np.float32(x)) for x in vel)]
    return tuple(key)


def _handle_local(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not v.for_me(msg.target_system, msg.target_component):
        return
    key = setpoint_key(msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
    if key != v.setpoint_key:
        v.setpoint_key = key
        v.setpoint_changes += 1
    frame = msg.coordinate_frame
    if frame not in LOCAL_FRAMES:
        out.event_limited("rejected", f"offboard setpoint in unsupported frame {frame}")
        return
    pos = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
    vel = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
    if not (np.all(np.abs(pos) < 1e7) or msg.type_mask & POS_BITS) or not (
        np.all(np.abs(vel) < 1e4) or msg.type_mask & VEL_BITS
    ):
        out.event_limited("rejected", "offboard setpoint with NaN, infinite or absurd values ignored")
        return
    # Body frames are the heading frame here (forward, right, down): the one rotation of core.frames.
    heading_to_ned = yaw_rotation(float(v.rpy_rad[2]))
    if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        vel = heading_to_ned @ vel
    if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        if frame == M.MAV_FRAME_BODY_OFFSET_NED:
            pos = heading_to_ned @ pos
        pos = pos + v.pos_ned_m
    _accept(v, out, msg.type_mask, pos, vel, msg.yaw)


def handle_global(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not v.for_me(msg.target_system, msg.target_component):
        return
    frame = msg.coordinate_frame
    if frame not in GLOBAL_FRAMES:
        out.event_limited("rejected", f"offboard setpoint in unsupported frame {frame}")
        return
    lat, lon = deg_from_e7(msg.lat_int), deg_from_e7(msg.lon_int)
    alt = float(msg.alt)
    if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
        alt += float(v.home_geodetic[2])
    pos = v.global_to_ned(lat, lon, alt) if math.isfinite(alt) else np.full(3, np.nan)
    vel = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
    _accept(v, out, msg.type_mask, pos, vel, msg.yaw)


def _accept(v: VehicleState, out: Outbox, mask: int, pos: NDArray[np.float64], vel: NDArray[np.float64],
            yaw: float) -> None:
    use_pos = mask & POS_BITS == 0
    use_vel = mask & VEL_BITS == 0
    partial = (mask & POS_BITS not in (0, POS_BITS)) or (mask & VEL_BITS not in (0, VEL_BITS))
    if partial or not (use_pos or use_vel):
        out.event_limited("rejected", f"offboard type_mask {mask} not supported (position and/or velocity only)")
        return
    yaw_rad: float | None = None if mask & YAW_IGNORE else float(yaw)
    used = ([*pos] if use_pos else []) + ([*vel] if use_vel else []) + ([yaw_rad] if yaw_rad is not None else [])
    if not all(math.isfinite(x) for x in used):
        out.event_limited("rejected", "offboard setpoint with a NaN or infinite value ignored")
        return
    sp_pos = None
    sp_vel = None
    if use_pos:
        sp_pos = v.clamp_to_geofence(pos)
        if float(np.max(np.abs(sp_pos - pos))) > 1e-6:
            out.event_limited("clamped", "offboard position setpoint pulled inside the geofence / above ground")
    if use_vel:
        sp_vel = limit_velocity(v, vel)
        if float(np.max(np.abs(sp_vel - vel))) > 1e-6:
            out.event_limited("clamped", "offboard velocity setpoint limited to the envelope")
    new = Setpoint(sp_pos, sp_vel, None if yaw_rad is None else float(wrap_pi(yaw_rad)))
    # A client re-sends its newest setpoint on its own clock (MAVSDK: 20 Hz of wall time); the
    # same setpoint again only keeps the stream alive. Handing it to the flight controller
    # would re-run its outer loop at a wall-clock moment, and no two runs would fly alike.
    repeat = v.setpoint is not None and same_setpoint(v.setpoint, new)
    v.setpoint = new
    v.setpoint_wall_s = v.now_wall_s
    v.setpoint_t_ns = v.t_ns
    if v.mode is FlightMode.OFFBOARD and v.armed and not repeat:
        apply(v.setpoint, out.fc)


def same_setpoint(a: Setpoint, b: Setpoint) -> bool:
    def same(x: NDArray[np.float64] | None, y: NDArray[np.float64] | None) -> bool:
        return (x is None and y is None) or (x is not None and y is not None and bool(np.array_equal(x, y)))

    return same(a.pos_ned_m, b.pos_ned_m) and same(a.vel_ned_mps, b.vel_ned_mps) and a.yaw_rad == b.yaw_rad


def limit_velocity(v: VehicleState, vel: NDArray[np.float64]) -> NDArray[np.float64]:
    """`vel` within MPC_XY_VEL_MAX horizontally and the climb/descent limits."""
    out = np.array(vel, dtype=np.float64)
    vmax = v.params["MPC_XY_VEL_MAX"]
    h = math.hypot(float(out[0]), float(out[1]))
    if h > vmax:
        out[:2] *= vmax / h
    out[2] = min(max(out[2], -v.params["MPC_Z_VEL_MAX_UP"]), v.params["MPC_Z_VEL_MAX_DN"])
    return out


def apply(sp: Setpoint | None, fc: Actuator) -> None:
    """Hand the setpoint to the flight controller (vehicle armed, in OFFBOARD)."""
    if sp is None:
        return
    if sp.pos_ned_m is not None:
        fc.set_position(sp.pos_ned_m, sp.yaw_rad, sp.vel_ned_mps)
    elif sp.vel_ned_mps is not None:
        fc.set_velocity(sp.vel_ned_mps, sp.yaw_rad)
