"""The one radio channel of the world: every master-to-follower link of the POMDP env, the
headless runner and the SITL trial goes through `Channel`.

Per packet, in this order (mission `radio:` section, docs/radio.md):

1. SINR outage and the eq. 8 delay, eq. 9 energy (`fieldbci.radio.link.transmit`): Rayleigh
   fading, lost below the SINR threshold;
2. `extra_loss`: an independent drop with that probability;
3. `burst`: Gilbert-Elliott state of the link, advanced exactly over the sim time since the
   link's previous packet (`fieldbci.radio.burst`), then a drop with the state's probability;
4. delay = eq. 8 + `latency_s` + uniform(-`jitter_s`, +`jitter_s`), never below 0 (netem).

A delivered packet is held in flight and released at its arrival time; each link's receiver
keeps the newest-SENT packet that has arrived (a later-sent one can arrive first under jitter;
the older one is then discarded on arrival). A lost packet still costs its eq. 9 energy.

Links form a batch of any shape (`(N,)` followers, `(E, N)` envs x followers); every method
is vectorised over it. Payloads travel with the packets as named numpy fields declared at
construction (the env's master state; a message id for object messages).

Random numbers: the channel owns its generators, all derived from the caller's `seed` (an int,
a sequence of ints or a `numpy.random.SeedSequence`): the fading draws come from
`default_rng(seed)`, exactly as the paper-link code drew them before, and each new feature
from its own child stream (spawn keys 0 extra loss, 1 burst, 2 jitter), drawn only when that
feature is on. The same seed therefore gives the same packets whichever caller sends them,
and turning a feature on leaves the draws of the others unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from fieldbci.core.units import NS_PER_S
from fieldbci.mission.schema import Radio
from fieldbci.radio.burst import p_bad_after
from fieldbci.radio.link import outage_probability, transmit

SeedLike = int | Sequence[int] | np.random.SeedSequence
RADIO_STREAM = 0x7AD10  # the SITL trial and the POMDP env seed their channel with [seed, RADIO_STREAM]
EMPTY_NS = np.iinfo(np.int64).max  # arrival time of a free in-flight slot
NONE_NS = -1  # sent time of "no packet yet"
DROP_CAUSES = ("outage", "extra_loss", "burst")


def child_seed(seed: SeedLike, key: int) -> np.random.SeedSequence:
    """The child stream `key` of `seed`, the same whoever asks and however often (unlike
    `SeedSequence.spawn`, which counts the children already made)."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, key), pool_size=ss.pool_size)


@dataclass(frozen=True)
class Packets:
    """Fate of the packets of one `Channel.send`, arrays (M,) over the links sent on (in
    C order of the batch)."""

    distance_m: NDArray[np.float64]
    sinr_db: NDArray[np.float64]  # -inf where the SINR is 0
    outage: NDArray[np.bool_]  # SINR below the threshold (eqs. 6-7)
    extra_drop: NDArray[np.bool_]  # dropped by `extra_loss` (where not already an outage)
    burst_drop: NDArray[np.bool_]  # dropped by the burst process (where not already dropped)
    burst_bad: NDArray[np.bool_] | None  # link in the bad state; None without a burst model
    delivered: NDArray[np.bool_]
    tx_delay_s: NDArray[np.float64]  # eq. 8, bits / R (inf where an outage)
    extra_delay_s: NDArray[np.float64]  # latency + jitter drawn for the packet (>= 0)
    delay_s: NDArray[np.float64]  # send to arrival where delivered, inf where lost
    energy_j: NDArray[np.float64]  # eq. 9 transmit energy, lost or not
    bits: int
    blackout_drop: NDArray[np.bool_] | None = None  # the receiver heard nothing (a radio_blackout fault)

    def drop_cause(self, i: int) -> str | None:
        """Why packet `i` was lost (the first cause in channel order), None if delivered."""
        if self.outage[i]:
            return "outage"
        if self.extra_drop[i]:
            return "extra_loss"
        if self.burst_drop[i]:
            return "burst"
        if self.blackout_drop is not None and self.blackout_drop[i]:
            return "blackout"
        return None


