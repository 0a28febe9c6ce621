"""MAVLink 2 framing for one vehicle, with no transport: bytes in, messages out, and back.

The dialect is chosen explicitly (`pymavlink.dialects.v20.common`), never through
pymavlink's environment-variable dialect selection, so the shim behaves the same whatever
the caller's environment says.
"""

from __future__ import annotations

import logging
import math
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import common as mavlink2

log = logging.getLogger(__name__)

# pymavlink's message classes are generated and untyped; fields are read by name.
MAVLinkMessage: TypeAlias = Any

# Scale factors between SI values and MAVLink's integer fields (only used inside the shim).
E7 = 1e7
MM_PER_M = 1000.0
CM_PER_M = 100.0


INT32_MAX = 2**31 - 1


def _int32(x: float) -> int:
    """Round and saturate to int32; NaN becomes 0 (a field must never break the frame)."""
    if x != x:
        return 0
    return max(-INT32_MAX, min(INT32_MAX, int(round(max(-3e9, min(3e9, x))))))


def lat_e7(deg: float) -> int:
    return _int32(deg * E7)


def mm(m: float) -> int:
    return _int32(m * MM_PER_M)


def cms(mps: float) -> int:
    """Metres per second to int16 cm/s, saturated (MAVLink's velocity fields are int16)."""
    if mps != mps:
        return 0
    return max(-32767, min(32767, int(round(max(-1e6, min(1e6, mps * CM_PER_M))))))


def cdeg_heading(yaw_rad: float) -> int:
    """Heading (rad) to MAVLink's 0..35999 centidegrees."""
    if not math.isfinite(yaw_rad):
        return 65535  # MAVLink's "unknown"
    return int(round(math.degrees(yaw_rad) % 360.0 * 100.0)) % 36000


class MavCodec:
    """Encoder and decoder of one MAVLink endpoint (system `sysid`, component `compid`).

    `encode` packs a message with this endpoint's ids and sequence number. `decode` parses
    one UDP datagram on its own: a truncated frame cannot swallow the next datagram's bytes.
    Bad frames (CRC, length, unknown id) are counted in `bad_frames`, never raised.
    """

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.sysid = sysid
        self.compid = compid
        self.mav = mavlink2.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
        self._rx = mavlink2.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
        self._rx.robust_parsing = True
        self.bad_frames = 0
        self.good_frames = 0

    def encode(self, msg: MAVLinkMessage) -> bytes:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def decode(self, datagram: bytes) -> list[MAVLinkMessage]:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        out: list[MAVLinkMessage] = []
        try:
            msgs = rx.parse_buffer(datagram) or []
        except Exception as exc:  # pymavlink raises assorted errors on hostile input
            log.debug("undecodable datagram: %s", exc)
            self.bad_frames += 1
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
            else:
                self.good_frames += 1
                out.append(m)
        if rx.buf_len() > 0:  # a truncated frame at the end of the datagram
            self.bad_frames += 1
        return out
