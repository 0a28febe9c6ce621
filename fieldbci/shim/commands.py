"""COMMAND_LONG / COMMAND_INT: every command gets exactly one COMMAND_ACK, unknown ones UNSUPPORTED."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import navigator
from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.modes import FlightMode

if TYPE_CHECKING:
    from fieldbci.shim.vehicle import Vehicle

M = mavlink2
ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED

# Messages REQUEST_MESSAGE can produce beyond the telemetry streams.
_EXTRA_REQUESTABLE = frozenset({
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
})


def handle_command(v: Vehicle, msg: MAVLinkMessage) -> None:
    if not v.for_me(msg.target_system, msg.target_component):
        return
    if msg.get_type() == "COMMAND_INT":
        # x, y are lat/lon x 1e7 in global frames; keep them as degrees in params 5, 6.
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z]
    else:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    try:
        result, after = _execute(v, msg.command, p)
    except (ValueError, OverflowError) as exc:  # int() of a NaN or inf parameter
        v.event_limited("rejected", f"command {msg.command}: bad parameter ({exc})")
        result, after = DENIED, None
    v.send(v.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
    if after is not None:
        after()


def _deny(v: Vehicle, cmd_name: str, why: str, result: int = REJECTED) -> tuple[int, None]:
    v.event("denied", f"{cmd_name}: {why}")
    v.statustext(M.MAV_SEVERITY_WARNING, f"{cmd_name} denied: {why}")
    return result, None


def _execute(v: Vehicle, cmd: int, p: list[float]):  # type: ignore[no-untyped-def]
    """(MAV_RESULT, optional action to run after the ACK went out)."""
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
        force = p[1] == 21196
        if p[0] == 1:
            why = v.arm(force, "command")
            return (ACCEPTED, None) if why is None else _deny(v, "arm", why)
        if p[0] == 0:
            why = v.disarm(force, "command")
            return (ACCEPTED, None) if why is None else _deny(v, "disarm", why)
        return _deny(v, "arm", f"param1 must be 0 or 1, got {p[0]}", DENIED)
    if cmd == M.MAV_CMD_NAV_TAKEOFF:
        if not v.armed:
            return _deny(v, "takeoff", "not armed")
        alt_m = v.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(p[6]):
            alt_m = p[6] - float(v.home_geodetic[2])
        gf_alt = v.params["GF_MAX_VER_DIST"]
        if not 0.5 <= alt_m <= (gf_alt if gf_alt > 0 else 1e4):
            return _deny(v, "takeoff", f"altitude {alt_m:.1f} m above home outside the envelope", DENIED)
        v.nav["takeoff_alt_m"] = alt_m
        why = v.set_mode(FlightMode.AUTO_TAKEOFF, "takeoff command")
        return (ACCEPTED, None) if why is None else _deny(v, "takeoff", why)
    if cmd == M.MAV_CMD_NAV_LAND:
        v.set_mode(FlightMode.AUTO_LAND, "land command")
        return ACCEPTED, None
    if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        v.set_mode(FlightMode.AUTO_RTL, "return command")
        return ACCEPTED, None
    if cmd == M.MAV_CMD_DO_SET_MODE:
        mode = v.mode_from_do_set_mode(p[0], p[1], p[2])
        if mode is None:
            return _deny(v, "set mode", f"unknown mode ({p[0]}, {p[1]}, {p[2]})", DENIED)
        why = v.set_mode(mode, "DO_SET_MODE")
        return (ACCEPTED, None) if why is None else _deny(v, f"mode {mode.name}", why)
    if cmd == M.MAV_CMD_MISSION_START:
        if not v.mission_items:
            return _deny(v, "mission start", "no mission uploaded")
        first = int(p[0]) if math.isfinite(p[0]) else 0
        if 0 <= first < len(v.mission_items):
            v.mission_current = first
        v.mission_complete = False
        why = v.set_mode(FlightMode.AUTO_MISSION, "MISSION_START")
        return (ACCEPTED, None) if why is None else _deny(v, "mission start", why)
    if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
        seq = int(p[0])
        if not 0 <= seq < len(v.mission_items):
            return _deny(v, "set current", f"item {seq} does not exist", DENIED)
        navigator.set_mission_current(v, seq)
        return ACCEPTED, None
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        speed = p[1]
        if speed == -1 or (math.isfinite(speed) and 0 < speed <= v.params["MPC_XY_VEL_MAX"]):
            v.nav["speed_mps"] = v.params["MPC_XY_CRUISE"] if speed == -1 else speed
            v.event("param", f"speed set to {v.nav['speed_mps']:g} m/s")
            return ACCEPTED, None
        return _deny(v, "change speed", f"speed {speed} m/s", DENIED)
    if cmd == M.MAV_CMD_DO_REPOSITION:
        return _reposition(v, p)
    if cmd == M.MAV_CMD_DO_SET_HOME:
        if p[0] == 1:
            target = v.pos_ned_m.copy()
        elif all(math.isfinite(x) for x in p[4:7]) and -90 <= p[4] <= 90 and -180 <= p[5] <= 180:
            target = v.global_to_ned(p[4], p[5], p[6])
        else:
            return _deny(v, "set home", "invalid position", DENIED)
        if not v.inside_geofence(target) or abs(float(target[2] - v.ground_ned_m[2])) > 100.0:
            return _deny(v, "set home", "position outside the geofence or far from the ground", DENIED)
        navigator.set_home(v, target)
        return ACCEPTED, None
    if cmd == M.MAV_CMD_REQUEST_MESSAGE:
        return _request_message(v, p[0])
    if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
        if not math.isfinite(p[0]) or not v.streams.set_interval(int(p[0]), p[1]):
            return _deny(v, "message interval", f"message {p[0]} cannot be streamed", DENIED)
        return ACCEPTED, None
    if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
        msg_id = int(p[0])
        if not v.streams.supports(msg_id):
            return _deny(v, "message interval", f"message {msg_id} is not streamed", DENIED)
        return ACCEPTED, lambda: v.send(v.mav.message_interval_encode(msg_id, v.streams.interval_us(msg_id)))
    if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return ACCEPTED, lambda: v.send(v.autopilot_version())
    if cmd == M.MAV_CMD_GET_HOME_POSITION:
        return ACCEPTED, lambda: v.send_stream(M.MAVLINK_MSG_ID_HOME_POSITION)
    v.event_limited("unsupported", f"command {cmd} is not supported")
    return UNSUPPORTED, None


def _request_message(v: Vehicle, raw_id: float):  # type: ignore[no-untyped-def]
    if not math.isfinite(raw_id):
        return DENIED, None
    msg_id = int(raw_id)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return ACCEPTED, lambda: v.send(v.autopilot_version())
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        return ACCEPTED, v.heartbeat
    if msg_id == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
        h = v.mission.home
        return ACCEPTED, lambda: v.send(v.mav.gps_global_origin_encode(
            int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)), v.t_ns // 1000))
    if v.streams.supports(msg_id):
        return ACCEPTED, lambda: v.send_stream(msg_id)
    v.event_limited("unsupported", f"message {msg_id} cannot be requested")
    return UNSUPPORTED, None


def _reposition(v: Vehicle, p: list[float]):  # type: ignore[no-untyped-def]
    if not v.armed or v.on_ground:
        return _deny(v, "reposition", "not flying")
    lat, lon, alt = p[4], p[5], p[6]
    target = v.pos_ned_m.copy()
    if math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180:
        target[:2] = v.global_to_ned(lat, lon, 0.0)[:2]
    if math.isfinite(alt):
        target[2] = float(v.global_to_ned(v.mission.home.lat_deg, v.mission.home.lon_deg, alt)[2])
    if not v.inside_geofence(target, margin_m=1.0):
        return _deny(v, "reposition", "target outside the geofence", DENIED)
    yaw = p[3] if math.isfinite(p[3]) else None  # DO_REPOSITION param4 is in radians
    if math.isfinite(p[0]) and p[0] > 0:
        v.nav["speed_mps"] = min(p[0], v.params["MPC_XY_VEL_MAX"])
    why = v.set_mode(FlightMode.AUTO_LOITER, "reposition")
    if why is not None:
        return _deny(v, "reposition", why)
    navigator.goto_and_hold(v, target, yaw)
    return ACCEPTED, None
