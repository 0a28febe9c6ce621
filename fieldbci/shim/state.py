"""One vehicle's state, typed: truth from the world, protocol state, navigator and failsafe state.

This is the leaf of the shim: it imports no handler. Handlers (`commander`, `navigator`,
`offboard`, `failsafe`, `commands`, `mission_transfer`, `param_protocol`) take a
`VehicleState` and an `Outbox` and change the part they own:

| part | owner |
|---|---|
| `armed`, `mode`, `armed_wall_s` | `commander` |
| `nav: NavState` | `navigator` |
| `mission: MissionState` (`current` only through `MissionState.set_current`) | `navigator`, `mission_transfer` |
| `setpoint`, `setpoint_wall_s` | `offboard` |
| `failsafe: FailsafeFlags`, `gcs_heartbeat_wall_s` | `failsafe` |
| `params`, `battery` settings | `param_protocol` |
| truth, `landed_state`, `has_taken_off`, `landed_since_ns` | `update_from_world` (the server) |

The methods here only read the state or fold the world's truth into it; none sends anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.frames import geodetic_to_ned, ned_to_geodetic
from fieldbci.core.units import ns_to_s
from fieldbci.mission import Mission
from fieldbci.shim import mission_protocol as mp
from fieldbci.shim.battery import BatteryModel
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.params import ParamStore, param_specs
from fieldbci.shim.sensors import NavEstimate
from fieldbci.shim.streams import StreamTable

M = mavlink2

# SET_POSITION_TARGET_* type_mask bits (a set bit means "ignore this field").
POS_BITS, VEL_BITS, ACC_BITS = 0b111, 0b111000, 0b111000000
YAW_IGNORE = 1024


class FlightControllerLike(Protocol):
    """The part of `fieldbci.dynamics.controller.FlightController` the shim drives."""

    def arm(self, k: int) -> None: ...
    def disarm(self, k: int) -> None: ...
    def set_velocity(self, k: int, vel_ned_mps: Any, yaw_rad: float | None = None) -> None: ...
    def set_position(self, k: int, pos_ned_m: Any, yaw_rad: float | None = None,
                     vel_ff_ned_mps: Any | None = None) -> None: ...
    def land(self, k: int) -> None: ...


@dataclass
class Setpoint:
    """A validated offboard setpoint in local NED (None: that part is not commanded)."""

    pos_ned_m: NDArray[np.float64] | None
    vel_ned_mps: NDArray[np.float64] | None
    yaw_rad: float | None


class NavPhase(Enum):
    """Where the navigator is inside the current mode."""

    START = "start"  # AUTO_MISSION entered, first tick not yet run
    RUN = "run"  # AUTO_MISSION flying its items
    COMPLETE = "complete"  # AUTO_MISSION after the last item
    GOTO = "goto"  # AUTO_LOITER flying to a reposition / fence-hold target
    HOLD = "hold"  # AUTO_LOITER arrived there
    CLIMB = "climb"  # AUTO_RTL climbing to the return altitude
    RETURN = "return"  # AUTO_RTL flying home at that altitude
    LAND = "land"  # descending (AUTO_LAND, or the end of RTL)
    DONE = "done"  # RTL entered on the ground: nothing to do


class ItemPhase(Enum):
    """Where the navigator is inside the current mission item."""

    GOTO = "goto"
    HOLD = "hold"
    DELAY = "delay"
    APPROACH = "approach"  # LAND item: over the landing point first
    DESCEND = "descend"
    LANDING = "landing"


@dataclass
class NavState:
    """The navigator's memory between ticks (positions are local NED, metres)."""

    phase: NavPhase | None = None
    target: NDArray[np.float64] | None = None  # hold / goto / takeoff target
    yaw_rad: float | None = None  # heading for a goto (None: face the way there)
    takeoff_alt_m: float | None = None  # from a NAV_TAKEOFF command, used once
    speed_mps: float | None = None  # None: MPC_XY_CRUISE
    captured_ns: int | None = None  # when the vehicle came within capture of a landing point
    rtl_down_m: float = 0.0  # RTL's return altitude as a NED down coordinate
    climb_target: NDArray[np.float64] | None = None  # RTL climb setpoint, fixed at the climb's start
    takeoff_target: NDArray[np.float64] | None = None  # a mission started on the ground climbs here first
    item_phase: ItemPhase | None = None
    item_target: NDArray[np.float64] | None = None
    hold_until_ns: int = 0  # sim time an item's hold or delay ends

    def clear_mode(self) -> None:
        """What every mode change forgets (speed, a pending takeoff altitude and the item survive)."""
        self.target = None
        self.phase = None


