"""The vehicle side of the mission protocol: MISSION_COUNT/REQUEST_INT/ITEM_INT/ACK and friends."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import mission_protocol as mp
from fieldbci.shim import navigator
from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.modes import FlightMode

if TYPE_CHECKING:
    from fieldbci.shim.vehicle import Vehicle

M = mavlink2


def _ack(v: Vehicle, msg: MAVLinkMessage, result: int, mission_type: int = 0) -> None:
    v.send(v.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))


def handle(v: Vehicle, msg: MAVLinkMessage) -> None:
    t = msg.get_type()
    if t in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
        return
    if not v.for_me(msg.target_system, getattr(msg, "target_component", 0)):
        return
    mission_type = getattr(msg, "mission_type", 0)
    if t == "MISSION_COUNT":
        _count(v, msg, mission_type)
    elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
        _item(v, msg)
    elif t == "MISSION_REQUEST_LIST":
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            v.send(v.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type))
            return
        v.send(v.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                          len(v.mission_items), mission_type))
    elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        _send_item(v, msg, as_int=t == "MISSION_REQUEST_INT")
    elif t == "MISSION_CLEAR_ALL":
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            _ack(v, msg, M.MAV_MISSION_ACCEPTED, mission_type)  # nothing of that type is stored
            return
        v.upload = None
        _replace_mission(v, [])
        v.event("mission", "mission cleared")
        _ack(v, msg, M.MAV_MISSION_ACCEPTED)
    elif t == "MISSION_SET_CURRENT":
        if 0 <= msg.seq < len(v.mission_items):
            navigator.set_mission_current(v, msg.seq)
        else:
            v.event_limited("rejected", f"MISSION_SET_CURRENT to missing item {msg.seq}")
            _ack(v, msg, M.MAV_MISSION_INVALID_SEQUENCE)
    # MISSION_ACK from the GCS ends a download; there is nothing to keep.


def _count(v: Vehicle, msg: MAVLinkMessage, mission_type: int) -> None:
    if mission_type != M.MAV_MISSION_TYPE_MISSION:
        v.event_limited("unsupported", f"mission type {mission_type} (only MISSION plans are served)")
        _ack(v, msg, M.MAV_MISSION_UNSUPPORTED, mission_type)
        return
    if msg.count > mp.MAX_ITEMS:
        _ack(v, msg, M.MAV_MISSION_NO_SPACE)
        return
    if msg.count == 0:
        v.upload = None
        _replace_mission(v, [])
        _ack(v, msg, M.MAV_MISSION_ACCEPTED)
        return
    v.upload = mp.Upload(peer=("", 0), gcs_sysid=msg.get_srcSystem(), gcs_compid=msg.get_srcComponent(),
                         count=msg.count, items=[], last_wall_s=v.now_wall_s)
    request_next(v)


def request_next(v: Vehicle) -> None:
    up = v.upload
    if up is None:
        return
    up.last_wall_s = v.now_wall_s
    v.send(v.mav.mission_request_int_encode(up.gcs_sysid, up.gcs_compid, up.next_seq, 0))


def retry(v: Vehicle) -> None:
    """Called on wall time: re-request a missing item, give up after MAX_RETRIES."""
    up = v.upload
    if up is None or v.now_wall_s - up.last_wall_s < mp.RETRY_WALL_S:
        return
    up.retries += 1
    if up.retries > mp.MAX_RETRIES:
        v.upload = None
        v.event("mission", f"upload abandoned: item {up.next_seq} never came")
        v.send(v.mav.mission_ack_encode(up.gcs_sysid, up.gcs_compid, M.MAV_MISSION_OPERATION_CANCELLED, 0))
        return
    request_next(v)


def _item(v: Vehicle, msg: MAVLinkMessage) -> None:
    up = v.upload
    if up is None or getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
        v.event_limited("rejected", f"mission item {msg.seq} outside an upload")
        return
    if msg.seq != up.next_seq:
        # MAVLink's rule: ignore it and ask again for the one we need.
        v.event_limited("rejected", f"mission item {msg.seq} out of sequence (want {up.next_seq})")
        request_next(v)
        return
    item = mp.item_from_message(msg)
    bad = mp.check_item(item)
    if bad is None and item.has_position:
        alt_amsl = item.z_m + (float(v.home_geodetic[2]) if item.frame in mp.RELATIVE_FRAMES else 0.0)
        target = v.global_to_ned(item.lat_deg, item.lon_deg, alt_amsl)
        if item.command != M.MAV_CMD_NAV_LAND and not v.inside_geofence(target):
            bad = (M.MAV_MISSION_DENIED, f"item {item.seq} lies outside the geofence")
    if bad is not None:
        v.upload = None
        v.event("rejected", f"mission upload refused: {bad[1]}")
        v.statustext(M.MAV_SEVERITY_WARNING, bad[1])
        _ack(v, msg, bad[0])
        return
    up.items.append(item)
    up.retries = 0
    if len(up.items) < up.count:
        request_next(v)
        return
    v.upload = None
    _replace_mission(v, up.items)
    v.event("mission", f"mission of {len(up.items)} items uploaded")
    _ack(v, msg, M.MAV_MISSION_ACCEPTED)


def _replace_mission(v: Vehicle, items: list[mp.MissionItem]) -> None:
    if v.mode is FlightMode.AUTO_MISSION:
        v.set_mode(FlightMode.AUTO_LOITER, "mission replaced")
    v.mission_items = list(items)
    v.mission_current = 0
    v.mission_started = False
    v.mission_complete = False
    v.send_stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def _send_item(v: Vehicle, msg: MAVLinkMessage, *, as_int: bool) -> None:
    if getattr(msg, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(v.mission_items):
        _ack(v, msg, M.MAV_MISSION_INVALID_SEQUENCE, getattr(msg, "mission_type", 0))
        return
    it = v.mission_items[msg.seq]
    current = int(it.seq == v.mission_current)
    if as_int:
        frame = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}.get(it.frame, it.frame)
        v.send(v.mav.mission_item_int_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, frame, it.command, current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, int(round(it.lat_deg * 1e7)),
            int(round(it.lon_deg * 1e7)), it.z_m, 0))
    else:
        v.send(v.mav.mission_item_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command, current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z_m, 0))
