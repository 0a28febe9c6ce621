"""What the vehicle does in each autonomous mode, ticked on simulation time.

PX4's behaviour, simplified: takeoff climbs to MIS_TAKEOFF_ALT over the ground position and
then holds (AUTO_LOITER); hold keeps the position where it began; RTL climbs to
RTL_RETURN_ALT (kept under the geofence ceiling), flies home at MPC_XY_CRUISE and lands;
land descends where it is; PX4 disarms COM_DISARM_LAND after touchdown. Transit legs are
flown as velocity commands (speed-limited, slowing in proportion to the distance left) and
end in a position hold at the target, so the vehicle never overshoots by much.

The navigator owns `VehicleState.nav` and the mission progress. It never changes the mode
itself: when a behaviour ends in another mode (takeoff done -> hold, an RTL mission item),
`tick` returns a `ModeRequest` and the commander carries it out, as PX4's navigator asks the
commander with a vehicle command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.units import s_to_ns
from fieldbci.shim import mission_protocol as mp
from fieldbci.shim import offboard
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import ItemPhase, NavPhase, VehicleState

M = mavlink2
CAPTURE_RADIUS_M = 1.5  # inside this the leg switches from velocity to position control
ALT_ACCEPT_M = 0.8  # PX4's NAV_MC_ALT_RAD
TAKEOFF_ACCEPT_M = 0.3  # AUTO_TAKEOFF is done this close to its altitude
KP_APPROACH_PER_S = 1.0
RTL_LAND_DIRECT_M = 5.0  # closer than this to home, RTL lands straight away
LAND_ACCEPT_M = 0.15  # over the landing point to this before descending ...
LAND_SETTLE_MAX_S = 5.0  # ... or after this long holding over it (gusts may never allow 0.15 m)
FACE_TARGET_BEYOND_M = 3.0  # farther than this, a leg without a commanded yaw faces its target


@dataclass(frozen=True)
class ModeRequest:
    """A mode the navigator wants the commander to enter; then hold at `hold_ned_m` if given."""

    mode: FlightMode
    reason: str
    hold_ned_m: NDArray[np.float64] | None = None


def enter(v: VehicleState, out: Outbox, mode: FlightMode) -> None:
    """Start the behaviour of `mode` (also called when the vehicle arms in a mode)."""
    v.nav.clear_mode()
    if not v.armed:
        return
    if mode is FlightMode.AUTO_LOITER:
        if not v.on_ground or v.has_taken_off:
            hold_here(v, out)
    elif mode is FlightMode.AUTO_TAKEOFF:
        _start_takeoff(v, out)
    elif mode is FlightMode.AUTO_LAND:
        _land(v, out)
    elif mode is FlightMode.AUTO_RTL:
        _start_rtl(v, out)
    elif mode is FlightMode.OFFBOARD:
        offboard.apply(v.setpoint, out.fc)
    elif mode is FlightMode.AUTO_MISSION:
        if v.mission.complete:
            v.mission.set_current(0)
            v.mission.complete = False
        v.mission.started = True
        v.nav.phase = NavPhase.START


def _start_takeoff(v: VehicleState, out: Outbox) -> None:
    alt = v.nav.takeoff_alt_m if v.nav.takeoff_alt_m is not None else v.params["MIS_TAKEOFF_ALT"]
    v.nav.takeoff_alt_m = None
    target = v.pos_ned_m.copy()
    target[2] = min(float(v.pos_ned_m[2]), float(v.home_ned_m[2]) - float(alt))
    hold_at(v, out, v.clamp_to_geofence(target))


def hold_at(v: VehicleState, out: Outbox, target: NDArray[np.float64]) -> None:
    v.nav.target = target
    out.fc.set_position(target, None)


def hold_here(v: VehicleState, out: Outbox) -> None:
    hold_at(v, out, v.clamp_to_geofence(v.pos_ned_m, margin_m=1.0))


def _land(v: VehicleState, out: Outbox) -> None:
    v.nav.phase = NavPhase.LAND
    if not v.on_ground or v.has_taken_off:
        out.fc.land()


def goto_and_hold(v: VehicleState, target: NDArray[np.float64], yaw_rad: float | None) -> None:
    """In AUTO_LOITER: fly to `target` (kept inside the fence), then hold there."""
    v.nav.target = v.clamp_to_geofence(target)
    v.nav.phase = NavPhase.GOTO
    v.nav.yaw_rad = yaw_rad


def set_home(v: VehicleState, out: Outbox, pos_ned_m: NDArray[np.float64]) -> None:
    v.set_home(pos_ned_m)
    out.event("home", f"home set to NED {v.home_ned_m.round(2).tolist()}")
    out.stream(M.MAVLINK_MSG_ID_HOME_POSITION)


def set_mission_current(v: VehicleState, out: Outbox, seq: int) -> None:
    v.mission.set_current(seq)
    v.mission.complete = False
    v.nav.item_phase = None
    out.stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def speed_mps(v: VehicleState) -> float:
    return float(v.nav.speed_mps if v.nav.speed_mps is not None else v.params["MPC_XY_CRUISE"])


def set_speed(v: VehicleState, speed: float) -> None:
    """DO_CHANGE_SPEED's rule: -1 is the default cruise speed, else at most MPC_XY_VEL_MAX."""
    v.nav.speed_mps = v.params["MPC_XY_CRUISE"] if speed == -1 else min(speed, v.params["MPC_XY_VEL_MAX"])