class Channel:
    """Master-to-follower links of shape `shape` under `radio`; see the module docstring.

    `payload` declares the fields each packet carries: name -> (trailing shape, dtype).
    After `release`, `has` (shape) says which links have received anything, `newest_sent_ns`
    when that newest packet was sent and `newest[name]` (shape + trailing) its payload.
    Counters per link, since construction (not cleared by `clear`): `sent`, `delivered`,
    `delay_sum_s`, `energy_j`, `expected_outage_sum` (SINR outage probability of each sent
    packet at its distance, for comparing measured loss with eqs. 6-7).
    """

    def __init__(self, radio: Radio, shape: int | tuple[int, ...], seed: SeedLike,
                 payload: Mapping[str, tuple[tuple[int, ...], DTypeLike]] | None = None) -> None:
        self.radio = radio
        self.shape: tuple[int, ...] = (shape,) if isinstance(shape, int) else tuple(shape)
        self._rng = np.random.default_rng(seed)
        self._extra_rng = np.random.default_rng(child_seed(seed, 0))
        self._burst_rng = np.random.default_rng(child_seed(seed, 1))
        self._jitter_rng = np.random.default_rng(child_seed(seed, 2))
        self._spec = dict(payload or {})
        s = self.shape
        # Burst state: when each link last sent (NONE_NS: no state, draw it stationary), and it.
        self._last_ns = np.full(s, NONE_NS, dtype=np.int64)
        self._bad = np.zeros(s, dtype=bool)
        # In flight: K slots per link (grown on demand), free where arrival == EMPTY_NS. Stored
        # flat over the L links (row = link in C order): updates touch only the rows involved.
        n_links, k = int(np.prod(s, dtype=np.int64)), 1
        self._arrive_ns = np.full((n_links, k), EMPTY_NS, dtype=np.int64)
        self._sent_ns = np.full((n_links, k), NONE_NS, dtype=np.int64)
        self._fly = {n: np.zeros((n_links, k, *tr), dtype=dt) for n, (tr, dt) in self._spec.items()}
        self._next_arrive_ns = int(EMPTY_NS)  # earliest arrival in flight: `release` is free before it
        self._newest_sent = np.full(n_links, NONE_NS, dtype=np.int64)
        self._newest = {n: np.zeros((n_links, *tr), dtype=dt) for n, (tr, dt) in self._spec.items()}
        # Views of the flat receivers in the batch's shape (updated in place by `release`).
        self.newest_sent_ns = self._newest_sent.reshape(s)
        self.newest = {n: a.reshape(*s, *a.shape[1:]) for n, a in self._newest.items()}
        self.sent = np.zeros(s, dtype=np.int64)
        self.delivered = np.zeros(s, dtype=np.int64)
        self.delay_sum_s = np.zeros(s)
        self.energy_j = np.zeros(s)
        self.expected_outage_sum = np.zeros(s)
        self._all_rows = np.arange(n_links)
        # Flat views of the per-link state, indexed by link row in `send`.
        self._flat = {k: getattr(self, k).reshape(-1) for k in
                      ("_last_ns", "_bad", "sent", "delivered", "delay_sum_s", "energy_j", "expected_outage_sum")}

    # ------------------------------------------------------------------ sending
    def send(self, t_ns: ArrayLike, distance_m: ArrayLike, where: ArrayLike | None = None,
             payload: Mapping[str, ArrayLike] | None = None, blackout: ArrayLike | None = None) -> Packets:
        """Send one packet on every link in `where` (bool, broadcast to `shape`; None: all).

        `t_ns` (int, broadcast to `shape`) is the send time; `distance_m` and each payload
        field are given for the selected links only, (M,) and (M, *trailing) in C order (or
        anything broadcasting to that). `blackout` (bool, (M,)): links whose receiver hears
        nothing (a scripted fault); their packets are lost after every draw was made, so the
        other links see the same numbers with or without it. Returns the packets' fates.
        """
        payload = payload or {}
        missing = sorted(set(self._spec) - set(payload))
        if missing:
            raise ValueError(f"Channel.send: payload fields missing: {missing}")
        if where is None:  # every link (the SITL world, the headless runner): no masks to apply
            rows = self._all_rows
            t = np.broadcast_to(np.asarray(t_ns, dtype=np.int64), self.shape).ravel()
        else:
            sel = np.broadcast_to(np.asarray(where, dtype=bool), self.shape).ravel()
            rows = np.flatnonzero(sel)
            t = np.broadcast_to(np.asarray(t_ns, dtype=np.int64), self.shape).ravel()[rows]
        m = len(rows)
        f = self._flat
        d = np.broadcast_to(np.asarray(distance_m, dtype=np.float64).ravel(), (m,))
        r = self.radio
        tx = transmit(d, r, self._rng)  # the paper's link, the draws of the code before this channel
        outage = ~tx.delivered
        extra = np.zeros(m, dtype=bool)
        if r.extra_loss > 0.0:
            extra = (self._extra_rng.random(m) < r.extra_loss) & ~outage
        burst_drop = np.zeros(m, dtype=bool)
        bad: NDArray[np.bool_] | None = None
        if r.burst is not None:
            u = self._burst_rng.random((2, m))
            last = f["_last_ns"][rows]
            prev = np.where(last == NONE_NS, np.nan, f["_bad"][rows].astype(np.float64))
            bad = u[0] < p_bad_after(r.burst, prev, (t - last) / NS_PER_S)
            p_drop = np.where(bad, r.burst.bad_loss, r.burst.good_loss)
            burst_drop = (u[1] < p_drop) & ~outage & ~extra
            f["_bad"][rows] = bad
            f["_last_ns"][rows] = t
        extra_delay = np.full(m, r.latency_s)
        if r.jitter_s > 0.0:
            extra_delay = np.maximum(0.0, r.latency_s + r.jitter_s * self._jitter_rng.uniform(-1.0, 1.0, m))
        ok = tx.delivered & ~extra & ~burst_drop
        dark = None
        if blackout is not None:
            dark = np.broadcast_to(np.asarray(blackout, dtype=bool), (m,)) & ok
            ok = ok & ~dark
        delay = np.where(ok, tx.delay_s + extra_delay, np.inf)
        f["sent"][rows] += 1
        f["delivered"][rows] += ok
        f["delay_sum_s"][rows] += np.where(ok, delay, 0.0)
        f["energy_j"][rows] += tx.energy_j
        f["expected_outage_sum"][rows] += outage_probability(d, r)
        self._hold(rows, ok, t, delay, payload)
        return Packets(d, tx.sinr_db, outage, extra, burst_drop, bad, ok, tx.delay_s, extra_delay,
                       delay, tx.energy_j, tx.bits, dark)

    def _hold(self, sent_rows: NDArray[np.intp], ok: NDArray[np.bool_], t: NDArray[np.int64],
              delay_s: NDArray[np.float64], payload: Mapping[str, ArrayLike]) -> None:
        """Put the delivered packets in a free in-flight slot of their link."""
        if not ok.any():
            return
        rows = sent_rows[ok]  # the links of the delivered packets
        free = self._arrive_ns[rows] == EMPTY_NS
        while not free.any(axis=-1).all():
            self._grow()
            free = self._arrive_ns[rows] == EMPTY_NS
        slot = np.argmax(free, axis=-1)
        arrive = t[ok] + np.round(delay_s[ok] * NS_PER_S).astype(np.int64)
        self._arrive_ns[rows, slot] = arrive
        self._next_arrive_ns = min(self._next_arrive_ns, int(arrive.min()))
        self._sent_ns[rows, slot] = t[ok]
        m = len(ok)
        for name, (tr, _) in self._spec.items():
            v = np.broadcast_to(np.asarray(payload[name]), (m, *tr))
            self._fly[name][rows, slot] = v[ok]

    def _grow(self) -> None:
        """Double the in-flight slots per link (long latency or jitter at a high rate)."""
        self._arrive_ns = np.concatenate([self._arrive_ns, np.full_like(self._arrive_ns, EMPTY_NS)], axis=1)
        self._sent_ns = np.concatenate([self._sent_ns, np.full_like(self._sent_ns, NONE_NS)], axis=1)
        for name, arr in self._fly.items():
            self._fly[name] = np.concatenate([arr, np.zeros_like(arr)], axis=1)

    @property
    def slots_per_link(self) -> int:
        """In-flight capacity per link now (it grows as needed)."""
        return int(self._arrive_ns.shape[1])

    # ------------------------------------------------------------------ receiving
    def release(self, t_ns: ArrayLike) -> NDArray[np.bool_]:
        """Deliver every packet that has arrived by `t_ns` (broadcast to `shape`); each link keeps
        the newest-sent of what it has (older arrivals are discarded). Returns where the newest
        packet changed (shape)."""
        if isinstance(t_ns, int | np.integer):
            t_latest = int(t_ns)
        else:
            t_arr = np.asarray(t_ns, dtype=np.int64)
            t_latest = int(t_arr.max(initial=NONE_NS))
        if t_latest < self._next_arrive_ns:  # nothing due yet (most calls)
            return np.zeros(self.shape, dtype=bool)
        t_arr = np.asarray(t_ns, dtype=np.int64)
        t = np.broadcast_to(t_arr, self.shape).ravel()
        changed = np.zeros(len(t), dtype=bool)
        arrived = self._arrive_ns <= t[:, None]
        rows = np.flatnonzero(arrived.any(axis=1))
        if len(rows):
            arr = arrived[rows]
            cand = np.where(arr, self._sent_ns[rows], NONE_NS)
            best = np.argmax(cand, axis=1)
            best_sent = cand[np.arange(len(rows)), best]
            newer = best_sent > self._newest_sent[rows]
            up, col = rows[newer], best[newer]
            self._newest_sent[up] = best_sent[newer]
            for name, fly in self._fly.items():
                self._newest[name][up] = fly[up, col]
            changed[up] = True
            self._arrive_ns[rows] = np.where(arr, EMPTY_NS, self._arrive_ns[rows])
            self._sent_ns[rows] = np.where(arr, NONE_NS, self._sent_ns[rows])
        self._next_arrive_ns = int(self._arrive_ns.min())
        return changed.reshape(self.shape)

    @property
    def has(self) -> NDArray[np.bool_]:
        """(shape) the link's receiver has a packet."""
        return self.newest_sent_ns != NONE_NS

    def in_flight(self, name: str) -> NDArray[np.generic]:
        """Payload field `name` of every packet still in flight (any order)."""
        return self._fly[name][self._arrive_ns != EMPTY_NS]

    def clear(self, where: ArrayLike | None = None) -> None:
        """Forget the links in `where` (None: all): in-flight packets, the received newest and
        the burst state (a new episode). The counters keep counting."""
        sel = np.ones(self.shape, dtype=bool) if where is None else np.broadcast_to(np.asarray(where, dtype=bool), self.shape)
        flat = sel.ravel()
        self._arrive_ns[flat] = EMPTY_NS
        self._sent_ns[flat] = NONE_NS
        self._newest_sent[flat] = NONE_NS
        self._next_arrive_ns = int(self._arrive_ns.min())
        self._last_ns[sel] = NONE_NS
        self._bad[sel] = False

    # ------------------------------------------------------------------ figures
    @property
    def delivery_ratio(self) -> float:
        n = int(self.sent.sum())
        return float(self.delivered.sum()) / n if n else float("nan")

    @property
    def mean_delay_s(self) -> float:
        n = int(self.delivered.sum())
        return float(self.delay_sum_s.sum()) / n if n else float("nan")
