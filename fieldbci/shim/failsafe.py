"""PX4's failsafes, each an event with its reason.

- Offboard setpoint loss: in OFFBOARD, no valid setpoint for COM_OF_LOSS_T of wall time (of
  sim time in lockstep, as PX4's clock is then) -> COM_OBL_RC_ACT (hold by default).
- Ground-station heartbeat loss: once a GCS was heard, none for COM_DL_LOSS_T wall seconds
  while flying -> NAV_DLL_ACT (RTL by default). A scripted `gcs_link_loss` fault is timed on
  the vehicle's own clock (sim time) only, so a lockstep trial reacts at the same sim time in
  every run, however slow the machine, as PX4 SITL in lockstep does.
- Geofence: farther than GF_MAX_HOR_DIST from home or higher than GF_MAX_VER_DIST ->
  GF_ACTION (the mission's `geofence.action`: hold or RTL).
- Battery: at BAT_LOW_THR -> RTL, at BAT_CRIT_THR -> land (COM_LOW_BAT_ACT = 1).
- Position estimate invalid (no GPS fix for EKF2_NOAID_TOUT + COM_POS_FS_DELAY, see
  `fieldbci.faults.nav`) in any mode that needs a position -> land (PX4 descends).
Landing: PX4 disarms COM_DISARM_LAND after touchdown, and COM_DISARM_PRFLT after arming if
the vehicle never took off (wall time; sim time in lockstep).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.units import ns_to_s, s_to_ns
from fieldbci.faults.nav import position_invalid
from fieldbci.shim import commander, navigator
from fieldbci.shim import params as P
from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

M = mavlink2


def on_heartbeat(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """A ground station's HEARTBEAT keeps the data link alive (and ends a link-loss failsafe)."""
    if msg.get_srcSystem() == v.sysid or msg.type == M.MAV_TYPE_QUADROTOR:
        return
    if v.failsafe.dll:
        v.failsafe.dll = False
        out.event("failsafe", "ground station link regained")
    v.gcs_heartbeat_wall_s = v.now_wall_s


def _act(v: VehicleState, out: Outbox, action: FlightMode | None, kind: str, reason: str) -> None:
    what = "warning only" if action is None else action.name
    out.event("failsafe", f"{kind}: {reason} -> {what}")
    out.statustext(M.MAV_SEVERITY_CRITICAL, f"Failsafe {kind}: {what}")
    if action is not None and v.mode is not action:
        commander.set_mode(v, out, action, f"failsafe {kind}")


def check_wall(v: VehicleState, out: Outbox) -> None:
    """Failsafes judged on wall time (what a GCS or offboard computer is measured by)."""
    now = v.now_wall_s
    if not v.sim_clock_failsafes:
        _offboard_loss(v, out)
        _preflight_disarm(v, out, now - v.armed_wall_s)
    # A scripted link cut is timed on the sim clock alone (`check_sim`): on a machine slower than
    # the world's speed the wall clock would run ahead of it and fire the failsafe early (9.1 s
    # of sim time after the cut instead of 10 seen in lockstep under load), a different run.
    if v.gcs_heartbeat_wall_s is not None and v.link_cut_t_ns is None:
        _link_loss(v, out, now - v.gcs_heartbeat_wall_s)


def _link_loss(v: VehicleState, out: Outbox, silent_s: float) -> None:
    dll_action = v.params.get_int("NAV_DLL_ACT")
    if not v.failsafe.dll and v.armed and v.has_taken_off and dll_action != 0 and silent_s > v.params["COM_DL_LOSS_T"]:
        v.failsafe.dll = True
        act = {P.DLL_ACTION_HOLD: FlightMode.AUTO_LOITER, P.DLL_ACTION_LAND: FlightMode.AUTO_LAND}.get(
            dll_action, FlightMode.AUTO_RTL)
        _act(v, out, act, "GCS link loss", f"no ground-station heartbeat for {silent_s:.1f} s")


def _offboard_loss(v: VehicleState, out: Outbox) -> None:
    if v.mode is FlightMode.OFFBOARD and not v.offboard_signal_ok():
        age = v.setpoint_age_s()
        act = {P.OBL_ACTION_RTL: FlightMode.AUTO_RTL, P.OBL_ACTION_LAND: FlightMode.AUTO_LAND}.get(
            v.params.get_int("COM_OBL_RC_ACT"), FlightMode.AUTO_LOITER)
        if not v.armed:
            act = FlightMode.AUTO_LOITER
        _act(v, out, act, "offboard loss", f"no setpoint for {age:.2f} s (COM_OF_LOSS_T "
             f"{v.params['COM_OF_LOSS_T']:g} s)")


