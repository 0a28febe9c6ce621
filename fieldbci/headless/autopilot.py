"""PX4's reactions to a cut MAVLink link and to a battery drop, in the headless runner: the shim's
rules (`fieldbci.shim.failsafe`, `fieldbci.shim.navigator`) on the in-process world.

The headless runner has no MAVLink link, so `gcs_link_loss` is modelled by what the cut does
to the vehicle: its controller stops getting telemetry (the ground station reports it lost,
`vehicle_lost`, as the SITL fleet does) and the vehicle stops getting setpoints. PX4 then
keeps the last setpoint for COM_OF_LOSS_T and holds (COM_OBL_RC_ACT: AUTO_LOITER), and once
the link has been silent for COM_DL_LOSS_T (sim time, as the shim times a scripted cut) it
flies NAV_DLL_ACT (RTL). When the link returns PX4 says so and keeps flying its failsafe.

The battery is the shim's `BatteryModel`, drawn by each vehicle's JSBSim propulsion power:
at BAT_LOW_THR it returns (RTL), at BAT_CRIT_THR it lands where it is (COM_LOW_BAT_ACT 1),
judged while flying. RTL is the shim navigator's: climb (or stay) to RTL_RETURN_ALT above
home, under the geofence ceiling; fly home at MPC_XY_CRUISE, slowing within 1 m/s per metre;
over home land. Home is the vehicle's ground position, where it armed.

The records are the ones the shim writes (`vehicle:failsafe`, `vehicle:mode`), so the event
sequence matches SITL's (`scoring.faults.fault_event_sequence`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.units import ns_to_s, s_to_ns
from fieldbci.shim.battery import BatteryModel

# The shim's parameter defaults (fieldbci/shim/params.py), the ones SITL flies with.
COM_OF_LOSS_T_S = 1.0
COM_DL_LOSS_T_S = 10.0
BAT_LOW_THR = 0.15
BAT_CRIT_THR = 0.07
RTL_RETURN_ALT_M = 30.0
MPC_XY_CRUISE_MPS = 5.0
MPC_XY_VEL_MAX_MPS = 12.0
MPC_Z_VEL_MAX_UP_MPS = 3.0
MPC_Z_VEL_MAX_DN_MPS = 1.5
# The shim navigator's constants (fieldbci/shim/navigator.py).
ALT_ACCEPT_M = 0.8
CAPTURE_RADIUS_M = 1.5
KP_APPROACH_PER_S = 1.0
RTL_LAND_DIRECT_M = 5.0
LAND_ACCEPT_M = 0.15
LAND_SETTLE_MAX_S = 5.0
TAKEN_OFF_M = 1.0  # above its ground: the vehicle has taken off (the shim's `has_taken_off`)


class ApMode(Enum):
    """The PX4 mode a headless vehicle is in, as far as its failsafes go."""

    OFFBOARD = "OFFBOARD"
    AUTO_LOITER = "AUTO_LOITER"
    AUTO_RTL = "AUTO_RTL"
    AUTO_LAND = "AUTO_LAND"


# MAVSDK's flight-mode names, as the SITL follower controller says why a vehicle left offboard.
MAVSDK_NAME = {ApMode.AUTO_LOITER: "HOLD", ApMode.AUTO_RTL: "RETURN_TO_LAUNCH", ApMode.AUTO_LAND: "LAND"}


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"


@dataclass
class _Vehicle:
    mode: ApMode = ApMode.OFFBOARD
    battery: BatteryModel = field(default_factory=BatteryModel)
    taken_off: bool = False
    link_cut_ns: int | None = None
    offboard_lost: bool = False
    dll: bool = False
    bat_low: bool = False
    bat_crit: bool = False
    rtl: RtlPhase | None = None
    rtl_down_m: float = 0.0
    hold_ned_m: NDArray[np.float64] | None = None
    captured_ns: int | None = None


class Actuator(Protocol):
    """What the autopilot commands of the runner's flight controller."""

    def set_position(self, k: int, pos_ned_m: NDArray[np.float64], yaw_rad: float | None = None) -> None: ...
    def set_velocity(self, k: int, vel_ned_mps: NDArray[np.float64], yaw_rad: float | None = None) -> None: ...
    def land(self, k: int) -> None: ...


# (vehicle, kind, message, severity) -> the trial's /events writer
EventFn = Callable[[int, str, str, str], None]


