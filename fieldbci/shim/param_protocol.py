"""The vehicle side of the parameter protocol: PARAM_REQUEST_LIST / _READ, PARAM_SET -> PARAM_VALUE."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim.codec import MAVLinkMessage
from fieldbci.shim.outbox import Outbox
from fieldbci.shim.state import VehicleState

M = mavlink2


def send_param(v: VehicleState, out: Outbox, name: str) -> None:
    spec = v.params.spec(name)
    if spec is None:
        return
    out.send(out.mav.param_value_encode(name.encode(), v.params.wire_value(name), spec.mav_type,
                                        len(v.params), v.params.index_of(name)))


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def on_request_list(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    if not v.for_me(msg.target_system, msg.target_component):
        return
    for each in v.params.specs:
        send_param(v, out, each.name)


def on_request_read(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """By index if param_index >= 0, else by name."""
    if not v.for_me(msg.target_system, msg.target_component):
        return
    if msg.param_index >= 0:
        if msg.param_index < len(v.params):
            send_param(v, out, v.params.specs[msg.param_index].name)
        return
    name = _param_name(msg.param_id)
    if v.params.spec(name) is not None:
        send_param(v, out, name)
    else:
        out.event_limited("rejected", f"PARAM_REQUEST_READ of unknown {name!r}")


def on_set(v: VehicleState, out: Outbox, msg: MAVLinkMessage) -> None:
    """PARAM_SET: PX4 always answers with the value now in force (the old one if refused)."""
    if not v.for_me(msg.target_system, msg.target_component):
        return
    name = _param_name(msg.param_id)
    if v.params.spec(name) is None:
        out.event_limited("rejected", f"PARAM_SET of unknown {name!r}")
        return
    value = v.params.from_wire(name, msg.param_value, msg.param_type)
    why = v.params.set(name, value)
    if why is not None:
        out.event("rejected", f"PARAM_SET refused: {why}")
        out.statustext(M.MAV_SEVERITY_WARNING, f"param refused: {name}")
    else:
        out.event("param", f"{name} = {value:g}")
        if name.startswith(("BAT_", "SIM_BAT")):
            v.sync_battery_params()
    send_param(v, out, name)
