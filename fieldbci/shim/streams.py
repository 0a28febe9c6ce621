"""The telemetry stream table: which message is due when, in simulation time (SET_MESSAGE_INTERVAL edits it).

Stream rates are in simulation time, as PX4 SITL's are in lockstep: at `--speed 5` a 20 Hz
stream arrives 100 times a wall second, so a controller sees the world at the rate it runs
in. HEARTBEAT alone is on wall time (MAVSDK's connection timeout is wall time), and is not
a stream here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.core.rates import GPS_FIX_HZ
from fieldbci.core.units import NS_PER_S

M = mavlink2

# Default rates in Hz of sim time (about 100 messages per sim second per vehicle).
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: GPS_FIX_HZ,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
}
MAX_RATE_HZ = 400.0  # one per physics step at most; the loop sends at most once per tick
MAX_INTERVAL_US = 100e6  # slower than one per 100 s is refused (and MESSAGE_INTERVAL is int32)


ALIGN = -1  # next_ns after a rate change: the next multiple of the new interval


@dataclass
class Stream:
    msg_id: int
    interval_ns: int  # 0: off
    next_ns: int = 0


def interval_ns_from_hz(rate_hz: float) -> int:
    return 0 if rate_hz <= 0 else int(round(NS_PER_S / min(rate_hz, MAX_RATE_HZ)))


class StreamTable:
    """Which messages are due; SET_MESSAGE_INTERVAL edits it."""

    def __init__(self) -> None:
        self.streams = {mid: Stream(mid, interval_ns_from_hz(hz)) for mid, hz in DEFAULT_RATES_HZ.items()}

    def supports(self, msg_id: int) -> bool:
        return msg_id in self.streams

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAVLink semantics: -1 off, 0 default, >0 the interval in microseconds."""
        s = self.streams.get(msg_id)
        if s is None or not math.isfinite(interval_us) or interval_us > MAX_INTERVAL_US:
            return False
        if interval_us < 0:
            new_ns = 0
        elif interval_us == 0:
            new_ns = interval_ns_from_hz(DEFAULT_RATES_HZ[msg_id])
        else:
            new_ns = max(int(interval_us * 1000), interval_ns_from_hz(MAX_RATE_HZ))
        if new_ns != s.interval_ns:
            # On the new interval's grid of sim time, not from the moment the request came:
            # the request comes on the client's wall clock, the grid stays the same every run.
            s.interval_ns = new_ns
            s.next_ns = ALIGN
        return True

    def interval_us(self, msg_id: int) -> int:
        s = self.streams.get(msg_id)
        return -1 if s is None or s.interval_ns == 0 else s.interval_ns // 1000

    def due(self, t_ns: int) -> list[int]:
        out = []
        for s in self.streams.values():
            if not s.interval_ns:
                continue
            if s.next_ns == ALIGN:
                s.next_ns = -(-t_ns // s.interval_ns) * s.interval_ns  # the first multiple >= t
            if t_ns >= s.next_ns:
                out.append(s.msg_id)
                # On the grid of multiples of the interval; never a burst after a pause.
                s.next_ns = (t_ns // s.interval_ns + 1) * s.interval_ns
        return out
