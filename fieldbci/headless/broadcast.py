"""The master-to-followers broadcast channel of a headless trial.

Each broadcast goes through `fieldbci.radio.link.transmit` once per follower (its own fade,
its own distance); a delivered copy arrives `delay_s` after it was sent, a lost one never.
Each follower keeps only the newest broadcast that has arrived, as a real receiver
overwriting its last-known master state would.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.schema import Radio
from fieldbci.radio.link import Transmission, transmit


@dataclass(order=True)
class _InFlight:
    arrive_ns: int
    follower: int
    msg: MasterBroadcast = field(compare=False)


class BroadcastChannel:
    """In-flight broadcasts and each follower's newest delivered one."""

    def __init__(self, n_followers: int, radio: Radio, rng: np.random.Generator) -> None:
        self.n_followers = n_followers
        self.radio = radio
        self.rng = rng
        self.latest: list[MasterBroadcast | None] = [None] * n_followers
        self._heap: list[_InFlight] = []
        self.sent = 0  # link transmissions (a broadcast to N followers counts N)
        self.delivered = 0
        self.delay_sum_s = 0.0
        self.energy_j = 0.0

    def send(self, msg: MasterBroadcast, distances_m: NDArray[np.float64]) -> Transmission:
        """Transmit `msg` to every follower at the given distances (N,); returns the draws."""
        tx = transmit(distances_m, self.radio, self.rng)
        for i in range(self.n_followers):
            if tx.delivered[i]:
                arrive = msg.t_sent_ns + int(round(float(tx.delay_s[i]) * 1e9))
                heapq.heappush(self._heap, _InFlight(arrive, i, msg))
                self.delivered += 1
                self.delay_sum_s += float(tx.delay_s[i])
        self.sent += self.n_followers
        self.energy_j += float(tx.energy_j.sum())
        return tx

    def deliver(self, t_ns: int) -> None:
        """Hand over everything that has arrived by `t_ns` (newest sent wins)."""
        heap = self._heap
        while heap and heap[0].arrive_ns <= t_ns:
            item = heapq.heappop(heap)
            cur = self.latest[item.follower]
            if cur is None or item.msg.t_sent_ns > cur.t_sent_ns:
                self.latest[item.follower] = item.msg

    @property
    def delivery_ratio(self) -> float:
        return self.delivered / self.sent if self.sent else float("nan")

    @property
    def mean_delay_s(self) -> float:
        return self.delay_sum_s / self.delivered if self.delivered else float("nan")
