"""The vehicle side of the mission protocol: MISSION_COUNT/REQUEST_INT/ITEM_INT/ACK and friends."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import commander, navigator
from fieldbci.shim import mission_protocol as mp
from fieldbci.shim.codec import MAVLinkMessage, lat_e7
from fieldbci.shim.modes import FlightMode
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

M = mavlink2


def _ack(out: Outbox, msg: MAVLinkMessage, result: int, mission_type: int = 0) -> None:
    out.send(out.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))


def _addressed(v: VehicleState, msg: MAVLinkMessage) -> bool:
    return v.for_me(msg.target_system, getattr(msg, "target_component", 0))


def _mission_type(msg: MAVLinkMessage) -> int:
    return int(getattr(msg, "mission_type", 0))


def on_count(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """MISSION_COUNT: an upload begins."""
    if _addressed(v, msg):
        _count(v, out, msg, _mission_type(msg))


def on_item(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """MISSION_ITEM_INT or MISSION_ITEM: the next item of an upload."""
    if _addressed(v, msg):
        _item(v, out, msg)


def on_request_list(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """MISSION_REQUEST_LIST: a download begins (other plan types are empty)."""
    if not _addressed(v, msg):
        return
    mission_type = _mission_type(msg)
    count = len(v.mission.items) if mission_type == M.MAV_MISSION_TYPE_MISSION else 0
    out.send(out.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), count, mission_type))


def on_request_int(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if _addressed(v, msg):
        _send_item(v, out, msg, as_int=True)


def on_request(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """MISSION_REQUEST (the float form, deprecated but still answered)."""
    if _addressed(v, msg):
        _send_item(v, out, msg, as_int=False)


def on_clear_all(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not _addressed(v, msg):
        return
    mission_type = _mission_type(msg)
    if mission_type != M.MAV_MISSION_TYPE_MISSION:
        _ack(out, msg, M.MAV_MISSION_ACCEPTED, mission_type)  # nothing of that type is stored
        return
    v.mission.upload = None
    _replace_mission(v, out, [])
    out.event("mission", "mission cleared")
    _ack(out, msg, M.MAV_MISSION_ACCEPTED)


def on_set_current(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not _addressed(v, msg):
        return
    if 0 <= msg.seq < len(v.mission.items):
        navigator.set_mission_current(v, out, msg.seq)
    else:
        out.event_limited("rejected", f"MISSION_SET_CURRENT to missing item {msg.seq}")
        _ack(out, msg, M.MAV_MISSION_INVALID_SEQUENCE)


def _count(v: VehicleState, out: Outbox, msg: MAVLinkMessage, mission_type: int) -> None:
    if mission_type != M.MAV_MISSION_TYPE_MISSION:
        out.event_limited("unsupported", f"mission type {mission_type} (only MISSION plans are served)")
        _ack(out, msg, M.MAV_MISSION_UNSUPPORTED, mission_type)
        return
    if msg.count > mp.MAX_ITEMS:
        _ack(out, msg, M.MAV_MISSION_NO_SPACE)
        return
    if msg.count == 0:
        v.mission.upload = None
        _replace_mission(v, out, [])
        _ack(out, msg, M.MAV_MISSION_ACCEPTED)
        return
    v.mission.upload = mp.Upload(peer=("", 0), gcs_sysid=msg.get_srcSystem(), gcs_compid=msg.get_srcComponent(),
                         count=msg.count, items=[], last_wall_s=v.now_wall_s)
    request_next(v, out)


def request_next(v: VehicleState, out: Outbox) -> None:
    up = v.mission.upload
    if up is None:
        return
    up.last_wall_s = v.now_wall_s
    out.send(out.mav.mission_request_int_encode(up.gcs_sysid, up.gcs_compid, up.next_seq, 0))


def retry(v: VehicleState, out: Outbox) -> None:
    """Called on wall time: re-request a missing item, give up after MAX_RETRIES."""
    up = v.mission.upload
    if up is None or v.now_wall_s - up.last_wall_s < mp.RETRY_WALL_S:
        return
    up.retries += 1
    if up.retries > mp.MAX_RETRIES:
        v.mission.upload = None
        out.event("mission", f"upload abandoned: item {up.next_seq} never came")
        out.send(out.mav.mission_ack_encode(up.gcs_sysid, up.gcs_compid, M.MAV_MISSION_OPERATION_CANCELLED, 0))
        return
    request_next(v, out)


def _item(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    up = v.mission.upload
    if up is None or _mission_type(msg) != M.MAV_MISSION_TYPE_MISSION:
        out.event_limited("rejected", f"mission item {msg.seq} outside an upload")
        return
    if msg.seq != up.next_seq:
        # MAVLink's rule: ignore it and ask again for the one we need.
        out.event_limited("rejected", f"mission item {msg.seq} out of sequence (want {up.next_seq})")
        request_next(v, out)
        return
    item = mp.item_from_message(msg)
    bad = mp.check_item(item)
    if bad is None and item.has_position:
        alt_amsl = item.z_m + (float(v.home_geodetic[2]) if item.frame in mp.RELATIVE_FRAMES else 0.0)
        target = v.global_to_ned(item.lat_deg, item.lon_deg, alt_amsl)
        if item.command != M.MAV_CMD_NAV_LAND and not v.inside_geofence(target):
            bad = (M.MAV_MISSION_DENIED, f"item {item.seq} lies outside the geofence")
    if bad is not None:
        v.mission.upload = None
        out.event("rejected", f"mission upload refused: {bad[1]}")
        out.statustext(M.MAV_SEVERITY_WARNING, bad[1])
        _ack(out, msg, bad[0])
        return
    up.items.append(item)
    up.retries = 0
    if len(up.items) < up.count:
        request_next(v, out)
        return
    v.mission.upload = None
    _replace_mission(v, out, up.items)
    out.event("mission", f"mission of {len(up.items)} items uploaded")
    _ack(out, msg, M.MAV_MISSION_ACCEPTED)


def _replace_mission(v: VehicleState, out: Outbox, items: list[mp.MissionItem]) -> None:
    if v.mode is FlightMode.AUTO_MISSION:
        commander.set_mode(v, out, FlightMode.AUTO_LOITER, "mission replaced")
    v.mission.replace(items)
    out.stream(M.MAVLINK_MSG_ID_MISSION_CURRENT)


def _send_item(v: VehicleState, out: Outbox, msg: MAVLinkMessage, *, as_int: bool) -> None:
    if _mission_type(msg) != M.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(v.mission.items):
        _ack(out, msg, M.MAV_MISSION_INVALID_SEQUENCE, _mission_type(msg))
        return
    it = v.mission.items[msg.seq]
    current = int(it.seq == v.mission.current)
    if as_int:
        frame = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}.get(it.frame, it.frame)
        out.send(out.mav.mission_item_int_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, frame, it.command, current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, lat_e7(it.lat_deg),
            lat_e7(it.lon_deg), it.z_m, 0))
    else:
        out.send(out.mav.mission_item_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame, it.command, current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z_m, 0))