@dataclass
class FailsafeFlags:
    """Failsafes that have fired and not yet cleared (each fires once until it clears)."""

    dll: bool = False  # ground-station link lost
    geofence: bool = False
    bat_low: bool = False
    bat_crit: bool = False
    position: bool = False  # position estimate invalid (no GPS: a gps_loss fault)


@dataclass
class MissionState:
    """The stored mission and the progress through it; `current` is written by `set_current` only."""

    items: list[mp.MissionItem] = field(default_factory=list)
    started: bool = False
    complete: bool = False
    upload: mp.Upload | None = None
    _current: int = 0

    @property
    def current(self) -> int:
        return self._current

    def set_current(self, seq: int) -> None:
        """Make item `seq` the one flown next (the one place the current item changes)."""
        self._current = seq

    def replace(self, items: list[mp.MissionItem]) -> None:
        self.items = list(items)
        self.set_current(0)
        self.started = False
        self.complete = False

    @property
    def on_last_item(self) -> bool:
        return self._current + 1 >= len(self.items)

    def progress(self, mode: FlightMode) -> tuple[int, int, int]:
        """MISSION_CURRENT's (seq, total, mission_state)."""
        total = len(self.items)
        if total == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self.complete:
            state = M.MISSION_STATE_COMPLETE
        elif not self.started:
            state = M.MISSION_STATE_NOT_STARTED
        elif mode is FlightMode.AUTO_MISSION:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_PAUSED
        return min(self._current, max(total - 1, 0)), total, state


