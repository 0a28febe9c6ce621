"""The master's broadcast to N followers as message objects, over the one `Channel`.

`BroadcastLinks` is what the headless runner and the SITL trial's radio use: each
`MasterBroadcast` goes out on every follower's link (own fade, own distance, own burst
state), and each follower keeps the newest-sent broadcast that has arrived, as a real
receiver overwriting its last-known master state would. The channel carries an id per
message; the objects wait here while in flight. Safe to call from several threads (the SITL
trial's controllers ask for their newest broadcast from their own tasks).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.schema import Radio
from fieldbci.radio.channel import Channel, Packets, SeedLike


class BroadcastLinks:
    """Master (vehicle 0) to followers 1..N: in-flight broadcasts and each one's newest."""

    def __init__(self, n_followers: int, radio: Radio, seed: SeedLike) -> None:
        self.n_followers = n_followers
        self.channel = Channel(radio, n_followers, seed, payload={"msg_id": ((), np.int64)})
        self.latest: list[MasterBroadcast | None] = [None] * n_followers
        self._msgs: dict[int, MasterBroadcast] = {}
        self._next_id = 0
        self._lock = threading.Lock()
        # Followers that hear nothing (a radio_blackout fault), set by the trial's fault driver.
        self.blackout = np.zeros(n_followers, dtype=bool)
        # Running totals over all links, summed in send order (the channel keeps them per link).
        self.delay_sum_s = 0.0
        self.energy_j = 0.0

    def send(self, msg: MasterBroadcast, distances_m: ArrayLike) -> Packets:
        """Transmit `msg` (sent at `msg.t_sent_ns`) to every follower at the given distances (N,)."""
        with self._lock:
            if self._msgs:  # forget the messages no longer in flight (received or dropped)
                live = set(self.channel.in_flight("msg_id").tolist())
                self._msgs = {m: b for m, b in self._msgs.items() if m in live}
            mid = self._next_id
            self._next_id += 1
            self._msgs[mid] = msg
            dark = self.blackout.copy() if self.blackout.any() else None
            pk = self.channel.send(msg.t_sent_ns, distances_m, payload={"msg_id": mid}, blackout=dark)
            for dt in pk.delay_s[pk.delivered]:
                self.delay_sum_s += float(dt)
            self.energy_j += float(pk.energy_j.sum())
            if not pk.delivered.any():
                del self._msgs[mid]
            return pk

    def deliver(self, t_ns: int) -> None:
        """Hand over everything that has arrived by `t_ns` (newest sent wins)."""
        with self._lock:
            changed = self.channel.release(t_ns)
            if changed.any():
                ids = self.channel.newest["msg_id"]
                for i in np.flatnonzero(changed):
                    self.latest[i] = self._msgs[int(ids[i])]

    def newest(self, follower_index: int, t_ns: int) -> MasterBroadcast | None:
        """The newest broadcast delivered to follower `follower_index` by sim time `t_ns`."""
        self.deliver(t_ns)
        return self.latest[follower_index]

    # Figures over all links since construction.
    @property
    def sent(self) -> int:
        """Link transmissions (a broadcast to N followers counts N)."""
        return int(self.channel.sent.sum())

    @property
    def delivered(self) -> int:
        return int(self.channel.delivered.sum())

    @property
    def delivery_ratio(self) -> float:
        return self.channel.delivery_ratio

    @property
    def mean_delay_s(self) -> float:
        n = self.delivered
        return self.delay_sum_s / n if n else float("nan")


def log_packets(flight_log: Any, t_ns: int, pk: Packets) -> None:
    """One /radio record per link of `pk`: the master (0) to followers 1..N in order."""
    for i in range(len(pk.delivered)):
        ok = bool(pk.delivered[i])
        flight_log.radio(
            t_ns, 0, i + 1, distance_m=float(pk.distance_m[i]), sinr_db=float(pk.sinr_db[i]),
            delivered=ok, delay_s=float(pk.delay_s[i]) if ok else float("nan"), bits=int(pk.bits),
            energy_j=float(pk.energy_j[i]), drop=pk.drop_cause(i),
            burst_bad=None if pk.burst_bad is None else bool(pk.burst_bad[i]),
            extra_delay_s=float(pk.extra_delay_s[i]),
        )