def _preflight_disarm(v: VehicleState, out: Outbox, armed_for_s: float) -> None:
    prflt = v.params["COM_DISARM_PRFLT"]
    if v.armed and not v.has_taken_off and v.on_ground and prflt >= 0 and armed_for_s > prflt \
            and v.mode not in (FlightMode.AUTO_TAKEOFF, FlightMode.OFFBOARD, FlightMode.AUTO_MISSION):
        commander.disarm(v, out, False, f"no takeoff within COM_DISARM_PRFLT {prflt:g} s")


def check_sim(v: VehicleState, out: Outbox) -> None:
    """Failsafes judged on simulation time (the vehicle's own physics; in lockstep also the
    offboard-loss and preflight-disarm timers, which are wall time otherwise)."""
    if v.sim_clock_failsafes:
        _offboard_loss(v, out)
        _preflight_disarm(v, out, ns_to_s(v.t_ns - v.armed_t_ns))
    if v.link_cut_t_ns is not None:  # a gcs_link_loss fault: timed on the vehicle's clock, as PX4's in SITL
        _link_loss(v, out, ns_to_s(v.t_ns - v.link_cut_t_ns))
    if not v.armed:
        return
    flying = v.has_taken_off and not v.on_ground
    if flying:
        _geofence(v, out)
        _battery(v, out)
        _position(v, out)
    land_s = v.params["COM_DISARM_LAND"]
    if v.has_taken_off and v.landed_since_ns is not None and land_s >= 0 \
            and v.t_ns - v.landed_since_ns >= s_to_ns(land_s):
        commander.disarm(v, out, False, f"landed {land_s:g} s ago")


def _geofence(v: VehicleState, out: Outbox) -> None:
    action = v.params.get_int("GF_ACTION")
    inside = v.inside_geofence(v.pos_ned_m)
    if v.failsafe.geofence:
        if v.inside_geofence(v.pos_ned_m, margin_m=0.5):
            v.failsafe.geofence = False
        return
    if inside or action == 0:
        return
    v.failsafe.geofence = True
    act = {P.GF_ACTION_HOLD: FlightMode.AUTO_LOITER, P.GF_ACTION_RTL: FlightMode.AUTO_RTL,
           P.GF_ACTION_LAND: FlightMode.AUTO_LAND}.get(action)
    d = v.pos_ned_m - v.home_ned_m
    _act(v, out, act, "geofence", f"breached at {float((d[0] ** 2 + d[1] ** 2) ** 0.5):.1f} m from home, "
         f"{-float(d[2]):.1f} m up")
    if act is FlightMode.AUTO_LOITER:
        # Hold just inside the fence rather than where the breach left the vehicle.
        navigator.goto_and_hold(v, v.clamp_to_geofence(v.pos_ned_m, margin_m=2.0), None)


def _position(v: VehicleState, out: Outbox) -> None:
    if v.failsafe.position or not position_invalid(v.est, v.k):
        return
    v.failsafe.position = True
    act = None if v.mode is FlightMode.AUTO_LAND else FlightMode.AUTO_LAND
    _act(v, out, act, "position estimate invalid",
         f"no GPS fix for {float(v.est.lost_s[v.k]):.1f} s (EKF2_NOAID_TOUT + COM_POS_FS_DELAY)")


def _battery(v: VehicleState, out: Outbox) -> None:
    rem = v.battery.remaining
    if v.params.get_int("COM_LOW_BAT_ACT") == 0:
        act_low: FlightMode | None = None
        act_crit: FlightMode | None = None
    else:
        act_low, act_crit = FlightMode.AUTO_RTL, FlightMode.AUTO_LAND
    if not v.failsafe.bat_crit and rem <= v.params["BAT_CRIT_THR"]:
        v.failsafe.bat_crit = v.failsafe.bat_low = True
        _act(v, out, act_crit, "battery critical", f"{rem:.1%} left")
    elif not v.failsafe.bat_low and rem <= v.params["BAT_LOW_THR"]:
        v.failsafe.bat_low = True
        _act(v, out, act_low, "battery low", f"{rem:.1%} left")
