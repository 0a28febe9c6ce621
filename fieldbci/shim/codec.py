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
INT16_MAX = 2**15 - 1
UINT16_UNKNOWN = 65535  # MAVLink's "unknown" / "not present" in uint16 fields


def _saturate(x: float, lo: int, hi: int) -> int:
    """Round and saturate to [lo, hi]; NaN becomes 0 (a field must never break the frame)."""
    if x != x:
        return 0
    return max(lo, min(hi, int(round(max(-3e9, min(3e9, x))))))


def lat_e7(deg: float) -> int:
    """Degrees to int32 degE7 (latitude and longitude fields)."""
    return _saturate(deg * E7, -INT32_MAX, INT32_MAX)


def deg_from_e7(value_e7: int) -> float:
    """int32 degE7 back to degrees."""
    return value_e7 / E7


def mm(m: float) -> int:
    """Metres to int32 millimetres."""
    return _saturate(m * MM_PER_M, -INT32_MAX, INT32_MAX)


def cms(mps: float) -> int:
    """Metres per second to int16 cm/s, saturated (MAVLink's velocity fields are int16)."""
    return _saturate(mps * CM_PER_M, -INT16_MAX, INT16_MAX)


def cms_u16(mps: float) -> int:
    """A non-negative speed to uint16 cm/s (GPS_RAW_INT.vel); 65535 is reserved for unknown."""
    return _saturate(mps * CM_PER_M, 0, UINT16_UNKNOWN - 1)


def centi_u16(x: float) -> int:
    """A unitless value x 100 as uint16 (GPS_RAW_INT eph/epv: dilution of precision x 100)."""
    return _saturate(x * 100.0, 0, UINT16_UNKNOWN - 1)


def mv_u16(volts: float) -> int:
    """Volts to uint16 millivolts (SYS_STATUS, BATTERY_STATUS cells); 65535 means unknown."""
    return _saturate(volts * 1000.0, 0, UINT16_UNKNOWN - 1)


def ca_i16(amps: float) -> int:
    """Amperes to int16 centiamperes (-1 means unknown, so the range stays -1..32767)."""
    return _saturate(amps * 100.0, -1, INT16_MAX)


def percent_i8(fraction: float) -> int:
    """A 0..1 fraction to MAVLink's int8 percent (0..100)."""
    return _saturate(fraction * 100.0, 0, 100)


def int32(x: float) -> int:
    """A value already in the field's unit (mAh, ...) as a saturated int32."""
    return _saturate(x, -INT32_MAX, INT32_MAX)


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
