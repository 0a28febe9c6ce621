"""What a handler may do besides changing the state: send MAVLink, report events, command the flight controller.

Every handler gets an `Outbox` (and the `VehicleState`); it never sees the socket, the server
or another handler's internals. A silenced vehicle (its radio died) sends nothing; events and
the flight controller still work.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.shim import telemetry
from fieldbci.shim.codec import MavCodec, MAVLinkMessage
from fieldbci.shim.state import FlightControllerLike, VehicleState

M = mavlink2
EVENT_REPEAT_WALL_S = 1.0  # the same kind of "ignored input" event at most this often

Sender = Callable[[bytes], None]
EventSink = Callable[[str, str], None]


class Actuator:
    """The flight controller, bound to one vehicle."""

    def __init__(self, controller: FlightControllerLike, k: int) -> None:
        self._ctrl = controller
        self._k = k

    def arm(self) -> None:
        self._ctrl.arm(self._k)

    def disarm(self) -> None:
        self._ctrl.disarm(self._k)

    def set_position(self, pos_ned_m: NDArray[np.float64], yaw_rad: float | None,
                     vel_ff_ned_mps: NDArray[np.float64] | None = None) -> None:
        self._ctrl.set_position(self._k, pos_ned_m, yaw_rad, vel_ff_ned_mps)

    def set_velocity(self, vel_ned_mps: NDArray[np.float64], yaw_rad: float | None) -> None:
        self._ctrl.set_velocity(self._k, vel_ned_mps, yaw_rad)

    def land(self) -> None:
        self._ctrl.land(self._k)


class Outbox:
    """MAVLink out (framed by this vehicle's codec), events, and the flight controller (`fc`)."""

    def __init__(self, state: VehicleState, codec: MavCodec, send: Sender, emit: EventSink,
                 fc: Actuator) -> None:
        self._state = state
        self._codec = codec
        self._send = send
        self._emit = emit
        self.fc = fc
        self.ignored_inputs = 0
        self._last_event_wall: dict[str, float] = {}

    @property
    def mav(self) -> Any:
        """The encoder: `out.mav.<message>_encode(...)` builds a message for `send`."""
        return self._codec.mav

    def send(self, msg: MAVLinkMessage) -> None:
        if not self._state.silenced:
            self._send(self._codec.encode(msg))

    def event(self, kind: str, message: str) -> None:
        if not self._state.dead:  # a dead autopilot (vehicle_crash fault) reports nothing
            self._emit(kind, message)

    def event_limited(self, kind: str, message: str) -> None:
        """An event for ignored input, at most once a second per kind (fuzzing must not flood)."""
        self.ignored_inputs += 1
        last = self._last_event_wall.get(kind, -math.inf)
        now = self._state.now_wall_s
        if now - last >= EVENT_REPEAT_WALL_S:
            self._last_event_wall[kind] = now
            self._emit(kind, message)

    def statustext(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def heartbeat(self) -> None:
        self.send(telemetry.heartbeat(self._state, self.mav))

    def stream(self, msg_id: int) -> bool:
        """Send message `msg_id` describing the vehicle now; False if the shim cannot build it."""
        msg = telemetry.build(self._state, self.mav, msg_id)
        if msg is None:
            return False
        self.send(msg)
        return True