def fly_toward(v: VehicleState, out: Outbox, target: NDArray[np.float64], speed: float,
               yaw_rad: float | None = None) -> bool:
    """One tick of a transit leg at `speed` m/s; True once inside the capture radius (then holding there)."""
    err = target - v.pos_ned_m
    dist_xy = math.hypot(float(err[0]), float(err[1]))
    if dist_xy < CAPTURE_RADIUS_M and abs(float(err[2])) < CAPTURE_RADIUS_M:
        out.fc.set_position(target, yaw_rad)
        return True
    vel = np.zeros(3)
    if dist_xy > 1e-6:
        s = min(speed, KP_APPROACH_PER_S * dist_xy)
        vel[0], vel[1] = err[0] / dist_xy * s, err[1] / dist_xy * s
    vel[2] = KP_APPROACH_PER_S * float(err[2])
    vel = offboard.limit_velocity(v, vel)
    if yaw_rad is None and dist_xy > FACE_TARGET_BEYOND_M:
        yaw_rad = math.atan2(float(err[1]), float(err[0]))  # PX4 yaws to face the next waypoint
    out.fc.set_velocity(vel, yaw_rad)
    return False


def _reached(v: VehicleState, target: NDArray[np.float64], radius_m: float) -> bool:
    err = target - v.pos_ned_m
    return math.hypot(float(err[0]), float(err[1])) <= radius_m and abs(float(err[2])) <= ALT_ACCEPT_M


def _over_landing_point(v: VehicleState, out: Outbox, target: NDArray[np.float64]) -> bool:
    """Fly to `target`; True once close enough over it (or settled long enough) to descend."""
    if not fly_toward(v, out, target, speed_mps(v)):
        v.nav.captured_ns = None
        return False
    if v.nav.captured_ns is None:
        v.nav.captured_ns = v.t_ns
    return _reached(v, target, LAND_ACCEPT_M) or v.t_ns - v.nav.captured_ns >= s_to_ns(LAND_SETTLE_MAX_S)


def _start_rtl(v: VehicleState, out: Outbox) -> None:
    home = v.home_ned_m
    d = math.hypot(float(v.pos_ned_m[0] - home[0]), float(v.pos_ned_m[1] - home[1]))
    if v.on_ground and not v.has_taken_off:
        v.nav.phase = NavPhase.DONE
        return
    if d < RTL_LAND_DIRECT_M:
        _land(v, out)
        return
    gf_alt = v.params["GF_MAX_VER_DIST"]
    alt = max(v.params["RTL_RETURN_ALT"], v.alt_above_home_m())
    if gf_alt > 0:
        alt = min(alt, gf_alt - 2.0)
    v.nav.rtl_down_m = float(home[2]) - alt
    v.nav.phase = NavPhase.CLIMB


