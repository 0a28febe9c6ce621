"""Sim-time pacing for controllers that talk to vehicles over wall-clock MAVLink.

The world's one clock is simulation time (integer ns), advanced by the vehicles' physics,
`speed` times faster than the wall. Controllers step at CONTROL_HZ of *sim* time: they
sleep on the wall clock for the sim time still to go divided by the speed, then look at the
clock again (the physics may run slower than asked for: polling keeps them in step).
A lockstep clock (`controllers.lockstep.Lockstep`) has its own `wait_until`, which lets the
world run to the wanted time and no further: `sleep_until` and `Ticker` then use it.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol

from fieldbci.core.units import ns_to_s


class SimClock(Protocol):
    """Where a controller reads the world's sim time (ns) and the nominal speed factor."""

    @property
    def speed(self) -> float: ...

    def now_ns(self) -> int: ...


class ManualClock:
    """A clock set by hand; for tests of pacing logic and as a stand-in before a world runs."""

    def __init__(self, speed: float = 1.0, t_ns: int = 0) -> None:
        self._speed = speed
        self.t_ns = t_ns

    @property
    def speed(self) -> float:
        return self._speed

    def now_ns(self) -> int:
        return self.t_ns


MIN_POLL_S = 0.0005
MAX_POLL_S = 0.05


async def sleep_until(clock: SimClock, t_ns: int) -> int:
    """Wait (cancellable; callers bound it with `asyncio.timeout`) until sim time >= `t_ns`.

    Returns the sim time seen on waking (ns).
    """
    wait_until = getattr(clock, "wait_until", None)
    if wait_until is not None:  # lockstep: the world waits for us, no polling
        return int(await wait_until(t_ns))
    while True:
        now = clock.now_ns()
        if now >= t_ns:
            return now
        wall_s = ns_to_s(t_ns - now) / max(clock.speed, 1e-3)
        await asyncio.sleep(min(max(wall_s, MIN_POLL_S), MAX_POLL_S))


class Ticker:
    """Fixed-rate steps in sim time: `await tick()` returns at t0 + k * period, k = 1, 2, ...

    A step that comes late (the loop was busy) is not repeated: the next tick is the first
    one still in the future, and `missed` counts the ticks skipped.
    """

    def __init__(self, clock: SimClock, period_ns: int, t0_ns: int | None = None) -> None:
        if period_ns <= 0:
            raise ValueError("period_ns must be > 0")
        self.clock = clock
        self.period_ns = period_ns
        self.next_ns = (clock.now_ns() if t0_ns is None else t0_ns) + period_ns
        self.missed = 0

    async def tick(self) -> int:
        now = await sleep_until(self.clock, self.next_ns)
        behind = (now - self.next_ns) // self.period_ns
        if behind > 0:
            self.missed += int(behind)
            self.next_ns += int(behind) * self.period_ns
        self.next_ns += self.period_ns
        return now


def wall_s() -> float:
    """Monotonic wall time (s): MAVLink links time out on it, whatever the sim speed."""
    return time.monotonic()
