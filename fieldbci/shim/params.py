"""The vehicle's parameters: PX4 names, units and ranges; PX4's bytewise encoding of integers.

PX4 sends every parameter value in PARAM_VALUE's float field; an INT32 parameter's bits are
copied into that float unchanged (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), which is
what MAVSDK expects from an autopilot that says it is PX4.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.mission import Mission

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    min: float
    max: float
    is_int: bool = False
    read_only: bool = False
    doc: str = ""

    @property
    def mav_type(self) -> int:
        return INT32 if self.is_int else REAL32


# PX4 geofence actions (GF_ACTION): 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land.
GF_ACTION_HOLD = 2
GF_ACTION_RTL = 3
GF_ACTION_LAND = 5
# PX4 data-link-loss actions (NAV_DLL_ACT): 0 disabled, 1 hold, 2 return, 3 land.
DLL_ACTION_HOLD = 1
DLL_ACTION_RTL = 2
DLL_ACTION_LAND = 3
# PX4 offboard-loss actions (COM_OBL_RC_ACT): 3 return, 4 land, 5 hold (the shim has no RC).
OBL_ACTION_RTL = 3
OBL_ACTION_LAND = 4
OBL_ACTION_HOLD = 5


def param_specs(mission: Mission, sysid: int) -> tuple[ParamSpec, ...]:
    """The parameter table of one vehicle; geofence limits come from the mission."""
    gf = mission.geofence
    return (
        ParamSpec("MAV_SYS_ID", sysid, 1, 250, is_int=True, read_only=True, doc="system id"),
        ParamSpec("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, doc="takeoff altitude above home, m"),
        ParamSpec("RTL_RETURN_ALT", 30.0, 0.0, 150.0, doc="return altitude above home, m"),
        ParamSpec("MPC_XY_CRUISE", 5.0, 0.5, 20.0, doc="mission and RTL horizontal speed, m/s"),
        ParamSpec("MPC_XY_VEL_MAX", 12.0, 0.5, 20.0, doc="horizontal speed limit, m/s"),
        ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, doc="climb rate limit, m/s"),
        ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, doc="descent rate limit, m/s"),
        ParamSpec("NAV_ACC_RAD", 2.0, 0.05, 50.0, doc="waypoint acceptance radius, m"),
        ParamSpec("COM_OF_LOSS_T", 1.0, 0.0, 60.0, doc="offboard setpoint loss timeout, wall s"),
        ParamSpec("COM_OBL_RC_ACT", OBL_ACTION_HOLD, 3, 5, is_int=True, doc="offboard loss action: 3 RTL, 4 land, 5 hold"),
        ParamSpec("COM_DL_LOSS_T", 10, 1, 300, is_int=True, doc="GCS heartbeat loss timeout, wall s"),
        ParamSpec("NAV_DLL_ACT", DLL_ACTION_RTL, 0, 3, is_int=True, doc="GCS loss action: 0 off, 1 hold, 2 RTL, 3 land"),
        ParamSpec("COM_DISARM_LAND", 2.0, -1.0, 20.0, doc="disarm this long after landing, s (<0 never)"),
        ParamSpec("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, doc="disarm if armed and no takeoff this long, wall s (<0 never)"),
        ParamSpec("GF_ACTION", GF_ACTION_RTL if gf.action == "rtl" else GF_ACTION_HOLD, 0, 5, is_int=True,
                  doc="geofence action: 0 none, 1 warn, 2 hold, 3 RTL, 5 land"),
        ParamSpec("GF_MAX_HOR_DIST", gf.max_radius_m, 0.0, 10000.0, doc="geofence radius about home, m (0 off)"),
        ParamSpec("GF_MAX_VER_DIST", gf.max_alt_m, 0.0, 1000.0, doc="geofence altitude above home, m (0 off)"),
        ParamSpec("BAT_N_CELLS", 3, 1, 12, is_int=True, doc="battery cells in series"),
        ParamSpec("BAT_CAPACITY", 5000.0, 100.0, 100000.0, doc="battery capacity, mAh"),
        ParamSpec("BAT_V_CHARGED", 4.2, 3.0, 4.5, doc="cell voltage when full, V"),
        ParamSpec("BAT_V_EMPTY", 3.5, 2.5, 4.0, doc="cell voltage when empty, V"),
        ParamSpec("BAT_LOW_THR", 0.15, 0.05, 0.5, doc="low battery (RTL) threshold, fraction"),
        ParamSpec("BAT_CRIT_THR", 0.07, 0.01, 0.4, doc="critical battery (land) threshold, fraction"),
        ParamSpec("COM_LOW_BAT_ACT", 1, 0, 1, is_int=True, doc="0 warn only, 1 RTL at low and land at critical"),
        ParamSpec("SIM_BAT_DRAIN", 0.0, 0.0, 100000.0,
                  doc="simulated full-to-empty time, sim s (0: discharge from propulsion power)"),
    )


def int_to_bytewise(value: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def bytewise_to_int(value: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


class ParamStore:
    """Values by name and index; `set` validates type and range and refuses read-only names."""

    def __init__(self, specs: tuple[ParamSpec, ...]) -> None:
        self.specs = specs
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._values: dict[str, float] = {s.name: float(s.default) for s in specs}

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get_int(self, name: str) -> int:
        return int(self._values[name])

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def spec(self, name: str) -> ParamSpec | None:
        i = self._index.get(name)
        return None if i is None else self.specs[i]

    def set(self, name: str, value: float) -> str | None:
        """Set a value in SI/plain form; returns None on success or the reason it was refused."""
        spec = self.spec(name)
        if spec is None:
            return f"unknown parameter {name!r}"
        if spec.read_only:
            return f"{name} is read-only"
        if not math.isfinite(value):
            return f"{name}: {value} is not a finite number"
        if spec.is_int and value != int(value):
            return f"{name} is an integer parameter, got {value}"
        # Values arrive as float32: 0.4 is 0.4000000059604645 on the wire.
        slack = 1e-6 * max(1.0, abs(spec.min), abs(spec.max))
        if not spec.min - slack <= value <= spec.max + slack:
            return f"{name}: {value:g} outside [{spec.min:g}, {spec.max:g}]"
        self._values[name] = float(value)
        return None

    def wire_value(self, name: str) -> float:
        """The float sent in PARAM_VALUE (integers bytewise, as PX4 does)."""
        spec = self.specs[self._index[name]]
        v = self._values[name]
        return int_to_bytewise(int(v)) if spec.is_int else v

    def from_wire(self, name: str, wire: float, param_type: int) -> float:
        """Decode PARAM_SET's float for `name`: INT types bytewise, REAL32 as it is."""
        if param_type in (
            mavlink2.MAV_PARAM_TYPE_INT32,
            mavlink2.MAV_PARAM_TYPE_UINT32,
            mavlink2.MAV_PARAM_TYPE_INT16,
            mavlink2.MAV_PARAM_TYPE_UINT16,
            mavlink2.MAV_PARAM_TYPE_INT8,
            mavlink2.MAV_PARAM_TYPE_UINT8,
        ):
            return float(bytewise_to_int(wire))
        return float(wire)
