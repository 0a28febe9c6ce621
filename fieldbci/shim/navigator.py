"""What the vehicle does in each autonomous mode, ticked on simulation time.

PX4's behaviour, simplified: takeoff climbs to MIS_TAKEOFF_ALT over the ground position and
then holds (AUTO_LOITER); hold keeps the position where it began; RTL climbs to
RTL_RETURN_ALT (kept under the geofence ceiling), flies home at MPC_XY_CRUISE and lands;
land descends where it is; PX4 disarms COM_DISARM_LAND after touchdown. Transit legs are
flown as velocity commands (speed-limited, slowing in proportion to the distance left) and
end in a position hold at the target, so the vehicle never overshoots by much.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import mission_protocol as mp
from fieldbci.shim import offboard
from fieldbci.shim.modes import FlightMode

if TYPE_CHECKING:
    from fieldbci.shim.vehicle import Vehicle

M = mavlink2
CAPTURE_RADIUS_M = 1.5  # inside this the leg switches from velocity to position control
ALT_ACCEPT_M = 0.8  # PX4's NAV_MC_ALT_RAD
KP_APPROACH_PER_S = 1.0
RTL_LAND_DIRECT_M = 5.0
LAND_ACCEPT_M = 0.15  # over the landing point to this before descending ...
LAND_SETTLE_MAX_S = 5.0  # ... or after this long holding over it (gusts may never allow 0.15 m)  # closer than this to home, RTL lands straight away


def enter(v: Vehicle, mode: FlightMode) -> None:
    """Start the behaviour of `mode` (also called when the vehicle arms in a mode)."""
    v.nav.pop("target", None)
    v.nav.pop("phase", None)
    if not v.armed:
        return
    if mode is FlightMode.AUTO_LOITER:
        if not v.on_ground or v.has_taken_off:
            _hold_here(v)
    elif mode is FlightMode.AUTO_TAKEOFF:
        alt = float(v.nav.pop("takeoff_alt_m", v.params["MIS_TAKEOFF_ALT"]))
        target = v.pos_ned_m.copy()
        target[2] = min(float(v.pos_ned_m[2]), float(v.home_ned_m[2]) - alt)
        v.nav["target"] = v.clamp_to_geofence(target)
        v.ctrl.set_position(v.k, v.nav["target"], None)
    elif mode is FlightMode.AUTO_LAND:
        _land(v)
    elif mode is FlightMode.AUTO_RTL:
        _start_rtl(v)
    elif mode is FlightMode.OFFBOARD:
        offboard.apply(v)
    elif mode is FlightMode.AUTO_MISSION:
        if v.mission_complete:
            v.mission_current = 0
            v.mission_complete = False
        v.mission_started = True
        v.nav["phase"] = "start"


def _hold_here(v: Vehicle) -> None:
    target = v.clamp_to_geofence(v.pos_ned_m, margin_m=1.0)
    v.nav["target"] = target
    v.ctrl.set_position(v.k, target, None)


def _land(v: Vehicle) -> None:
    v.nav["phase"] = "land"
    if not v.on_ground or v.has_taken_off:
        v.ctrl.land(v.k)


def goto_and_hold(v: Vehicle, target: NDArray[np.float64], yaw_rad: float | None) -> None:
    v.nav["target"] = v.clamp_to_geofence(target)
    v.nav["phase"] = "goto"
    v.nav["yaw"] = yaw_rad


def set_home(v: Vehicle, pos_ned_m: NDArray[np.float64]) -> None:
    from fieldbci.core.frames import ned_to_geodetic

    v.home_ned_m = np.array(pos_ned_m, dtype=np.float64)
    v.home_geodetic = ned_to_geodetic(v.mission.home, v.home_ned_m)
    v.event("home", f"home set to NED {v.home_ned_m.round(2).tolist()}")
    v.send_stream(M.MAVLINK_MSG_ID_HOME_POSITION)


def set_mission_current(v: Vehicle, seq: int) -> None:
    v.mission_current = seq
    v.mission_complete = False
    v.nav.pop("item_phase", None)
    v.send_stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def _speed(v: Vehicle) -> float:
    return float(v.nav.get("speed_mps", v.params["MPC_XY_CRUISE"]))


def fly_toward(v: Vehicle, target: NDArray[np.float64], speed_mps: float, yaw_rad: float | None = None) -> bool:
    """One tick of a transit leg; True once inside the capture radius (then holding there)."""
    err = target - v.pos_ned_m
    dist_xy = math.hypot(float(err[0]), float(err[1]))
    if dist_xy < CAPTURE_RADIUS_M and abs(float(err[2])) < CAPTURE_RADIUS_M:
        v.ctrl.set_position(v.k, target, yaw_rad)
        return True
    vel = np.zeros(3)
    if dist_xy > 1e-6:
        s = min(speed_mps, KP_APPROACH_PER_S * dist_xy)
        vel[0], vel[1] = err[0] / dist_xy * s, err[1] / dist_xy * s
    vel[2] = KP_APPROACH_PER_S * float(err[2])
    vel = offboard.limit_velocity(v, vel)
    if yaw_rad is None and dist_xy > 3.0:
        yaw_rad = math.atan2(float(err[1]), float(err[0]))  # PX4 yaws to face the next waypoint
    v.ctrl.set_velocity(v.k, vel, yaw_rad)
    return False


def _reached(v: Vehicle, target: NDArray[np.float64], radius_m: float) -> bool:
    err = target - v.pos_ned_m
    return math.hypot(float(err[0]), float(err[1])) <= radius_m and abs(float(err[2])) <= ALT_ACCEPT_M


def _over_landing_point(v: Vehicle, target: NDArray[np.float64]) -> bool:
    """Fly to `target`; True once close enough over it (or settled long enough) to descend."""
    if not fly_toward(v, target, _speed(v)):
        v.nav.pop("captured_ns", None)
        return False
    since = v.nav.setdefault("captured_ns", v.t_ns)
    return _reached(v, target, LAND_ACCEPT_M) or v.t_ns - since >= LAND_SETTLE_MAX_S * 1e9


def _start_rtl(v: Vehicle) -> None:
    home = v.home_ned_m
    d = math.hypot(float(v.pos_ned_m[0] - home[0]), float(v.pos_ned_m[1] - home[1]))
    if v.on_ground and not v.has_taken_off:
        v.nav["phase"] = "done"
        return
    if d < RTL_LAND_DIRECT_M:
        _land(v)
        return
    gf_alt = v.params["GF_MAX_VER_DIST"]
    alt = max(v.params["RTL_RETURN_ALT"], v.alt_above_home_m())
    if gf_alt > 0:
        alt = min(alt, gf_alt - 2.0)
    v.nav["rtl_down_m"] = float(home[2]) - alt
    v.nav["phase"] = "climb"


def _tick_rtl(v: Vehicle) -> None:
    phase = v.nav.get("phase")
    if phase == "climb":
        target = v.pos_ned_m.copy()
        target[2] = v.nav["rtl_down_m"]
        if not v.nav.get("climb_set"):
            v.nav["climb_target"] = target
            v.nav["climb_set"] = True
        tgt = v.nav["climb_target"]
        v.ctrl.set_position(v.k, tgt, None)
        if abs(float(v.pos_ned_m[2] - tgt[2])) < ALT_ACCEPT_M:
            v.nav.pop("climb_set", None)
            v.nav["phase"] = "return"
    elif phase == "return":
        target = v.home_ned_m.copy()
        target[2] = v.nav["rtl_down_m"]
        if _over_landing_point(v, target):
            v.nav.pop("captured_ns", None)
            _land(v)


def tick(v: Vehicle) -> None:
    """One navigation step of vehicle `v` in its current mode (sim time)."""
    if not v.armed:
        return
    mode = v.mode
    if mode is FlightMode.AUTO_TAKEOFF:
        target = v.nav.get("target")
        if target is not None and abs(float(v.pos_ned_m[2] - target[2])) < 0.3:
            v.event("mission", "takeoff complete")
            v.set_mode(FlightMode.AUTO_LOITER, "takeoff complete")
            v.nav["target"] = target
            v.ctrl.set_position(v.k, target, None)
    elif mode is FlightMode.AUTO_LOITER:
        if v.nav.get("phase") == "goto" and fly_toward(v, v.nav["target"], _speed(v), v.nav.get("yaw")):
            v.nav["phase"] = "hold"
    elif mode is FlightMode.AUTO_RTL:
        _tick_rtl(v)
    elif mode is FlightMode.AUTO_MISSION:
        _tick_mission(v)


# --- missions -----------------------------------------------------------------------------
def _item_target(v: Vehicle, item: mp.MissionItem) -> NDArray[np.float64]:
    alt_rel = item.alt_rel_m(float(v.home_geodetic[2])) if math.isfinite(item.z_m) else v.alt_above_home_m()
    if item.has_position:
        target = v.global_to_ned(item.lat_deg, item.lon_deg, 0.0)
    else:
        target = v.pos_ned_m.copy()
    target[2] = float(v.home_ned_m[2]) - alt_rel
    return v.clamp_to_geofence(target)


def _advance(v: Vehicle, reached_seq: int | None) -> None:
    if reached_seq is not None:
        v.send(v.mav.mission_item_reached_encode(reached_seq))
        v.event("mission", f"item {reached_seq} reached")
    v.nav.pop("item_phase", None)
    if v.mission_current + 1 >= len(v.mission_items):
        v.mission_complete = True
        v.event("mission", "mission complete")
        if not v.on_ground:  # after a LAND item it stays down and PX4 disarms it
            _hold_here(v)
        v.nav["phase"] = "complete"
    else:
        v.mission_current += 1
    v.send_stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def _tick_mission(v: Vehicle) -> None:
    if v.mission_complete or not v.mission_items:
        return
    if v.nav.get("phase") == "start":
        v.nav["phase"] = "run"
        if v.on_ground and not v.has_taken_off:
            # PX4 climbs to MIS_TAKEOFF_ALT first when a mission starts on the ground.
            first = v.mission_items[v.mission_current]
            alt = v.params["MIS_TAKEOFF_ALT"]
            if first.command in mp.POSITION_COMMANDS and math.isfinite(first.z_m):
                alt = max(alt, first.alt_rel_m(float(v.home_geodetic[2])))
            t = v.pos_ned_m.copy()
            t[2] = float(v.home_ned_m[2]) - alt
            v.nav["takeoff_target"] = v.clamp_to_geofence(t)
    takeoff = v.nav.get("takeoff_target")
    if takeoff is not None:
        v.ctrl.set_position(v.k, takeoff, None)
        if abs(float(v.pos_ned_m[2] - takeoff[2])) < ALT_ACCEPT_M:
            v.nav.pop("takeoff_target")
        return
    item = v.mission_items[v.mission_current]
    phase = v.nav.get("item_phase")
    cmd = item.command
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        if math.isfinite(item.param2) and item.param2 > 0:
            v.nav["speed_mps"] = min(item.param2, v.params["MPC_XY_VEL_MAX"])
        elif item.param2 == -1:
            v.nav["speed_mps"] = v.params["MPC_XY_CRUISE"]
        _advance(v, None)
        return
    if cmd == M.MAV_CMD_NAV_DELAY:
        # MAVSDK's loiter time: wait param1 seconds where the vehicle is.
        if phase is None:
            v.nav["item_phase"] = "delay"
            v.nav["hold_until_ns"] = v.t_ns + int(max(item.param1 if math.isfinite(item.param1) else 0.0, 0.0) * 1e9)
            _hold_here(v)
        elif v.t_ns >= v.nav["hold_until_ns"]:
            _advance(v, item.seq)
        return
    if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        _advance(v, item.seq)
        v.set_mode(FlightMode.AUTO_RTL, "mission RTL item")
        return
    if cmd == M.MAV_CMD_NAV_LAND:
        if phase is None:
            target = _item_target(v, item)
            target[2] = v.pos_ned_m[2]
            v.nav["item_target"] = target
            v.nav["item_phase"] = "approach" if item.has_position else "descend"
            phase = v.nav["item_phase"]
        if phase == "approach":
            if _over_landing_point(v, v.nav["item_target"]):
                v.nav.pop("captured_ns", None)
                v.nav["item_phase"] = "descend"
        elif phase == "descend":
            v.ctrl.land(v.k)
            v.nav["item_phase"] = "landing"
        elif phase == "landing" and v.landed_since_ns is not None:
            _advance(v, item.seq)
        return
    # Waypoint, takeoff and loiter-time items: go there, hold for param1 seconds, move on.
    if phase is None:
        v.nav["item_target"] = _item_target(v, item)
        v.nav["item_phase"] = "goto"
        phase = "goto"
    target = v.nav["item_target"]
    if phase == "goto":
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        radius = item.param2 if cmd == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 > 0 \
            else v.params["NAV_ACC_RAD"]
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            v.ctrl.set_position(v.k, target, None)
            arrived = abs(float(v.pos_ned_m[2] - target[2])) < ALT_ACCEPT_M
        else:
            fly_toward(v, target, _speed(v), yaw)
            arrived = _reached(v, target, radius)
        if arrived:
            hold_s = item.param1 if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) \
                and math.isfinite(item.param1) else 0.0
            v.nav["hold_until_ns"] = v.t_ns + int(max(hold_s, 0.0) * 1e9)
            v.nav["item_phase"] = "hold"
            v.ctrl.set_position(v.k, target, yaw)
            v.send(v.mav.mission_item_reached_encode(item.seq))
            v.event("mission", f"item {item.seq} reached")
            phase = "hold"
    if phase == "hold" and v.t_ns >= v.nav["hold_until_ns"]:
        v.nav.pop("item_phase", None)
        if v.mission_current + 1 >= len(v.mission_items):
            v.mission_complete = True
            v.event("mission", "mission complete")
            v.nav["phase"] = "complete"
        else:
            v.mission_current += 1
        v.send_stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)
