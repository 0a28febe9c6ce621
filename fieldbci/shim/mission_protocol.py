"""The MAVLink mission protocol (upload, download, clear) and the checks on uploaded items.

Only `mission_type = MISSION` is served (no fence or rally plans: PX4's geofence comes from
parameters here). Items are checked one by one as they arrive (command, frame, finite
numbers) and as a whole at the end (every position inside the geofence); a bad item ends
the transfer with the MAV_MISSION_RESULT that names its problem, and the vehicle keeps its
previous mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim.codec import deg_from_e7

M = mavlink2

MAX_ITEMS = 1000
RETRY_WALL_S = 0.5  # re-request an item after this long without an answer
MAX_RETRIES = 5

NAV_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_DELAY,
})
DO_COMMANDS = frozenset({M.MAV_CMD_DO_CHANGE_SPEED})
POSITION_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF,
})
GLOBAL_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


@dataclass(frozen=True)
class MissionItem:
    """One item as stored: lat/lon in degrees, z in metres (frame says relative or AMSL)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    lat_deg: float
    lon_deg: float
    z_m: float

    @property
    def has_position(self) -> bool:
        return self.command in POSITION_COMMANDS and not (self.lat_deg == 0.0 and self.lon_deg == 0.0)

    def alt_rel_m(self, home_alt_m: float) -> float:
        return self.z_m if self.frame in RELATIVE_FRAMES else self.z_m - home_alt_m


def item_from_message(msg: mavlink2.MAVLink_message) -> MissionItem:
    """MISSION_ITEM_INT (lat/lon x 1e7) or legacy MISSION_ITEM (degrees) to a MissionItem."""
    if msg.get_type() == "MISSION_ITEM_INT":
        lat, lon = deg_from_e7(msg.x), deg_from_e7(msg.y)
        frame = msg.frame
    else:
        lat, lon = float(msg.x), float(msg.y)
        frame = {M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(msg.frame, msg.frame)
    return MissionItem(msg.seq, frame, msg.command, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, lat, lon, float(msg.z))


def check_item(item: MissionItem) -> tuple[int, str] | None:
    """(MAV_MISSION_RESULT, reason) if the item cannot be flown, else None."""
    if item.command not in NAV_COMMANDS and item.command not in DO_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {item.command} not supported"
    if item.command in POSITION_COMMANDS and item.frame not in GLOBAL_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame} not supported"
    for i, p in enumerate((item.param1, item.param2, item.param3)):
        if math.isinf(p):  # NaN is allowed: it means "default" in MAVLink
            return getattr(M, f"MAV_MISSION_INVALID_PARAM{i + 1}"), f"item {item.seq}: param{i + 1} is {p}"
    if item.command in POSITION_COMMANDS:
        if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
            return M.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude {item.lat_deg}"
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
            return M.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude {item.lon_deg}"
        if not math.isfinite(item.z_m):
            return M.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude {item.z_m}"
    if item.command == M.MAV_CMD_DO_CHANGE_SPEED and math.isfinite(item.param2) and not (
        -1.0 <= item.param2 <= 20.0
    ):
        return M.MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: speed {item.param2} m/s"
    hold = item.param1
    if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_DELAY) and math.isfinite(hold) and not (
        0.0 <= hold <= 3600.0
    ):
        return M.MAV_MISSION_INVALID_PARAM1, f"item {item.seq}: hold time {hold} s"
    return None


@dataclass
class Upload:
    """An upload in progress: the GCS (address, sysid, compid), the count, items so far."""

    peer: tuple[str, int]
    gcs_sysid: int
    gcs_compid: int
    count: int
    items: list[MissionItem]
    last_wall_s: float
    retries: int = 0

    @property
    def next_seq(self) -> int:
        return len(self.items)