class VehicleState:
    """Vehicle k of a mission (system id k + 1, component 1): everything the handlers read and own."""

    def __init__(self, mission: Mission, k: int, ground_ned_m: NDArray[np.float64], est: NavEstimate) -> None:
        """`est`: the swarm's shared estimate errors (row k is this vehicle's); the server steps it."""
        self.config = mission
        self.k = k
        self.sysid = k + 1
        self.params = ParamStore(param_specs(mission, self.sysid))
        self.battery = BatteryModel()
        self.sync_battery_params()
        self.est = est
        self.streams = StreamTable()
        self.ground_ned_m = np.asarray(ground_ned_m, dtype=np.float64).copy()
        # Truth, refreshed by `update_from_world` every tick.
        self.t_ns = 0
        self.pos_ned_m = self.ground_ned_m.copy()
        self.vel_ned_mps = np.zeros(3)
        self.rpy_rad = np.zeros(3)
        self.rates_frd_radps = np.zeros(3)
        self.accel_frd_mps2 = np.array([0.0, 0.0, -9.81])
        self.on_ground = True
        self.propulsion_power_w = 0.0
        self.est_pos_ned_m = self.pos_ned_m.copy()
        self.est_vel_ned_mps = np.zeros(3)
        self._est_geodetic: NDArray[np.float64] | None = None
        self._geo0 = ned_to_geodetic(mission.home, np.zeros(3))
        self._geo_per_m = ned_to_geodetic(mission.home, np.ones(3)) - self._geo0
        self.home_ned_m = self.pos_ned_m.copy()
        self.home_geodetic = ned_to_geodetic(mission.home, self.home_ned_m)
        # Protocol state.
        self.armed = False
        self.mode = FlightMode.AUTO_LOITER
        self.landed_state = int(M.MAV_LANDED_STATE_ON_GROUND)
        self.setpoint: Setpoint | None = None
        self.setpoint_wall_s = -math.inf
        self.setpoint_t_ns: int | None = None  # sim time of the newest valid setpoint
        # Lockstep: local setpoints received whose commanded part changed (see offboard.setpoint_key).
        self.setpoint_changes = 0
        self.setpoint_key: tuple[object, ...] | None = None
        self.gcs_heartbeat_wall_s: float | None = None
        self.armed_wall_s = 0.0
        self.armed_t_ns = 0
        # In lockstep (a client paces the world) the failsafes PX4 counts in time count in
        # sim time, as PX4's do in lockstep; GCS heartbeat loss stays on wall time.
        self.sim_clock_failsafes = False
        self.has_taken_off = False
        self.landed_since_ns: int | None = None
        self.silenced = False
        self.dead = False  # a vehicle_crash fault: the autopilot died (silent, no events, motors off)
        self.link_cut_t_ns: int | None = None  # a gcs_link_loss fault: sim time the link was cut
        self.now_wall_s = 0.0
        self.mission = MissionState()
        self.nav = NavState()
        self.failsafe = FailsafeFlags()

    # --- the world's truth --------------------------------------------------------------
    def update_from_world(self, t_ns: int, pos: NDArray[np.float64], vel: NDArray[np.float64],
                          rpy: NDArray[np.float64], rates: NDArray[np.float64], accel: NDArray[np.float64],
                          on_ground: bool, power_w: float, dt_s: float) -> None:
        self.t_ns = t_ns
        self.pos_ned_m, self.vel_ned_mps, self.rpy_rad = pos, vel, rpy
        self.rates_frd_radps, self.accel_frd_mps2 = rates, accel
        self.on_ground = on_ground
        self.propulsion_power_w = power_w
        self.est_pos_ned_m = pos + self.est.pos_err_m[self.k] + self.est.bias_m[self.k]
        self.est_vel_ned_mps = vel + self.est.vel_err_mps[self.k]
        self._est_geodetic = None  # computed when a message needs it
        self.battery.step(dt_s, power_w, self.armed)
        if self.armed and self.alt_above_ground_m() > 1.0:
            self.has_taken_off = True
        if on_ground and abs(float(vel[2])) < 0.3:
            if self.landed_since_ns is None:
                self.landed_since_ns = t_ns
        else:
            self.landed_since_ns = None
        self.landed_state = self._landed_state(on_ground, float(vel[2]))

    def _landed_state(self, on_ground: bool, vel_down_mps: float) -> int:
        """EXTENDED_SYS_STATE.landed_state as PX4's land detector reports it."""
        if on_ground and abs(vel_down_mps) < 0.3:
            return int(M.MAV_LANDED_STATE_ON_GROUND)
        if self.mode is FlightMode.AUTO_LAND and vel_down_mps > 0.1:
            return int(M.MAV_LANDED_STATE_LANDING)
        if self.armed and self.alt_above_ground_m() < 1.0 and vel_down_mps < -0.1:
            return int(M.MAV_LANDED_STATE_TAKEOFF)
        return int(M.MAV_LANDED_STATE_IN_AIR)

    def sync_battery_params(self) -> None:
        p, b = self.params, self.battery
        b.capacity_mah = p["BAT_CAPACITY"]
        b.n_cells = p.get_int("BAT_N_CELLS")
        b.v_charged, b.v_empty = p["BAT_V_CHARGED"], p["BAT_V_EMPTY"]
        b.drain_s = p["SIM_BAT_DRAIN"]

    # --- geometry -------------------------------------------------------------------------
    @property
    def est_geodetic(self) -> NDArray[np.float64]:
        """[lat_deg, lon_deg, alt_m] of the position estimate."""
        if self._est_geodetic is None:
            self._est_geodetic = self.to_geodetic(self.est_pos_ned_m)
        return self._est_geodetic

    def to_geodetic(self, pos_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """`core.frames.ned_to_geodetic` about the mission home, which is linear: one multiply-add."""
        return self._geo0 + pos_ned_m * self._geo_per_m

    def global_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> NDArray[np.float64]:
        return np.asarray(geodetic_to_ned(self.config.home, lat_deg, lon_deg, alt_amsl_m), dtype=np.float64)

    def set_home(self, pos_ned_m: NDArray[np.float64]) -> None:
        self.home_ned_m = np.array(pos_ned_m, dtype=np.float64)
        self.home_geodetic = ned_to_geodetic(self.config.home, self.home_ned_m)

    def alt_above_ground_m(self) -> float:
        """Height of the CG above where it rests on the ground (the start position)."""
        return float(self.ground_ned_m[2] - self.pos_ned_m[2])

    def alt_above_home_m(self) -> float:
        return float(self.home_ned_m[2] - self.pos_ned_m[2])

    def gps_geodetic(self) -> NDArray[np.float64]:
        # A gps_glitch fault moves the fix itself (the estimate follows it, see faults.nav).
        return self.to_geodetic(self.est.gps_fix(self.pos_ned_m) + self.est.bias_m[self.k])

    def inside_geofence(self, pos_ned_m: NDArray[np.float64], margin_m: float = 0.0) -> bool:
        r_max, z_max = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        d = pos_ned_m - self.home_ned_m
        if r_max > 0 and math.hypot(float(d[0]), float(d[1])) > r_max - margin_m:
            return False
        return not (z_max > 0 and -float(d[2]) > z_max - margin_m)

    def clamp_to_geofence(self, pos_ned_m: NDArray[np.float64], margin_m: float = 1.0) -> NDArray[np.float64]:
        """The nearest point inside the fence (by `margin_m`) and above the ground."""
        p = np.array(pos_ned_m, dtype=np.float64)
        r_max, z_max = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        d = p - self.home_ned_m
        r = math.hypot(float(d[0]), float(d[1]))
        if r_max > 0 and r > r_max - margin_m:
            scale = max(r_max - margin_m, 0.0) / r
            p[0] = self.home_ned_m[0] + d[0] * scale
            p[1] = self.home_ned_m[1] + d[1] * scale
        if z_max > 0:
            p[2] = max(p[2], self.home_ned_m[2] - (z_max - margin_m))
        p[2] = min(p[2], float(self.ground_ned_m[2]))
        return p

    # --- checks ---------------------------------------------------------------------------
    def for_me(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.sysid) and target_component in (0, 1)

    def setpoint_age_s(self) -> float:
        """Age of the newest valid setpoint: sim seconds in lockstep, wall seconds otherwise."""
        if self.sim_clock_failsafes:
            return math.inf if self.setpoint_t_ns is None else ns_to_s(self.t_ns - self.setpoint_t_ns)
        return self.now_wall_s - self.setpoint_wall_s

    def offboard_signal_ok(self) -> bool:
        return self.setpoint is not None and self.setpoint_age_s() <= max(self.params["COM_OF_LOSS_T"], 0.05)

    def prearm_failure(self) -> str | None:
        if self.battery.remaining <= self.params["BAT_LOW_THR"]:
            return f"battery low ({self.battery.remaining:.0%})"
        if not self.inside_geofence(self.pos_ned_m):
            return "outside the geofence"
        if self.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND):
            return f"cannot arm in {self.mode.name}"
        if self.mode is FlightMode.OFFBOARD and not self.offboard_signal_ok():
            return "offboard mode without a setpoint stream"
        return None

    def prearm_ok(self) -> bool:
        return self.prearm_failure() is None

    def mission_progress(self) -> tuple[int, int, int]:
        return self.mission.progress(self.mode)
