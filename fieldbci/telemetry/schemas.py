"""Topics of a fieldbci flight log and the JSON Schema registered for each.

Every message is one JSON object (message encoding `json`, schema encoding `jsonschema`).
The project's own topics use NED and SI units, named in the fields; the Foxglove
well-known schemas (`foxglove.LocationFix`, `foxglove.SceneUpdate`, `foxglove.Log`) are what
Foxglove's map, 3D and Log panels read, and the 3D one is in ENU about the mission home (frame_id `home_enu`).
"""

from __future__ import annotations

import json
from typing import Any

FORMAT_VERSION = "1"
METADATA_NAME = "fieldbci"
END_METADATA_NAME = "fieldbci.end"
ENU_FRAME_ID = "home_enu"  # ENU axes (east, north, up) about the mission home
GEODETIC_FRAME_ID = "wgs84"

_NUM: dict[str, Any] = {"type": "number"}
_NUM_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}


def _vec(n: int, nullable: bool = False) -> dict[str, Any]:
    arr: dict[str, Any] = {"type": "array", "items": _NUM, "minItems": n, "maxItems": n}
    if nullable:
        return {"anyOf": [arr, {"type": "null"}]}
    return arr


def _obj(title: str, props: dict[str, Any], required: list[str] | None = None, extra: bool = False) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
        "additionalProperties": extra,
    }


TRUTH = _obj(
    "fieldbci.Truth",
    {
        "pos_ned_m": {**_vec(3), "description": "position NED about home (m)"},
        "vel_ned_mps": {**_vec(3), "description": "velocity NED (m/s)"},
        "rpy_rad": {**_vec(3), "description": "roll, pitch, yaw of FRD body in NED (rad)"},
        "rates_frd_radps": {**_vec(3), "description": "body rates p, q, r (rad/s)"},
        "motor_cmd": {"type": "array", "items": _NUM, "description": "motor commands 0..1"},
        "propulsion_power_w": {**_NUM, "description": "electrical power into the motors (W)"},
        "on_ground": {"type": "boolean"},
        "lat_deg": _NUM,
        "lon_deg": _NUM,
        "alt_m": {**_NUM, "description": "altitude above mean sea level (m)"},
    },
)
TELEMETRY = _obj(
    "fieldbci.Telemetry",
    {},
    required=[],
    extra=True,  # whatever MAVSDK gave the controller: free-form scalars and arrays
)
SETPOINT = _obj(
    "fieldbci.Setpoint",
    {
        "mode": {"type": "string", "description": "velocity | position | ..."},
        "vel_ned_mps": {**_vec(3, nullable=True), "description": "commanded velocity NED (m/s)"},
        "yaw_rad": {**_NUM_OR_NULL, "description": "commanded heading (rad)"},
        "pos_ned_m": {**_vec(3, nullable=True), "description": "commanded position NED (m)"},
        # Optional (logs before it lack it): the master's commanded yaw rate, which the
        # normalized reward's correct action turns the slots with.
        "yaw_rate_radps": {**_NUM_OR_NULL, "description": "commanded yaw rate about down (rad/s)"},
    },
    required=["mode", "vel_ned_mps", "yaw_rad", "pos_ned_m"],
)
POLICY = _obj(
    "fieldbci.PolicyStep",
    {
        "action_ned_mps": {**_vec(3), "description": "policy output, velocity NED (m/s)"},
        "obs_age_s": {**_NUM_OR_NULL, "description": "age of the newest master broadcast seen (s); null: none yet"},
        "belief_norm": {**_NUM_OR_NULL, "description": "L2 norm of the belief state"},
        "compute_cycles": {**_NUM, "description": "CPU cycles spent on this step (eq. 4 workload)"},
        "obs": {"type": ["object", "null"], "description": "optional observation summary"},
    },
)
RADIO = _obj(
    "fieldbci.RadioTx",
    {
        "sender": {"type": "integer"},
        "receiver": {"type": "integer"},
        "distance_m": _NUM,
        "sinr_db": {**_NUM_OR_NULL, "description": "SINR at the receiver (dB); null: -inf"},
        "delivered": {"type": "boolean"},
        "delay_s": {**_NUM_OR_NULL, "description": "send to arrival (s): bits / R + extra_delay_s; null when lost"},
        "bits": {"type": "integer"},
        "energy_j": {**_NUM, "description": "transmit energy spent (J), lost or not"},
        "drop": {"enum": ["outage", "extra_loss", "burst", "blackout", None],
                 "description": "why the packet was lost (first cause in channel order); null when delivered"},
        "burst_bad": {"type": ["boolean", "null"],
                      "description": "the link's Gilbert-Elliott state was bad; null without radio.burst"},
        "extra_delay_s": {**_NUM_OR_NULL, "description": "latency_s + jitter drawn for the packet (s); null when lost"},
    },
)
MISSION_PHASES: tuple[str, ...] = (
    "takeoff", "assemble", "cruise_start", "hover_start", "hover_settled", "hover_end",
    "cruise_end", "land", "landed",
)
MISSION = _obj(
    "fieldbci.MissionPhase",
    {
        "phase": {"type": "string", "enum": list(MISSION_PHASES)},
        "hover_index": {"type": ["integer", "null"]},
        "detail": {"type": "string"},
    },
)
SEVERITIES: tuple[str, ...] = ("debug", "info", "warning", "error", "critical")
EVENT = _obj(
    "fieldbci.Event",
    {
        "vehicle": {"type": ["integer", "null"], "description": "vehicle index; null: whole trial"},
        "kind": {"type": "string"},
        "message": {"type": "string"},
        "severity": {"type": "string", "enum": list(SEVERITIES)},
    },
)