def _tick_rtl(v: VehicleState, out: Outbox) -> None:
    nav = v.nav
    if nav.phase is NavPhase.CLIMB:
        if nav.climb_target is None:
            nav.climb_target = v.pos_ned_m.copy()
            nav.climb_target[2] = nav.rtl_down_m
        out.fc.set_position(nav.climb_target, None)
        if abs(float(v.pos_ned_m[2] - nav.climb_target[2])) < ALT_ACCEPT_M:
            nav.climb_target = None
            nav.phase = NavPhase.RETURN
    elif nav.phase is NavPhase.RETURN:
        target = v.home_ned_m.copy()
        target[2] = nav.rtl_down_m
        if _over_landing_point(v, out, target):
            nav.captured_ns = None
            _land(v, out)


def tick(v: VehicleState, out: Outbox) -> ModeRequest | None:
    """One navigation step of vehicle `v` in its current mode (sim time); a mode change it asks for."""
    if not v.armed:
        return None
    mode = v.mode
    if mode is FlightMode.AUTO_TAKEOFF:
        target = v.nav.target
        if target is not None and abs(float(v.pos_ned_m[2] - target[2])) < TAKEOFF_ACCEPT_M:
            out.event("mission", "takeoff complete")
            return ModeRequest(FlightMode.AUTO_LOITER, "takeoff complete", hold_ned_m=target)
    elif mode is FlightMode.AUTO_LOITER:
        if v.nav.phase is NavPhase.GOTO and v.nav.target is not None \
                and fly_toward(v, out, v.nav.target, speed_mps(v), v.nav.yaw_rad):
            v.nav.phase = NavPhase.HOLD
    elif mode is FlightMode.AUTO_RTL:
        _tick_rtl(v, out)
    elif mode is FlightMode.AUTO_MISSION:
        return _tick_mission(v, out)
    return None


# --- missions -----------------------------------------------------------------------------
def _item_target(v: VehicleState, item: mp.MissionItem) -> NDArray[np.float64]:
    alt_rel = item.alt_rel_m(float(v.home_geodetic[2])) if math.isfinite(item.z_m) else v.alt_above_home_m()
    if item.has_position:
        target = v.global_to_ned(item.lat_deg, item.lon_deg, 0.0)
    else:
        target = v.pos_ned_m.copy()
    target[2] = float(v.home_ned_m[2]) - alt_rel
    return v.clamp_to_geofence(target)


def _item_reached(v: VehicleState, out: Outbox, seq: int) -> None:
    out.send(out.mav.mission_item_reached_encode(seq))
    out.event("mission", f"item {seq} reached")


def _advance(v: VehicleState, out: Outbox, *, hold_if_complete: bool) -> None:
    """On to the next item, or the mission is complete (then hold, unless the item already does)."""
    v.nav.item_phase = None
    if v.mission.on_last_item:
        v.mission.complete = True
        out.event("mission", "mission complete")
        if hold_if_complete and not v.on_ground:  # after a LAND item it stays down and PX4 disarms it
            hold_here(v, out)
        v.nav.phase = NavPhase.COMPLETE
    else:
        v.mission.set_current(v.mission.current + 1)
    out.stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def _takeoff_first(v: VehicleState) -> None:
    """PX4 climbs to MIS_TAKEOFF_ALT (or the first item's altitude) first when a mission starts on the ground."""
    first = v.mission.items[v.mission.current]
    alt = v.params["MIS_TAKEOFF_ALT"]
    if first.command in mp.POSITION_COMMANDS and math.isfinite(first.z_m):
        alt = max(alt, first.alt_rel_m(float(v.home_geodetic[2])))
    t = v.pos_ned_m.copy()
    t[2] = float(v.home_ned_m[2]) - alt
    v.nav.takeoff_target = v.clamp_to_geofence(t)


def _climbing_first(v: VehicleState, out: Outbox) -> bool:
    """True while a mission started on the ground is still climbing before its first item."""
    if v.nav.phase is NavPhase.START:
        v.nav.phase = NavPhase.RUN
        if v.on_ground and not v.has_taken_off:
            _takeoff_first(v)
    takeoff = v.nav.takeoff_target
    if takeoff is None:
        return False
    out.fc.set_position(takeoff, None)
    if abs(float(v.pos_ned_m[2] - takeoff[2])) < ALT_ACCEPT_M:
        v.nav.takeoff_target = None
    return True


