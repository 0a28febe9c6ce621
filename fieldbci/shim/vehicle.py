"""One PX4-like vehicle, assembled: its state, its codec and outbox, and the three ways time reaches it.

`Vehicle` owns no behaviour. Input goes to the `receiver`; the server calls `wall_tick`
(failsafes on wall time, mission-transfer retries) and `sim_tick` (sim-time failsafes,
navigation, telemetry streams) and refreshes the truth with `update_from_world`. What each
part does lives in its module (`commander`, `navigator`, `failsafe`, ...), on `state`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from fieldbci.mission import Mission
from fieldbci.shim import commander, failsafe, mission_transfer, navigator, receiver
from fieldbci.shim.codec import MavCodec, MAVLinkMessage
from fieldbci.shim.outbox import Actuator, EventSink, Outbox, Sender
from fieldbci.shim.sensors import NavEstimate
from fieldbci.shim.state import FlightControllerLike, VehicleState

M = mavlink2
_LAST = (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_ATTITUDE)  # in this order, at the end of a tick


class Vehicle:
    """Vehicle k of a mission: system id k + 1, component 1."""

    def __init__(self, mission: Mission, k: int, controller: FlightControllerLike,
                 ground_ned_m: NDArray[np.float64], *, send: Sender, emit: EventSink,
                 rng: np.random.Generator, est: NavEstimate | None = None) -> None:
        """`est`: the swarm's shared estimate errors (row k is this vehicle's); the server steps it."""
        self.codec = MavCodec(k + 1, 1)
        self.state = VehicleState(mission, k, ground_ned_m,
                                  est if est is not None else NavEstimate(k + 1, mission.sensors, rng))
        self.out = Outbox(self.state, self.codec, send, emit, Actuator(controller, k))

    def handle(self, msg: MAVLinkMessage, now_wall_s: float) -> None:
        """One message from a client (never raises)."""
        receiver.handle(self.state, self.out, msg, now_wall_s)

    def wall_tick(self, now_wall_s: float) -> None:
        """The jobs judged on wall time."""
        self.state.now_wall_s = now_wall_s
        failsafe.check_wall(self.state, self.out)
        mission_transfer.retry(self.state, self.out)

    def sim_tick(self, marker: bool = False) -> None:
        """One navigation tick after the truth was refreshed: failsafes, navigator, due streams.

        The attitude messages go last in the tick (their time_boot_ms is the tick's sim time),
        so a client that has the tick's ATTITUDE has everything the tick sent before it. With
        `marker` (lockstep) ATTITUDE is sent every tick, due or not: the lockstep clients'
        "telemetry of this tick is complete" mark.
        """
        s, out = self.state, self.out
        failsafe.check_sim(s, out)
        commander.apply_request(s, out, navigator.tick(s, out))
        due = s.streams.due(s.t_ns)
        for msg_id in due:
            if msg_id not in _LAST:
                out.stream(msg_id)
        for msg_id in _LAST:
            if msg_id in due or (marker and msg_id == M.MAVLINK_MSG_ID_ATTITUDE):
                out.stream(msg_id)

    def silence(self, silent: bool) -> None:
        """Stop answering (its radio died) or start again; physics and autopilot go on."""
        self.state.silenced = silent
        self.out.event("radio", "vehicle silenced" if silent else "vehicle answering again")