# Derived by the writer (fieldbci.telemetry.status): lists over the followers, index i = vehicle i + 1.
SLOT_ERROR = _obj(
    "fieldbci.SlotError",
    {
        "slot_error_m": {"type": "array", "items": _NUM, "description": "each follower's distance from its slot (m), truth"},
        "mean_m": {**_NUM, "description": "mean over the followers (m)"},
        "max_m": {**_NUM, "description": "largest over the followers (m)"},
    },
)
LINK = _obj(
    "fieldbci.LinkState",
    {
        "delivery_ratio": {"type": "array", "items": _NUM_OR_NULL,
                           "description": "per follower, delivered share of its last `window` broadcasts; null: none yet"},
        "delivery_ratio_mean": {**_NUM_OR_NULL, "description": "mean of delivery_ratio over the followers"},
        "delivery_ratio_min": {**_NUM_OR_NULL, "description": "worst follower's delivery_ratio"},
        "sinr_db": {"type": "array", "items": _NUM_OR_NULL, "description": "per follower, SINR of its last broadcast (dB)"},
        "window": {"type": "integer"},
        "sent": {"type": "integer", "description": "transmissions so far (a broadcast is one per follower)"},
        "delivered": {"type": "integer", "description": "of which delivered"},
    },
)

# Foxglove well-known schemas, written from the field list of Foxglove's schema reference.
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: _NUM for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: _NUM for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: _NUM for k in "rgba"}}
LOCATION_FIX = {
    "title": "foxglove.LocationFix",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": _NUM,
        "longitude": _NUM,
        "altitude": _NUM,
        "position_covariance": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer"},
        "color": _COLOR,
    },
}
LOG = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}
_SPHERE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}}
_LINE = {
    "type": "object",
    "properties": {
        "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": _POSE,
        "thickness": _NUM,
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": _VEC3},
        "color": _COLOR,
        "colors": {"type": "array", "items": _COLOR},
        "indices": {"type": "array", "items": {"type": "integer"}},
    },
}
_TEXT = {
    "type": "object",
    "properties": {
        "pose": _POSE,
        "billboard": {"type": "boolean"},
        "font_size": _NUM,
        "scale_invariant": {"type": "boolean"},
        "color": _COLOR,
        "text": {"type": "string"},
    },
}
_ENTITY = {
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _TIME,
        "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object"}},
        "arrows": {"type": "array"},
        "cubes": {"type": "array", "items": _SPHERE},
        "spheres": {"type": "array", "items": _SPHERE},
        "cylinders": {"type": "array"},
        "lines": {"type": "array", "items": _LINE},
        "triangles": {"type": "array"},
        "texts": {"type": "array", "items": _TEXT},
        "models": {"type": "array"},
    },
}
SCENE_UPDATE = {
    "title": "foxglove.SceneUpdate",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {"type": "array", "items": _ENTITY},
    },
}

# Per-vehicle topics are "/uav{k}/<name>"; the rest are one channel for the whole trial.
VEHICLE_TOPICS: dict[str, tuple[str, dict[str, Any]]] = {
    "truth": ("fieldbci.Truth", TRUTH),
    "telemetry": ("fieldbci.Telemetry", TELEMETRY),
    "setpoint": ("fieldbci.Setpoint", SETPOINT),
    "policy": ("fieldbci.PolicyStep", POLICY),
    "location": ("foxglove.LocationFix", LOCATION_FIX),
}
TRIAL_TOPICS: dict[str, tuple[str, dict[str, Any]]] = {
    "/radio": ("fieldbci.RadioTx", RADIO),
    "/mission": ("fieldbci.MissionPhase", MISSION),
    "/events": ("fieldbci.Event", EVENT),
    "/formation": ("foxglove.SceneUpdate", SCENE_UPDATE),
    "/slot_error": ("fieldbci.SlotError", SLOT_ERROR),
    "/link": ("fieldbci.LinkState", LINK),
    "/log": ("foxglove.Log", LOG),
}


def vehicle_topic(k: int, name: str) -> str:
    return f"/uav{k}/{name}"


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()