class HeadlessAutopilot:
    """The failsafe side of every vehicle of a headless trial.

    `ctl` is the runner's flight controller (`set_position`, `set_velocity`, `land`); `ground_down_m`
    (n,) each vehicle's NED down on the ground; `home_ned_m` (n, 3) where each armed;
    `max_alt_m` the geofence ceiling above home (0: none)."""

    def __init__(self, ctl: Actuator, home_ned_m: NDArray[np.float64], max_alt_m: float, event: EventFn) -> None:
        self.ctl = ctl
        self.home_ned_m = np.asarray(home_ned_m, dtype=np.float64)
        self.max_alt_m = float(max_alt_m)
        self.event = event
        self.v = [_Vehicle() for _ in range(len(self.home_ned_m))]

    # --- faults --------------------------------------------------------------------------
    def cut_link(self, k: int, t_ns: int) -> None:
        self.v[k].link_cut_ns = int(t_ns)

    def restore_link(self, k: int) -> None:
        v = self.v[k]
        v.link_cut_ns = None
        if v.dll:  # the shim's `on_heartbeat`: the first GCS heartbeat ends the link-loss failsafe
            v.dll = False
            self.event(k, "vehicle:failsafe", "ground station link regained", "info")

    def link_cut(self, k: int) -> bool:
        return self.v[k].link_cut_ns is not None

    def drop_battery(self, k: int, remaining: float) -> None:
        b = self.v[k].battery
        b.remaining = min(b.remaining, float(remaining))

    def own_failsafe(self, k: int) -> bool:
        """Vehicle k flies a failsafe of its own (hold, return, land): nobody else commands it."""
        return self.v[k].mode is not ApMode.OFFBOARD

    def holding(self, k: int) -> bool:
        return self.v[k].mode is ApMode.AUTO_LOITER

    def force_mode(self, k: int, mode: ApMode) -> None:
        """A mode set from outside (the position failsafe's land), so later failsafes see it."""
        self.v[k].mode = mode
        self.v[k].rtl = None

    # --- every control period --------------------------------------------------------------
    def step(self, t_ns: int, dt_s: float, pos_ned_m: NDArray[np.float64], on_ground: NDArray[np.bool_],
             power_w: NDArray[np.float64], armed: NDArray[np.bool_]) -> list[tuple[int, ApMode]]:
        """Batteries, failsafes and navigation of one control period; returns (vehicle, mode) of each
        vehicle that left offboard on its own in it (the runner takes it out of the formation)."""
        left: list[tuple[int, ApMode]] = []
        for k, v in enumerate(self.v):
            v.battery.step(dt_s, float(power_w[k]), bool(armed[k]))
            alt = float(self.home_ned_m[k, 2] - pos_ned_m[k, 2])
            if armed[k] and alt > TAKEN_OFF_M:
                v.taken_off = True
            before = v.mode
            flying = bool(armed[k]) and v.taken_off and not bool(on_ground[k])
            if v.link_cut_ns is not None:
                self._link(k, v, ns_to_s(t_ns - v.link_cut_ns), pos_ned_m[k], flying)
            if flying:
                self._battery(k, v, pos_ned_m[k])
            if v.mode is ApMode.AUTO_RTL and v.rtl is not None:
                self._tick_rtl(k, v, t_ns, pos_ned_m[k])
            if before is ApMode.OFFBOARD and v.mode is not ApMode.OFFBOARD:
                left.append((k, v.mode))
        return left

    def _set_mode(self, k: int, v: _Vehicle, mode: ApMode, reason: str, pos: NDArray[np.float64]) -> None:
        if v.mode is mode:
            return
        self.event(k, "vehicle:mode", f"{v.mode.value} -> {mode.value} ({reason})", "info")
        v.mode = mode
        v.rtl = None
        if mode is ApMode.AUTO_LOITER:
            v.hold_ned_m = pos.copy()
            self.ctl.set_position(k, v.hold_ned_m)
        elif mode is ApMode.AUTO_LAND:
            self.ctl.land(k)
        elif mode is ApMode.AUTO_RTL:
            self._start_rtl(k, v, pos)

    def _act(self, k: int, v: _Vehicle, mode: ApMode, kind: str, reason: str, pos: NDArray[np.float64]) -> None:
        """The shim's `failsafe._act`: the record, then the mode change."""
        self.event(k, "vehicle:failsafe", f"{kind}: {reason} -> {mode.value}", "warning")
        self._set_mode(k, v, mode, f"failsafe {kind}", pos)

    def _link(self, k: int, v: _Vehicle, silent_s: float, pos: NDArray[np.float64], flying: bool) -> None:
        # Offboard loss: the last setpoint is older than COM_OF_LOSS_T -> hold (COM_OBL_RC_ACT 0).
        if v.mode is ApMode.OFFBOARD and not v.offboard_lost and silent_s > COM_OF_LOSS_T_S:
            v.offboard_lost = True
            self._act(k, v, ApMode.AUTO_LOITER, "offboard loss",
                      f"no setpoint for {silent_s:.2f} s (COM_OF_LOSS_T {COM_OF_LOSS_T_S:g} s)", pos)
        # Data-link loss: silent for COM_DL_LOSS_T while flying -> NAV_DLL_ACT (RTL).
        if not v.dll and flying and silent_s > COM_DL_LOSS_T_S:
            v.dll = True
            self._act(k, v, ApMode.AUTO_RTL, "GCS link loss", f"no ground-station heartbeat for {silent_s:.1f} s",
                      pos)

    def _battery(self, k: int, v: _Vehicle, pos: NDArray[np.float64]) -> None:
        rem = v.battery.remaining
        if not v.bat_crit and rem <= BAT_CRIT_THR:
            v.bat_crit = v.bat_low = True
            self._act(k, v, ApMode.AUTO_LAND, "battery critical", f"{rem:.1%} left", pos)
        elif not v.bat_low and rem <= BAT_LOW_THR:
            v.bat_low = True
            self._act(k, v, ApMode.AUTO_RTL, "battery low", f"{rem:.1%} left", pos)

    # --- RTL (the shim navigator's) ------------------------------------------------------------
    def _start_rtl(self, k: int, v: _Vehicle, pos: NDArray[np.float64]) -> None:
        home = self.home_ned_m[k]
        if math.hypot(float(pos[0] - home[0]), float(pos[1] - home[1])) < RTL_LAND_DIRECT_M:
            v.mode = ApMode.AUTO_RTL
            self.ctl.land(k)
            return
        alt = max(RTL_RETURN_ALT_M, float(home[2] - pos[2]))
        if self.max_alt_m > 0:
            alt = min(alt, self.max_alt_m - 2.0)
        v.rtl_down_m = float(home[2]) - alt
        v.rtl = RtlPhase.CLIMB
        v.hold_ned_m = np.array([pos[0], pos[1], v.rtl_down_m])
        v.captured_ns = None

    def _tick_rtl(self, k: int, v: _Vehicle, t_ns: int, pos: NDArray[np.float64]) -> None:
        ctl = self.ctl
        if v.rtl is RtlPhase.CLIMB:
            assert v.hold_ned_m is not None
            ctl.set_position(k, v.hold_ned_m)
            if abs(float(pos[2] - v.hold_ned_m[2])) < ALT_ACCEPT_M:
                v.rtl = RtlPhase.RETURN
            return
        target = self.home_ned_m[k].copy()
        target[2] = v.rtl_down_m
        err = target - pos
        dist_xy = math.hypot(float(err[0]), float(err[1]))
        if dist_xy < CAPTURE_RADIUS_M and abs(float(err[2])) < CAPTURE_RADIUS_M:
            ctl.set_position(k, target)
            if v.captured_ns is None:
                v.captured_ns = t_ns
            if (dist_xy <= LAND_ACCEPT_M and abs(float(err[2])) <= ALT_ACCEPT_M) \
                    or t_ns - v.captured_ns >= s_to_ns(LAND_SETTLE_MAX_S):
                v.rtl = None
                ctl.land(k)
            return
        v.captured_ns = None
        vel = np.zeros(3)
        s = min(MPC_XY_CRUISE_MPS, KP_APPROACH_PER_S * dist_xy)
        vel[0], vel[1] = err[0] / dist_xy * s, err[1] / dist_xy * s
        vel[2] = min(max(KP_APPROACH_PER_S * float(err[2]), -MPC_Z_VEL_MAX_UP_MPS), MPC_Z_VEL_MAX_DN_MPS)
        h = math.hypot(float(vel[0]), float(vel[1]))
        if h > MPC_XY_VEL_MAX_MPS:
            vel[:2] *= MPC_XY_VEL_MAX_MPS / h
        yaw = math.atan2(float(err[1]), float(err[0])) if dist_xy > 3.0 else None  # PX4 faces its next waypoint
        ctl.set_velocity(k, vel, yaw)
