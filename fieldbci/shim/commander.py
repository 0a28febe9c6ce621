"""The commander: arming, disarming and mode changes, with PX4's checks (PX4's `commander` module).

Every mode change of the shim goes through `set_mode` and every arm state change through
`arm` / `disarm`; each returns None on success or the reason it refused (nothing changes
then). A navigator's `ModeRequest` is carried out by `apply_request`.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import navigator
from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.modes import MANUAL_MODES, FlightMode, mode_from_custom, mode_from_main_sub
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

M = mavlink2
FORCE_MAGIC = 21196  # param2 of ARM_DISARM that skips checks, as in PX4


def mode_refusal(v: VehicleState, mode: FlightMode) -> str | None:
    """Why `mode` cannot be entered now, or None."""
    if mode in MANUAL_MODES:
        return f"{mode.name} needs RC input, which this vehicle has not"
    if mode is FlightMode.AUTO_READY:
        return "AUTO_READY cannot be commanded"
    if mode is FlightMode.OFFBOARD and not v.offboard_signal_ok():
        return "no offboard setpoint stream"
    if mode is FlightMode.AUTO_MISSION and not v.mission.items:
        return "no mission uploaded"
    if mode is FlightMode.AUTO_TAKEOFF and not v.armed:
        return "takeoff needs an armed vehicle"
    return None


def set_mode(v: VehicleState, out: Outbox, mode: FlightMode, reason: str) -> str | None:
    """Switch to `mode`; None on success, else why not (nothing changes then)."""
    why = mode_refusal(v, mode)
    if why is not None:
        return why
    old = v.mode
    v.mode = mode
    navigator.enter(v, out, mode)
    if old is not mode or mode is FlightMode.AUTO_MISSION:
        out.event("mode", f"{old.name} -> {mode.name} ({reason})")
        out.heartbeat()
        out.stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)
    return None


def apply_request(v: VehicleState, out: Outbox, request: navigator.ModeRequest | None) -> None:
    """Carry out a mode change the navigator asked for."""
    if request is None:
        return
    set_mode(v, out, request.mode, request.reason)
    if request.hold_ned_m is not None:
        navigator.hold_at(v, out, request.hold_ned_m)


def arm(v: VehicleState, out: Outbox, force: bool, reason: str) -> str | None:
    if v.armed:
        return None
    if not force:
        why = v.prearm_failure()
        if why is not None:
            return why
    v.armed = True
    v.armed_wall_s = v.now_wall_s
    v.armed_t_ns = v.t_ns
    v.has_taken_off = False
    out.fc.arm()
    v.set_home(v.pos_ned_m.copy())  # PX4 sets home where the vehicle arms
    out.event("arm", f"armed ({reason})")
    navigator.enter(v, out, v.mode)
    out.heartbeat()
    out.stream(M.MAVLINK_MSG_ID_HOME_POSITION)
    return None


def disarm(v: VehicleState, out: Outbox, force: bool, reason: str) -> str | None:
    if not v.armed:
        return None
    if not force and not v.on_ground:
        return f"in the air (force it with param2 = {FORCE_MAGIC})"
    v.armed = False
    out.fc.disarm()
    out.event("disarm", f"disarmed ({reason})")
    if v.mode is not FlightMode.AUTO_LOITER and v.mode is not FlightMode.AUTO_MISSION:
        # PX4 falls back to hold once landed and disarmed (RTL, land, takeoff end there).
        old, v.mode = v.mode, FlightMode.AUTO_LOITER
        out.event("mode", f"{old.name} -> AUTO_LOITER (disarmed)")
    out.heartbeat()
    return None


def mode_from_do_set_mode(base: float, main: float, sub: float) -> FlightMode | None:
    """The mode DO_SET_MODE's params 1-3 ask for, or None."""
    if not math.isfinite(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    return mode_from_main_sub(main, sub)


def handle_set_mode(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """SET_MODE (the old message; MAVSDK uses DO_SET_MODE)."""
    if msg.target_system != v.sysid:
        return
    mode = mode_from_custom(msg.custom_mode)
    if mode is None or not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        out.event_limited("rejected", f"SET_MODE to unknown mode {msg.custom_mode:#x}")
        return
    why = set_mode(v, out, mode, "SET_MODE")
    if why is not None:
        out.statustext(M.MAV_SEVERITY_WARNING, f"mode change denied: {why}")
