"""Sim-time pacing: ticks land on the sim-time grid, late ticks are skipped and counted."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from fieldbci.controllers.clock import ManualClock, Ticker


async def _until(cond: Callable[[], bool]) -> None:
    """Yield to the loop until `cond()` holds (the caller bounds it with a timeout)."""
    while not cond():  # noqa: ASYNC110 - the Ticker polls its clock: there is no event to await
        await asyncio.sleep(0)


def test_ticker_follows_sim_time_and_skips_missed_ticks() -> None:
    async def main() -> tuple[list[int], int]:
        clock = ManualClock(speed=100.0, t_ns=0)
        ticker = Ticker(clock, 50_000_000, t0_ns=0)
        seen: list[int] = []

        async def collect() -> None:
            while len(seen) < 10:
                seen.append(await ticker.tick())

        async def advance() -> None:
            # The world moves in 10 ms steps; each step waits until the ticker has seen it.
            step = 0
            while len(seen) < 10:
                clock.t_ns += 170_000_000 if step == 40 else 10_000_000  # a stall: 450 late, 500, 550 skipped
                step += 1
                await _until(lambda: ticker.next_ns > clock.t_ns or len(seen) >= 10)

        async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
            tg.create_task(collect())
            tg.create_task(advance())
        return seen, ticker.missed

    seen, missed = asyncio.run(main())
    assert seen[:8] == [50_000_000 * i for i in range(1, 9)]
    assert seen[8] == 570_000_000  # after the stall, at the sim time it woke to
    assert missed == 2
    assert seen[9] == 600_000_000  # back on the grid
