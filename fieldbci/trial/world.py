"""The parts of the world that live in the trial process: truth recording and the radio.

`TruthRecorder` is the shim's per-step hook: it keeps the newest `SwarmState` (the clock
the controllers pace themselves on, and the positions the radio needs) and logs ground
truth on /uav{k}/truth at core.rates.TRUTH_LOG_HZ. It runs on the shim's thread; `FlightLog` is safe to
feed from several threads.

`RadioWorld` is the master-to-follower radio (`fieldbci.radio.broadcast`, the one channel
the headless runner and the POMDP env use too): each broadcast is drawn per follower from
the true distance, logged on /radio, and, if delivered, handed to the follower `delay_s`
later in sim time. A follower only ever sees what `newest()` returns.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.rates import TRUTH_LOG_DT_NS
from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.loader import Mission
from fieldbci.radio.broadcast import BroadcastLinks, log_packets
from fieldbci.radio.channel import RADIO_STREAM


class TruthRecorder:
    """Per-step hook of the vehicles' physics: newest state, sim clock, truth at 50 Hz."""

    def __init__(self, n_vehicles: int, flight_log: Any | None, speed: float) -> None:
        self.n_vehicles = n_vehicles
        self.log = flight_log
        self._speed = speed
        self.state: Any | None = None
        self._t_ns = 0
        self._next_truth_ns = 0
        self.steps = 0

    @property
    def speed(self) -> float:
        return self._speed

    def now_ns(self) -> int:
        return self._t_ns

    def on_step(self, state: Any) -> None:
        self.state = state
        t = int(state.t_ns)
        self._t_ns = t
        self.steps += 1
        if self.log is not None and t >= self._next_truth_ns:
            for k in range(self.n_vehicles):
                self.log.truth(t, k, state)
            self._next_truth_ns = t - t % TRUTH_LOG_DT_NS + TRUTH_LOG_DT_NS

    def true_positions_ned_m(self) -> NDArray[np.float64] | None:
        st = self.state
        return None if st is None else np.asarray(st.pos_ned_m, dtype=np.float64)

    def true_yaw_rad(self, k: int) -> float:
        st = self.state
        return 0.0 if st is None else float(st.rpy_rad[k][2])


class RadioWorld:
    """Broadcasts from the master (vehicle 0) to each follower through the one radio channel."""

    def __init__(self, mission: Mission, truth: TruthRecorder, flight_log: Any | None, seed: int) -> None:
        self.mission = mission
        self.truth = truth
        self.log = flight_log
        # The SITL trial's radio stream (the same numbers as before the channel was shared).
        self.links = BroadcastLinks(mission.n_followers, mission.radio, [seed, RADIO_STREAM])

    def broadcast(self, t_ns: int, message: MasterBroadcast) -> None:
        pos = self.truth.true_positions_ned_m()
        if pos is None:
            return
        d = np.linalg.norm(pos[1:] - pos[0], axis=1)
        pk = self.links.send(message, d)
        if self.log is not None:
            log_packets(self.log, t_ns, pk)

    def newest(self, follower_index: int, t_ns: int) -> MasterBroadcast | None:
        """The newest broadcast delivered to follower `follower_index` by sim time `t_ns`."""
        return self.links.newest(follower_index, t_ns)

    @property
    def sent(self) -> int:
        return self.links.sent

    @property
    def delivered(self) -> int:
        return self.links.delivered

    @property
    def delivery_ratio(self) -> float:
        return self.links.delivery_ratio
