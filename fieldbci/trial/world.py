"""The parts of the world that live in the trial process: truth recording and the radio.

`TruthRecorder` is the shim's per-step hook: it keeps the newest `SwarmState` (the clock
the controllers pace themselves on, and the positions the radio needs) and logs ground
truth on /uav{k}/truth at TRUTH_HZ. It runs on the shim's thread; `FlightLog` is safe to
feed from several threads.

`RadioWorld` is the master-to-follower link of the paper (fieldbci.radio.link): each
broadcast is drawn per follower from the true distance, logged on /radio, and, if
delivered, handed to the follower `delay_s` later in sim time. A follower only ever sees
what `newest()` returns.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.loader import Mission
from fieldbci.radio.link import transmit

TRUTH_HZ = 50
TRUTH_PERIOD_NS = 1_000_000_000 // TRUTH_HZ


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
            self._next_truth_ns = t - t % TRUTH_PERIOD_NS + TRUTH_PERIOD_NS

    def true_positions_ned_m(self) -> NDArray[np.float64] | None:
        st = self.state
        return None if st is None else np.asarray(st.pos_ned_m, dtype=np.float64)

    def true_yaw_rad(self, k: int) -> float:
        st = self.state
        return 0.0 if st is None else float(st.rpy_rad[k][2])


class RadioWorld:
    """Broadcasts from the master (vehicle 0) to each follower through the link model."""

    def __init__(self, mission: Mission, truth: TruthRecorder, flight_log: Any | None, seed: int) -> None:
        self.mission = mission
        self.truth = truth
        self.log = flight_log
        self.rng = np.random.default_rng([seed, 0x7AD10])
        n = mission.n_followers
        self._pending: list[list[tuple[int, int, MasterBroadcast]]] = [[] for _ in range(n)]
        self._order = itertools.count()
        self._newest: list[MasterBroadcast | None] = [None] * n
        self._lock = threading.Lock()
        self.sent = 0
        self.delivered = 0

    def broadcast(self, t_ns: int, message: MasterBroadcast) -> None:
        pos = self.truth.true_positions_ned_m()
        if pos is None:
            return
        d = np.linalg.norm(pos[1:] - pos[0], axis=1)
        tx = transmit(d, self.mission.radio, self.rng)
        with self._lock:
            for i in range(len(d)):
                ok = bool(tx.delivered[i])
                self.sent += 1
                if ok:
                    self.delivered += 1
                    arrive = t_ns + int(round(float(tx.delay_s[i]) * 1e9))
                    heapq.heappush(self._pending[i], (arrive, next(self._order), message))
                if self.log is not None:
                    self.log.radio(t_ns, 0, i + 1, distance_m=float(d[i]), sinr_db=float(tx.sinr_db[i]),
                                   delivered=ok, delay_s=float(tx.delay_s[i]) if ok else 0.0,
                                   bits=int(tx.bits), energy_j=float(tx.energy_j[i]))

    def newest(self, follower_index: int, t_ns: int) -> MasterBroadcast | None:
        """The newest broadcast delivered to follower `follower_index` by sim time `t_ns`."""
        with self._lock:
            q = self._pending[follower_index]
            while q and q[0][0] <= t_ns:
                _, _, msg = heapq.heappop(q)
                cur = self._newest[follower_index]
                if cur is None or msg.t_sent_ns > cur.t_sent_ns:
                    self._newest[follower_index] = msg
            return self._newest[follower_index]

    @property
    def delivery_ratio(self) -> float:
        return self.delivered / self.sent if self.sent else float("nan")
