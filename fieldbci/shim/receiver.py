"""The receiver: one table from MAVLink message type to the handler that owns it (PX4's mavlink receiver).

A handler is `handler(state, outbox, msg)`; messages without an entry are ignored, as PX4
ignores what it does not subscribe to. Nothing a client sends can raise out of `handle`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from fieldbci.shim import commander, commands, failsafe, mission_transfer, offboard, param_protocol
from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

log = logging.getLogger(__name__)

Handler = Callable[[VehicleState, Outbox, MAVLinkMessage], None]


def _timesync(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """Answer a TIMESYNC request (tc1 = 0) with our time in ns of sim time."""
    if msg.tc1 == 0:
        out.send(out.mav.timesync_encode(v.t_ns, msg.ts1))


DISPATCH: dict[str, Handler] = {
    "HEARTBEAT": failsafe.on_heartbeat,
    "COMMAND_LONG": commands.handle_command,
    "COMMAND_INT": commands.handle_command,
    "SET_POSITION_TARGET_LOCAL_NED": offboard.handle_local,
    "SET_POSITION_TARGET_GLOBAL_INT": offboard.handle_global,
    "SET_MODE": commander.handle_set_mode,
    "PARAM_REQUEST_LIST": param_protocol.on_request_list,
    "PARAM_REQUEST_READ": param_protocol.on_request_read,
    "PARAM_SET": param_protocol.on_set,
    "MISSION_COUNT": mission_transfer.on_count,
    "MISSION_ITEM_INT": mission_transfer.on_item,
    "MISSION_ITEM": mission_transfer.on_item,
    "MISSION_REQUEST_LIST": mission_transfer.on_request_list,
    "MISSION_REQUEST_INT": mission_transfer.on_request_int,
    "MISSION_REQUEST": mission_transfer.on_request,
    "MISSION_CLEAR_ALL": mission_transfer.on_clear_all,
    "MISSION_SET_CURRENT": mission_transfer.on_set_current,
    "TIMESYNC": _timesync,
}


def handle(v: VehicleState, out: Outbox, msg: MAVLinkMessage, now_wall_s: float) -> None:
    """Act on one message from a client; never raises."""
    v.now_wall_s = now_wall_s
    if v.silenced:
        return
    handler = DISPATCH.get(msg.get_type())
    if handler is None:
        return
    try:
        handler(v, out, msg)
    except Exception:  # a bug or an input nobody foresaw must not take the world down
        log.exception("vehicle %d: error handling %s", v.k, msg.get_type())
        out.event_limited("error", f"internal error handling {msg.get_type()}")
