"""The lockstep clock: the world advances sim time only as far as the controllers have kept up.

PX4 SITL's lockstep makes the simulator wait for the autopilot each step, so a slow machine
gives a slower run, never a different one. Here the world (the shim's `SitlServer`, in a
child process or a thread) waits for the trial's controllers, which talk to it over real
MAVLink/UDP through MAVSDK; only the grant of sim time travels on a side channel (the
vehicles' pipe, or a call in the same process), with the number of changed setpoints sent
to each vehicle so far: the world steps on only once they have all arrived (a datagram can
be later than the grant).

The rule. Every task that acts on the world is a *participant*. A participant is either
busy (the world must hold: it is computing, or awaiting a MAVLink answer on wall time),
waiting for a sim time `t` (the world may run up to `t`), or waiting on the other
controllers (a stage barrier: it does not hold the world, up to its sim-time deadline).
The world may run to the smallest of those times; when nothing bounds it (every
participant waits on the others, or none is left between stages) it holds.

"Up to t" includes the vehicles' telemetry of t: the world reports each tick over the side
channel after its datagrams left, and each vehicle ends its tick with an ATTITUDE whose
time_boot_ms is the tick's sim time; the clock reads t (`now_ns`) only once every live
vehicle's ATTITUDE of t has come through MAVSDK (its callbacks run in order, so everything
the vehicle sent before it is in the snapshot too). Waiters of one time wake in the order
they joined (the master first), each runs its step up to its first await with the world
held, so the same seed flies the same trial. A vehicle whose telemetry does not come within
`stale_wall_s` of wall time is *stale*: the clock stops waiting for it and `is_stale(k)`
says so (the controllers then report it lost).

MAVSDK's own timing (heartbeats, command retries and timeouts) stays on wall time.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

BUSY = -1  # a participant's bound that holds the world where it is
STALE_WALL_S = 2.0  # a vehicle's telemetry this late (wall) is stale: the clock stops waiting for it
MONITOR_PERIOD_S = 0.05


@dataclass
class _Participant:
    seq: int
    until_ns: int | None = BUSY  # None: no bound (waits on the others)
    target_ns: int | None = None  # waiting for this sim time
    waiting_event: asyncio.Event | None = None
    event_fired = False  # woken by `hold_event_waiters` (not by its deadline)
    wake: asyncio.Future[None] | None = field(default=None, repr=False)


class Lockstep:
    """The sim clock of a lockstep trial (a `controllers.clock.SimClock` with `wait_until`).

    `grant(t_ns, setpoints)` is how the world is told how far it may run (called on the event
    loop's thread, whenever the bound changes), with `setpoints()`: the setpoint changes sent
    to each vehicle so far (`VehicleLink.setpoint_changes`), which the world waits for.
    `on_world(t_ns)` (the world's tick reached t) and `on_marker(k, t_ns)` (vehicle k's
    end-of-tick ATTITUDE came through MAVSDK) may be called from any thread.
    """

    def __init__(self, n_vehicles: int, speed: float, grant: Callable[[int, list[int]], None],
                 setpoints: Callable[[], list[int]] | None = None, stale_wall_s: float = STALE_WALL_S) -> None:
        self._speed = speed
        self._grant = grant
        self._setpoints = setpoints or (lambda: [0] * n_vehicles)
        self.stale_wall_s = stale_wall_s
        self._lock = threading.Lock()
        self._world_ns = 0
        self._marker_ns = [-1] * n_vehicles
        # Wall time since which the world is ahead of vehicle k's telemetry, and of its last mark.
        self._ahead_since = [math.inf] * n_vehicles
        self._marker_wall = [0.0] * n_vehicles
        self._stale: set[int] = set()
        self._ready_ns = -1
        self._next_wake_ns: float = math.inf  # earliest target of a waiter (thread-shared)
        self._wake_pending = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._parts: dict[asyncio.Task[object], _Participant] = {}
        self._seq = itertools.count()
        self._sent: tuple[int, list[int]] | None = None
        self._monitor: asyncio.Task[None] | None = None
        self.waits = 0  # times a participant waited for sim time

    # ---- SimClock ------------------------------------------------------------------------
    @property
    def speed(self) -> float:
        """The nominal speed (an upper bound in lockstep; `math.inf` for --speed max)."""
        return self._speed

    def now_ns(self) -> int:
        """Sim time up to which the world and every live vehicle's telemetry are in."""
        return max(self._ready_ns, 0)

    def is_stale(self, k: int) -> bool:
        return k in self._stale

    # ---- the world's side (any thread) -----------------------------------------------------
    def on_world(self, t_ns: int) -> None:
        now = time.monotonic()
        with self._lock:
            self._world_ns = int(t_ns)
            for k, t in enumerate(self._marker_ns):
                if t < t_ns and self._ahead_since[k] == math.inf:
                    self._ahead_since[k] = now
            self._update_ready()

    def on_marker(self, k: int, t_ns: int) -> None:
        now = time.monotonic()
        with self._lock:
            if t_ns > self._marker_ns[k]:
                self._marker_ns[k] = int(t_ns)
                self._marker_wall[k] = now
                if t_ns >= self._world_ns:
                    self._ahead_since[k] = math.inf
                self._update_ready()

    def _update_ready(self) -> None:
        """With the lock held: the new ready time; wake the loop if a waiter is due."""
        live = [t for k, t in enumerate(self._marker_ns) if k not in self._stale]
        ready = min(self._world_ns, min(live)) if live else self._world_ns
        if ready <= self._ready_ns:
            return
        self._ready_ns = ready
        if ready >= self._next_wake_ns and not self._wake_pending and self._loop is not None:
            self._wake_pending = True
            try:
                self._loop.call_soon_threadsafe(self._on_ready)
            except RuntimeError:  # the loop closed: the trial is over
                self._wake_pending = False

    # ---- participants (event loop) --------------------------------------------------------
    def start(self) -> None:
        """Bind to the running loop and start the stale-telemetry monitor; the world holds."""
        self._loop = asyncio.get_running_loop()
        self._monitor = self._loop.create_task(self._watch_stale(), name="lockstep-monitor")
        self._regrant()

    async def stop(self) -> None:
        if self._monitor is not None:
            self._monitor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._monitor
            self._monitor = None

    def join(self, task: asyncio.Task[object] | None = None) -> None:
        """Make `task` (default: the current one) a participant, busy; it leaves when it ends.

        Join tasks you create before awaiting them (the creator is busy then, so the world
        cannot move in between).
        """
        t = task if task is not None else asyncio.current_task()
        if t is None or t in self._parts:
            return
        self._parts[t] = _Participant(next(self._seq))
        t.add_done_callback(self._leave)
        self._regrant()

    def _leave(self, task: asyncio.Task[object]) -> None:
        p = self._parts.pop(task, None)
        if p is not None and p.wake is not None and not p.wake.done():
            p.wake.cancel()
        self._regrant()

    def _me(self) -> _Participant:
        t = asyncio.current_task()
        assert t is not None
        if t not in self._parts:
            self.join(t)
        return self._parts[t]

    async def wait_until(self, t_ns: int) -> int:
        """Let the world run to sim time `t_ns` and wait until it is there; busy again after.

        Returns the sim time seen on waking (>= `t_ns`).
        """
        p = self._me()
        if self.now_ns() >= t_ns:
            return self.now_ns()
        assert self._loop is not None, "Lockstep.start() first"
        self.waits += 1
        await self._park(p, int(t_ns), int(t_ns))
        return self.now_ns()

    async def wait_event(self, event: asyncio.Event, deadline_ns: int | None) -> bool:
        """Wait for `event` (set by another participant) without holding the world, at most
        until sim time `deadline_ns`; True if the event came. Whoever sets the event calls
        `hold_event_waiters()` first: that wakes the waiters and makes them busy at once.
        """
        p = self._me()
        if event.is_set():
            return True
        assert self._loop is not None, "Lockstep.start() first"
        p.waiting_event = event
        p.event_fired = False
        try:
            await self._park(p, deadline_ns, deadline_ns)
        finally:
            p.waiting_event = None
        # Not `event.is_set()`: another waiter woken with this one may have cleared it already.
        return p.event_fired

    async def _park(self, p: _Participant, target_ns: int | None, until_ns: int | None) -> None:
        """Let the world run to `until_ns` (None: unbounded by `p`) and sleep until `p` is woken
        (at `target_ns`, or by an event); busy again after."""
        assert self._loop is not None
        p.target_ns, p.until_ns = target_ns, until_ns
        p.wake = self._loop.create_future()
        self._set_next_wake()
        self._regrant()
        # The world may already be there (its thread can report between the grant and here):
        # wake through the loop, never inline, so this task cannot run before those that
        # joined earlier and wait for the same time.
        self._loop.call_soon(self._on_ready)
        try:
            await p.wake
        finally:
            p.target_ns, p.wake = None, None
            p.until_ns = BUSY
            self._set_next_wake()
            self._regrant()

    @contextlib.asynccontextmanager
    async def released(self) -> AsyncIterator[None]:
        """While inside, the current task does not bound the world (it awaits tasks it started,
        which join themselves); busy again on leaving."""
        p = self._me()
        p.until_ns = None
        self._regrant()
        try:
            yield
        finally:
            p.until_ns = BUSY
            self._regrant()

    def hold_event_waiters(self) -> None:
        """Make every participant waiting on an event busy and wake it (call right before
        setting the event: the one who sets it is busy, so the world cannot move in between)."""
        woken = False
        for p in sorted(self._parts.values(), key=lambda q: q.seq):
            if p.waiting_event is not None and p.wake is not None and not p.wake.done():
                p.until_ns = BUSY
                p.event_fired = True
                p.wake.set_result(None)
                woken = True
        if woken:
            self._regrant()

    # ---- internals ---------------------------------------------------------------------------
    def _set_next_wake(self) -> None:
        targets = [p.target_ns for p in self._parts.values() if p.target_ns is not None and p.wake is not None]
        with self._lock:
            self._next_wake_ns = min(targets) if targets else math.inf

    def _on_ready(self) -> None:
        with self._lock:
            self._wake_pending = False
            ready = self._ready_ns
        due = sorted((p for p in self._parts.values()
                      if p.wake is not None and p.target_ns is not None and p.target_ns <= ready),
                     key=lambda p: (p.target_ns, p.seq))
        for p in due:
            # Busy before anyone runs: the world holds until each has had its step.
            p.until_ns = BUSY
            assert p.wake is not None
            if not p.wake.done():
                p.wake.set_result(None)
        if due:
            self._regrant()

    def _bound_ns(self) -> int:
        bounds = [p.until_ns for p in self._parts.values() if p.until_ns is not None]
        return min(bounds) if bounds else BUSY  # nothing bounds it: hold

    def _regrant(self) -> None:
        g = (self._bound_ns(), self._setpoints())
        if g == self._sent:
            return
        if g[0] == BUSY and self._sent is not None and self._held_by(self._sent[0]):
            # The world holds already (it never steps a tick that starts at or after its
            # grant): telling it so would cost a message and a wake-up of its loop for
            # nothing, once per controller per step. The setpoint counts go with the next grant.
            return
        self._sent = g
        self._grant(*g)

    def _held_by(self, granted_ns: int) -> bool:
        """Whether a world last granted `granted_ns` is held now whatever it is told next."""
        return granted_ns == BUSY or self._world_ns >= granted_ns

    async def _watch_stale(self) -> None:
        """Mark a vehicle stale once the world is ahead of its telemetry and its telemetry has
        not moved for `stale_wall_s` of wall time."""
        while True:
            await asyncio.sleep(MONITOR_PERIOD_S)
            now = time.monotonic()
            with self._lock:
                for k in range(len(self._marker_ns)):
                    if k in self._stale or self._ahead_since[k] == math.inf:
                        continue
                    quiet_s = now - max(self._ahead_since[k], self._marker_wall[k])
                    if quiet_s > self.stale_wall_s:
                        log.warning("lockstep: vehicle %d: no telemetry for %.1f s (wall) while the world "
                                    "went on: stale", k, quiet_s)
                        self._stale.add(k)
                        self._update_ready()
