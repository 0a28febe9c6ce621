"""Topics the flight log's writer thread derives from what it writes, for a human watching:
`/slot_error` (each follower's distance from its slot, ground truth, at STATUS_HZ of sim
time), `/link` (the master's broadcasts delivered to each follower over its last `window`
transmissions, at STATUS_HZ) and `/log` (every event and mission phase as a foxglove.Log, the
Foxglove Log panel's schema).

They are what the Foxglove layout shows (docs/foxglove-layout.json): one topic each with a
list over the followers, so the same layout serves every swarm size. Deriving them on the
writer thread keeps them off the trial's hot path.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from fieldbci.core.units import period_ns
from fieldbci.mission.formation import slot_errors_m
from fieldbci.mission.loader import Mission
from fieldbci.telemetry.foxglove import log_entry

LINK_WINDOW = 20  # transmissions per follower the delivery ratio is taken over
STATUS_HZ = 5.0  # /slot_error and /link, sim time

Derived = list[tuple[int, dict[str, Any]]]  # (channel id, message) to write at the same time


class TrialStatus:
    """Accumulates radio outcomes; builds the /slot_error, /link and /log messages.

    `channels`: the flight log's channel id of each topic (it needs /radio, /mission,
    /events, /slot_error, /link and /log)."""

    def __init__(self, mission: Mission, channels: Mapping[str, int], window: int = LINK_WINDOW,
                 status_hz: float = STATUS_HZ) -> None:
        self.n_followers = mission.n_followers
        self.offsets_frd_m = mission.slot_offsets_frd_m()
        self.window = window
        self._radio_ch, self._mission_ch, self._event_ch = (channels[t] for t in ("/radio", "/mission", "/events"))
        self._slot_ch, self._link_ch, self._log_ch = (channels[t] for t in ("/slot_error", "/link", "/log"))
        self._period_ns = period_ns(status_hz)
        self._next_ns = 0
        self._delivered: list[deque[bool]] = [deque(maxlen=window) for _ in range(self.n_followers)]
        self._sinr_db: list[float | None] = [None] * self.n_followers
        self.sent = 0
        self.delivered = 0

    def on_message(self, cid: int, t_ns: int, msg: Mapping[str, Any]) -> Derived:
        """A message just written on channel `cid`: what it adds (a /log entry for a phase or event)."""
        if cid == self._radio_ch:
            self.radio(msg)
        elif cid == self._event_ch:
            who = "trial" if msg["vehicle"] is None else f"uav{msg['vehicle']}"
            return [(self._log_ch, log_entry(t_ns, msg["severity"], who, f"{msg['kind']}: {msg['message']}"))]
        elif cid == self._mission_ch:
            hover = "" if msg["hover_index"] is None else f" {msg['hover_index']}"
            detail = f": {msg['detail']}" if msg["detail"] else ""
            return [(self._log_ch, log_entry(t_ns, "info", "mission", f"{msg['phase']}{hover}{detail}"))]
        return []

    def on_tick(self, t_ns: int, pos_ned_m: Mapping[int, list[float]], yaw_rad: Mapping[int, float]) -> Derived:
        """Truth of every vehicle up to sim time `t_ns` is written: /slot_error and /link when due."""
        if t_ns < self._next_ns:
            return []
        self._next_ns = (t_ns // self._period_ns + 1) * self._period_ns
        err = self.slot_error(pos_ned_m, yaw_rad)
        out: Derived = [] if err is None else [(self._slot_ch, err)]
        out.append((self._link_ch, self.link()))
        return out

    def radio(self, msg: Mapping[str, Any]) -> None:
        """One /radio message (a transmission from the master to one follower)."""
        i = int(msg["receiver"]) - 1
        if int(msg["sender"]) != 0 or not 0 <= i < self.n_followers:
            return
        ok = bool(msg["delivered"])
        self._delivered[i].append(ok)
        self._sinr_db[i] = msg.get("sinr_db")
        self.sent += 1
        self.delivered += ok

    def slot_error(self, pos_ned_m: Mapping[int, list[float]], yaw_rad: Mapping[int, float]) -> dict[str, Any] | None:
        """/slot_error from the newest truth of every vehicle; None until all have some."""
        if any(k not in pos_ned_m for k in range(self.n_followers + 1)):
            return None
        master = np.asarray(pos_ned_m[0], dtype=np.float64)
        followers = np.asarray([pos_ned_m[k] for k in range(1, self.n_followers + 1)], dtype=np.float64)
        err = slot_errors_m(master[None], np.array([yaw_rad.get(0, 0.0)]), followers[None], self.offsets_frd_m)[0]
        return {
            "slot_error_m": [float(e) for e in err],
            "mean_m": float(err.mean()) if len(err) else 0.0,
            "max_m": float(err.max()) if len(err) else 0.0,
        }

    def link(self) -> dict[str, Any]:
        """/link: per follower, the delivered share of its last `window` transmissions (null: none yet)."""
        ratios = [sum(d) / len(d) if d else None for d in self._delivered]
        known = [r for r in ratios if r is not None]
        return {
            "delivery_ratio": ratios,
            "delivery_ratio_mean": sum(known) / len(known) if known else None,
            "delivery_ratio_min": min(known) if known else None,
            "sinr_db": list(self._sinr_db),
            "window": self.window,
            "sent": self.sent,
            "delivered": self.delivered,
        }