def _tick_mission(v: VehicleState, out: Outbox) -> ModeRequest | None:
    if v.mission.complete or not v.mission.items:
        return None
    if _climbing_first(v, out):
        return None
    item = v.mission.items[v.mission.current]
    cmd = item.command
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        if (math.isfinite(item.param2) and item.param2 > 0) or item.param2 == -1:
            set_speed(v, item.param2)
        _advance(v, out, hold_if_complete=True)
    elif cmd == M.MAV_CMD_NAV_DELAY:
        _tick_delay(v, out, item)
    elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        _item_reached(v, out, item.seq)
        _advance(v, out, hold_if_complete=True)
        return ModeRequest(FlightMode.AUTO_RTL, "mission RTL item")
    elif cmd == M.MAV_CMD_NAV_LAND:
        _tick_land_item(v, out, item)
    else:
        _tick_waypoint(v, out, item)
    return None


def _tick_delay(v: VehicleState, out: Outbox, item: mp.MissionItem) -> None:
    """MAVSDK's loiter time: wait param1 seconds where the vehicle is."""
    if v.nav.item_phase is None:
        v.nav.item_phase = ItemPhase.DELAY
        v.nav.hold_until_ns = v.t_ns + s_to_ns(max(item.param1 if math.isfinite(item.param1) else 0.0, 0.0))
        hold_here(v, out)
    elif v.t_ns >= v.nav.hold_until_ns:
        _item_reached(v, out, item.seq)
        _advance(v, out, hold_if_complete=True)


def _tick_land_item(v: VehicleState, out: Outbox, item: mp.MissionItem) -> None:
    nav = v.nav
    if nav.item_phase is None:
        target = _item_target(v, item)
        target[2] = v.pos_ned_m[2]
        nav.item_target = target
        nav.item_phase = ItemPhase.APPROACH if item.has_position else ItemPhase.DESCEND
    if nav.item_phase is ItemPhase.APPROACH:
        if nav.item_target is not None and _over_landing_point(v, out, nav.item_target):
            nav.captured_ns = None
            nav.item_phase = ItemPhase.DESCEND
    elif nav.item_phase is ItemPhase.DESCEND:
        out.fc.land()
        nav.item_phase = ItemPhase.LANDING
    elif nav.item_phase is ItemPhase.LANDING and v.landed_since_ns is not None:
        _item_reached(v, out, item.seq)
        _advance(v, out, hold_if_complete=True)


def _acceptance_radius_m(v: VehicleState, item: mp.MissionItem) -> float:
    if item.command == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 > 0:
        return item.param2
    return v.params["NAV_ACC_RAD"]


def _tick_waypoint(v: VehicleState, out: Outbox, item: mp.MissionItem) -> None:
    """Waypoint, takeoff and loiter-time items: go there, hold for param1 seconds, move on."""
    nav = v.nav
    if nav.item_phase is None or nav.item_target is None:
        nav.item_target = _item_target(v, item)
        nav.item_phase = ItemPhase.GOTO
    target = nav.item_target
    cmd = item.command
    if nav.item_phase is ItemPhase.GOTO:
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            out.fc.set_position(target, None)
            arrived = abs(float(v.pos_ned_m[2] - target[2])) < ALT_ACCEPT_M
        else:
            fly_toward(v, out, target, speed_mps(v), yaw)
            arrived = _reached(v, target, _acceptance_radius_m(v, item))
        if arrived:
            hold_s = item.param1 if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) \
                and math.isfinite(item.param1) else 0.0
            nav.hold_until_ns = v.t_ns + s_to_ns(max(hold_s, 0.0))
            nav.item_phase = ItemPhase.HOLD
            out.fc.set_position(target, yaw)
            _item_reached(v, out, item.seq)
    if nav.item_phase is ItemPhase.HOLD and v.t_ns >= nav.hold_until_ns:
        _advance(v, out, hold_if_complete=False)
