"""COMMAND_LONG / COMMAND_INT: every command gets exactly one COMMAND_ACK, unknown ones UNSUPPORTED.

Each supported MAV_CMD has its own small function in `_COMMANDS`; it returns an `Outcome`:
the MAV_RESULT, and optionally what to send after the ACK went out (MAVSDK waits for the ACK
before it reads the answer to a request).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import commander, navigator, telemetry
from fieldbci.shim.codec import MAVLinkMessage, deg_from_e7
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

M = mavlink2
ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
MAX_TAKEOFF_ALT_M = 1e4  # without a geofence ceiling
MAX_HOME_HEIGHT_M = 100.0  # a new home this far above or below the ground is refused


class Outcome(NamedTuple):
    result: int
    after: Callable[[], object] | None = None


Params = list[float]  # params 1..7 as indices 0..6 (COMMAND_INT's x, y already in degrees)
Handler = Callable[[VehicleState, Outbox, Params], Outcome]


def handle_command(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not v.for_me(msg.target_system, msg.target_component):
        return
    if msg.get_type() == "COMMAND_INT":
        # x, y are lat/lon x 1e7 in global frames; keep them as degrees in params 5, 6.
        p = [msg.param1, msg.param2, msg.param3, msg.param4, deg_from_e7(msg.x), deg_from_e7(msg.y), msg.z]
    else:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    handler = _COMMANDS.get(msg.command)
    try:
        outcome = _unsupported(out, msg.command) if handler is None else handler(v, out, p)
    except (ValueError, OverflowError) as exc:  # int() of a NaN or inf parameter
        out.event_limited("rejected", f"command {msg.command}: bad parameter ({exc})")
        outcome = Outcome(DENIED)
    out.send(out.mav.command_ack_encode(msg.command, outcome.result, 0, 0, msg.get_srcSystem(),
                                        msg.get_srcComponent()))
    if outcome.after is not None:
        outcome.after()


def _unsupported(out: Outbox, cmd: int) -> Outcome:
    out.event_limited("unsupported", f"command {cmd} is not supported")
    return Outcome(UNSUPPORTED)


def _deny(out: Outbox, cmd_name: str, why: str, result: int = REJECTED) -> Outcome:
    out.event("denied", f"{cmd_name}: {why}")
    out.statustext(M.MAV_SEVERITY_WARNING, f"{cmd_name} denied: {why}")
    return Outcome(result)


def _done(out: Outbox, cmd_name: str, why: str | None) -> Outcome:
    """ACCEPTED if the commander did it (`why` is None), else TEMPORARILY_REJECTED with the reason."""
    return Outcome(ACCEPTED) if why is None else _deny(out, cmd_name, why)


def _arm_disarm(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    force = p[1] == commander.FORCE_MAGIC
    if p[0] == 1:
        return _done(out, "arm", commander.arm(v, out, force, "command"))
    if p[0] == 0:
        return _done(out, "disarm", commander.disarm(v, out, force, "command"))
    return _deny(out, "arm", f"param1 must be 0 or 1, got {p[0]}", DENIED)


def _takeoff(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if not v.armed:
        return _deny(out, "takeoff", "not armed")
    alt_m = v.params["MIS_TAKEOFF_ALT"]
    if math.isfinite(p[6]):
        alt_m = p[6] - float(v.home_geodetic[2])
    gf_alt = v.params["GF_MAX_VER_DIST"]
    if not 0.5 <= alt_m <= (gf_alt if gf_alt > 0 else MAX_TAKEOFF_ALT_M):
        return _deny(out, "takeoff", f"altitude {alt_m:.1f} m above home outside the envelope", DENIED)
    v.nav.takeoff_alt_m = alt_m
    return _done(out, "takeoff", commander.set_mode(v, out, FlightMode.AUTO_TAKEOFF, "takeoff command"))


def _land(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    commander.set_mode(v, out, FlightMode.AUTO_LAND, "land command")
    return Outcome(ACCEPTED)


def _return_to_launch(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    commander.set_mode(v, out, FlightMode.AUTO_RTL, "return command")
    return Outcome(ACCEPTED)


def _set_mode(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    mode = commander.mode_from_do_set_mode(p[0], p[1], p[2])
    if mode is None:
        return _deny(out, "set mode", f"unknown mode ({p[0]}, {p[1]}, {p[2]})", DENIED)
    return _done(out, f"mode {mode.name}", commander.set_mode(v, out, mode, "DO_SET_MODE"))


def _mission_start(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if not v.mission.items:
        return _deny(out, "mission start", "no mission uploaded")
    first = int(p[0]) if math.isfinite(p[0]) else 0
    if 0 <= first < len(v.mission.items):
        v.mission.set_current(first)
    v.mission.complete = False
    return _done(out, "mission start", commander.set_mode(v, out, FlightMode.AUTO_MISSION, "MISSION_START"))


def _set_mission_current(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    seq = int(p[0])
    if not 0 <= seq < len(v.mission.items):
        return _deny(out, "set current", f"item {seq} does not exist", DENIED)
    navigator.set_mission_current(v, out, seq)
    return Outcome(ACCEPTED)


def _change_speed(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    speed = p[1]
    if speed == -1 or (math.isfinite(speed) and 0 < speed <= v.params["MPC_XY_VEL_MAX"]):
        navigator.set_speed(v, speed)
        out.event("param", f"speed set to {navigator.speed_mps(v):g} m/s")
        return Outcome(ACCEPTED)
    return _deny(out, "change speed", f"speed {speed} m/s", DENIED)


def _valid_lat_lon(lat: float, lon: float) -> bool:
    return math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180


def _reposition(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if not v.armed or v.on_ground:
        return _deny(out, "reposition", "not flying")
    lat, lon, alt = p[4], p[5], p[6]
    target = v.pos_ned_m.copy()
    if _valid_lat_lon(lat, lon):
        target[:2] = v.global_to_ned(lat, lon, 0.0)[:2]
    if math.isfinite(alt):
        target[2] = float(v.global_to_ned(v.config.home.lat_deg, v.config.home.lon_deg, alt)[2])
    if not v.inside_geofence(target, margin_m=1.0):
        return _deny(out, "reposition", "target outside the geofence", DENIED)
    yaw = p[3] if math.isfinite(p[3]) else None  # DO_REPOSITION param4 is in radians
    if math.isfinite(p[0]) and p[0] > 0:
        navigator.set_speed(v, p[0])
    why = commander.set_mode(v, out, FlightMode.AUTO_LOITER, "reposition")
    if why is not None:
        return _deny(out, "reposition", why)
    navigator.goto_and_hold(v, target, yaw)
    return Outcome(ACCEPTED)


def _set_home(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if p[0] == 1:
        target = v.pos_ned_m.copy()
    elif math.isfinite(p[6]) and _valid_lat_lon(p[4], p[5]):
        target = v.global_to_ned(p[4], p[5], p[6])
    else:
        return _deny(out, "set home", "invalid position", DENIED)
    if not v.inside_geofence(target) or abs(float(target[2] - v.ground_ned_m[2])) > MAX_HOME_HEIGHT_M:
        return _deny(out, "set home", "position outside the geofence or far from the ground", DENIED)
    navigator.set_home(v, out, target)
    return Outcome(ACCEPTED)


def _request_message(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if not math.isfinite(p[0]):
        return Outcome(DENIED)
    msg_id = int(p[0])
    build = _REQUESTABLE.get(msg_id)
    if build is not None:
        return Outcome(ACCEPTED, lambda: out.send(build(v, out.mav)))
    if v.streams.supports(msg_id):
        return Outcome(ACCEPTED, lambda: out.stream(msg_id))
    out.event_limited("unsupported", f"message {msg_id} cannot be requested")
    return Outcome(UNSUPPORTED)


def _set_message_interval(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    if not math.isfinite(p[0]) or not v.streams.set_interval(int(p[0]), p[1]):
        return _deny(out, "message interval", f"message {p[0]} cannot be streamed", DENIED)
    return Outcome(ACCEPTED)


def _get_message_interval(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    msg_id = int(p[0])
    if not v.streams.supports(msg_id):
        return _deny(out, "message interval", f"message {msg_id} is not streamed", DENIED)
    return Outcome(ACCEPTED, lambda: out.send(out.mav.message_interval_encode(msg_id, v.streams.interval_us(msg_id))))


def _autopilot_capabilities(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    return Outcome(ACCEPTED, lambda: out.send(telemetry.autopilot_version(v, out.mav)))


def _get_home_position(v: VehicleState, out: Outbox, p: Params) -> Outcome:
    return Outcome(ACCEPTED, lambda: out.stream(M.MAVLINK_MSG_ID_HOME_POSITION))


# Messages REQUEST_MESSAGE can produce beyond the telemetry streams.
_REQUESTABLE: dict[int, telemetry.Builder] = {
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: telemetry.autopilot_version,
    M.MAVLINK_MSG_ID_HEARTBEAT: telemetry.heartbeat,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: telemetry.gps_global_origin,
}

_COMMANDS: dict[int, Handler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
    M.MAV_CMD_DO_SET_MODE: _set_mode,
    M.MAV_CMD_MISSION_START: _mission_start,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    M.MAV_CMD_DO_REPOSITION: _reposition,
    M.MAV_CMD_DO_SET_HOME: _set_home,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: _get_home_position,
}
