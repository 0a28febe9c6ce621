"""One PX4-like vehicle: the MAVLink protocol state (modes, commands, params, mission transfer).

What the vehicle does in each mode (takeoff, hold, mission, RTL, land) lives in `navigator`,
the failsafes in `failsafe`; both act through this object. All input is hostile until proven
otherwise: targets are checked, every number that reaches the flight controller is finite
and inside the envelope, and nothing a client sends can raise out of `handle`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.frames import geodetic_to_ned, ned_to_geodetic
from fieldbci.mission import Mission
from fieldbci.shim import mission_protocol as mp
from fieldbci.shim import telemetry
from fieldbci.shim.battery import BatteryModel
from fieldbci.shim.codec import MavCodec, MAVLinkMessage
from fieldbci.shim.modes import MANUAL_MODES, FlightMode, mode_from_custom, mode_from_main_sub
from fieldbci.shim.params import ParamStore, param_specs
from fieldbci.shim.sensors import NavEstimate

log = logging.getLogger(__name__)
M = mavlink2

FORCE_MAGIC = 21196  # param2 of ARM_DISARM that skips checks, as in PX4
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
# SET_POSITION_TARGET type_mask bits.
POS_BITS, VEL_BITS, ACC_BITS = 0b111, 0b111000, 0b111000000
YAW_IGNORE = 1024
EVENT_REPEAT_WALL_S = 1.0  # the same kind of "ignored input" event at most this often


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


Sender = Callable[[bytes], None]
EventSink = Callable[[str, str], None]


class Vehicle:
    """Vehicle k of a mission: system id k + 1, component 1, PX4 modes and protocol."""

    def __init__(self, mission: Mission, k: int, controller: FlightControllerLike,
                 ground_ned_m: NDArray[np.float64], *, send: Sender, emit: EventSink,
                 rng: np.random.Generator, est: NavEstimate | None = None) -> None:
        """`est`: the swarm's shared estimate errors (row k is this vehicle's); the server steps it."""
        self.mission = mission
        self.k = k
        self.sysid = k + 1
        self.codec = MavCodec(self.sysid, 1)
        self.mav = self.codec.mav
        self.ctrl = controller
        self._send = send
        self._emit = emit
        self.params = ParamStore(param_specs(mission, self.sysid))
        self.battery = BatteryModel()
        self._sync_battery_params()
        self.est = est if est is not None else NavEstimate(k + 1, mission.sensors, rng)
        self.streams = telemetry.StreamTable()
        self.ground_ned_m = np.asarray(ground_ned_m, dtype=np.float64).copy()
        # Truth, refreshed by `update_state` every tick.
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
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.setpoint: Setpoint | None = None
        self.setpoint_wall_s = -math.inf
        self.gcs_heartbeat_wall_s: float | None = None
        self.armed_wall_s = 0.0
        self.has_taken_off = False
        self.landed_since_ns: int | None = None
        self.mission_items: list[mp.MissionItem] = []
        self.mission_current = 0
        self.mission_started = False
        self.mission_complete = False
        self.upload: mp.Upload | None = None
        self.silenced = False
        self._last_event_wall: dict[str, float] = {}
        self.ignored_inputs = 0
        # Navigator and failsafe state (owned by those modules; kept here so one object
        # holds a vehicle's whole state).
        self.nav: dict[str, Any] = {}
        self.failsafe: dict[str, bool] = {"offboard": False, "dll": False, "geofence": False,
                                          "bat_low": False, "bat_crit": False}
        self.now_wall_s = 0.0

    # --- output ---------------------------------------------------------------------------
    def send(self, msg: MAVLinkMessage) -> None:
        if not self.silenced:
            self._send(self.codec.encode(msg))

    def event(self, kind: str, message: str) -> None:
        self._emit(kind, message)

    def event_limited(self, kind: str, message: str) -> None:
        """An event for ignored input, at most once a second per kind (fuzzing must not flood)."""
        self.ignored_inputs += 1
        last = self._last_event_wall.get(kind, -math.inf)
        if self.now_wall_s - last >= EVENT_REPEAT_WALL_S:
            self._last_event_wall[kind] = self.now_wall_s
            self._emit(kind, message)

    def statustext(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def heartbeat(self) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        if self.failsafe["bat_crit"]:
            status = M.MAV_STATE_CRITICAL
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                            self.mode.custom_mode, status))

    def send_stream(self, msg_id: int) -> bool:
        msg = telemetry.build(self, msg_id)
        if msg is None:
            return False
        self.send(msg)
        return True

    # --- state from the world -------------------------------------------------------------
    def update_state(self, t_ns: int, pos: NDArray[np.float64], vel: NDArray[np.float64],
                     rpy: NDArray[np.float64], rates: NDArray[np.float64], accel: NDArray[np.float64],
                     on_ground: bool, power_w: float, dt_s: float) -> None:
        self.t_ns = t_ns
        self.pos_ned_m, self.vel_ned_mps, self.rpy_rad = pos, vel, rpy
        self.rates_frd_radps, self.accel_frd_mps2 = rates, accel
        self.on_ground = on_ground
        self.propulsion_power_w = power_w
        self.est_pos_ned_m = pos + self.est.pos_err_m[self.k]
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

    @property
    def est_geodetic(self) -> NDArray[np.float64]:
        """[lat_deg, lon_deg, alt_m] of the position estimate."""
        if self._est_geodetic is None:
            self._est_geodetic = self.to_geodetic(self.est_pos_ned_m)
        return self._est_geodetic

    def to_geodetic(self, pos_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """`core.frames.ned_to_geodetic` about the mission home, which is linear: one multiply-add."""
        return self._geo0 + pos_ned_m * self._geo_per_m

    def alt_above_ground_m(self) -> float:
        """Height of the CG above where it rests on the ground (the start position)."""
        return float(self.ground_ned_m[2] - self.pos_ned_m[2])

    def alt_above_home_m(self) -> float:
        return float(self.home_ned_m[2] - self.pos_ned_m[2])

    def gps_geodetic(self) -> NDArray[np.float64]:
        return self.to_geodetic(self.est.gps_fix(self.pos_ned_m))

    def mission_progress(self) -> tuple[int, int, int]:
        total = len(self.mission_items)
        if total == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            state = M.MISSION_STATE_COMPLETE
        elif not self.mission_started:
            state = M.MISSION_STATE_NOT_STARTED
        elif self.mode is FlightMode.AUTO_MISSION:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_PAUSED
        return min(self.mission_current, max(total - 1, 0)), total, state

    def _sync_battery_params(self) -> None:
        p = self.params
        b = self.battery
        b.capacity_mah = p["BAT_CAPACITY"]
        b.n_cells = p.get_int("BAT_N_CELLS")
        b.v_charged, b.v_empty = p["BAT_V_CHARGED"], p["BAT_V_EMPTY"]
        b.drain_s = p["SIM_BAT_DRAIN"]

    # --- geometry helpers -------------------------------------------------------------------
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

    def global_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> NDArray[np.float64]:
        return np.asarray(geodetic_to_ned(self.mission.home, lat_deg, lon_deg, alt_amsl_m), dtype=np.float64)

    # --- mode changes ---------------------------------------------------------------------
    def set_mode(self, mode: FlightMode, reason: str) -> str | None:
        """Switch to `mode`; None on success, else why not (nothing changes then)."""
        from fieldbci.shim import navigator

        if mode in MANUAL_MODES:
            return f"{mode.name} needs RC input, which this vehicle has not"
        if mode is FlightMode.AUTO_READY:
            return "AUTO_READY cannot be commanded"
        if mode is FlightMode.OFFBOARD and not self.offboard_signal_ok():
            return "no offboard setpoint stream"
        if mode is FlightMode.AUTO_MISSION and not self.mission_items:
            return "no mission uploaded"
        if mode is FlightMode.AUTO_TAKEOFF and not self.armed:
            return "takeoff needs an armed vehicle"
        old = self.mode
        self.mode = mode
        navigator.enter(self, mode)
        if old is not mode or mode is FlightMode.AUTO_MISSION:
            self.event("mode", f"{old.name} -> {mode.name} ({reason})")
            self.heartbeat()
            self.send_stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)
        return None

    def offboard_signal_ok(self) -> bool:
        return self.setpoint is not None and self.now_wall_s - self.setpoint_wall_s <= max(
            self.params["COM_OF_LOSS_T"], 0.05
        )

    def prearm_ok(self) -> bool:
        return self.prearm_failure() is None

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

    def arm(self, force: bool, reason: str) -> str | None:
        if self.armed:
            return None
        if not force:
            why = self.prearm_failure()
            if why is not None:
                return why
        self.armed = True
        self.armed_wall_s = self.now_wall_s
        self.has_taken_off = False
        self.ctrl.arm(self.k)
        # PX4 sets home where the vehicle arms.
        self.home_ned_m = self.pos_ned_m.copy()
        self.home_geodetic = ned_to_geodetic(self.mission.home, self.home_ned_m)
        self.event("arm", f"armed ({reason})")
        from fieldbci.shim import navigator

        navigator.enter(self, self.mode)
        self.heartbeat()
        self.send_stream(M.MAVLINK_MSG_ID_HOME_POSITION)
        return None

    def disarm(self, force: bool, reason: str) -> str | None:
        if not self.armed:
            return None
        if not force and not self.on_ground:
            return "in the air (force it with param2 = 21196)"
        self.armed = False
        self.ctrl.disarm(self.k)
        self.event("disarm", f"disarmed ({reason})")
        if self.mode is not FlightMode.AUTO_LOITER and self.mode is not FlightMode.AUTO_MISSION:
            # PX4 falls back to hold once landed and disarmed (RTL, land, takeoff end there).
            old, self.mode = self.mode, FlightMode.AUTO_LOITER
            self.event("mode", f"{old.name} -> AUTO_LOITER (disarmed)")
        self.heartbeat()
        return None

    # --- input ----------------------------------------------------------------------------
    def for_me(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.sysid) and target_component in (0, 1)

    def handle(self, msg: MAVLinkMessage, now_wall_s: float) -> None:
        """Act on one message from a client; never raises."""
        self.now_wall_s = now_wall_s
        if self.silenced:
            return
        try:
            self._dispatch(msg)
        except Exception:  # a bug or an input nobody foresaw must not take the world down
            log.exception("vehicle %d: error handling %s", self.k, msg.get_type())
            self.event_limited("error", f"internal error handling {msg.get_type()}")

    def _dispatch(self, msg: MAVLinkMessage) -> None:
        from fieldbci.shim import commands, offboard

        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.get_srcSystem() != self.sysid and msg.type != M.MAV_TYPE_QUADROTOR:
                if self.failsafe["dll"]:
                    self.failsafe["dll"] = False
                    self.event("failsafe", "ground station link regained")
                self.gcs_heartbeat_wall_s = self.now_wall_s
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            commands.handle_command(self, msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            offboard.handle_local(self, msg)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            offboard.handle_global(self, msg)
        elif t == "SET_MODE":
            self._handle_set_mode(msg)
        elif t.startswith("PARAM_"):
            self._handle_param(msg)
        elif t.startswith("MISSION_"):
            from fieldbci.shim import mission_transfer

            mission_transfer.handle(self, msg)
        elif t == "TIMESYNC" and msg.tc1 == 0:
            self.send(self.mav.timesync_encode(self.t_ns, msg.ts1))

    def _handle_set_mode(self, msg: MAVLinkMessage) -> None:
        if msg.target_system != self.sysid:
            return
        mode = mode_from_custom(msg.custom_mode)
        if mode is None or not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.event_limited("rejected", f"SET_MODE to unknown mode {msg.custom_mode:#x}")
            return
        why = self.set_mode(mode, "SET_MODE")
        if why is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"mode change denied: {why}")

    # --- parameters -----------------------------------------------------------------------
    def send_param(self, name: str) -> None:
        spec = self.params.spec(name)
        if spec is None:
            return
        self.send(self.mav.param_value_encode(name.encode(), self.params.wire_value(name), spec.mav_type,
                                              len(self.params), self.params.index_of(name)))

    def _param_name(self, raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", errors="replace")
        return str(raw).split("\x00", 1)[0]

    def _handle_param(self, msg: MAVLinkMessage) -> None:
        t = msg.get_type()
        if t not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return
        if not self.for_me(msg.target_system, msg.target_component):
            return
        if t == "PARAM_REQUEST_LIST":
            for each in self.params.specs:
                self.send_param(each.name)
            return
        if t == "PARAM_REQUEST_READ":
            name = self._param_name(msg.param_id)
            if msg.param_index >= 0:
                if msg.param_index < len(self.params):
                    self.send_param(self.params.specs[msg.param_index].name)
                return
            if self.params.spec(name) is not None:
                self.send_param(name)
            else:
                self.event_limited("rejected", f"PARAM_REQUEST_READ of unknown {name!r}")
            return
        name = self._param_name(msg.param_id)
        spec = self.params.spec(name)
        if spec is None:
            self.event_limited("rejected", f"PARAM_SET of unknown {name!r}")
            return
        value = self.params.from_wire(name, msg.param_value, msg.param_type)
        why = self.params.set(name, value)
        if why is not None:
            self.event("rejected", f"PARAM_SET refused: {why}")
            self.statustext(M.MAV_SEVERITY_WARNING, f"param refused: {name}")
        else:
            self.event("param", f"{name} = {value:g}")
            if name.startswith(("BAT_", "SIM_BAT")):
                self._sync_battery_params()
        # PX4 always answers with the value now in force (old one if refused).
        self.send_param(name)

    def autopilot_version(self) -> MAVLinkMessage:
        return self.mav.autopilot_version_encode(
            CAPABILITIES, PX4_FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid,
        )

    def mode_from_do_set_mode(self, base: float, main: float, sub: float) -> FlightMode | None:
        if not math.isfinite(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return mode_from_main_sub(main, sub)
