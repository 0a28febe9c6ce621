"""Sim-time pacing: ticks land on the sim-time grid, late ticks are skipped and counted."""

from __future__ import annotations

import asyncio

from fieldbci.controllers.clock import ManualClock, Ticker


def test_ticker_follows_sim_time_and_skips_missed_ticks() -> None:
    async def main() -> tuple[list[int], int]:
        clock = ManualClock(speed=100.0, t_ns=0)
        ticker = Ticker(clock, 50_000_000, t0_ns=0)

        async def advance() -> None:
            for _ in range(40):
                await asyncio.sleep(0.001)
                clock.t_ns += 10_000_000
            await asyncio.sleep(0.05)  # let the ticker see 400 ms before the stall
            clock.t_ns += 170_000_000  # a stall: the 450 ms tick comes late, 500 and 550 are skipped
            for _ in range(20):
                await asyncio.sleep(0.001)
                clock.t_ns += 10_000_000

        async with asyncio.timeout(5.0), asyncio.TaskGroup() as tg:
            tg.create_task(advance())
            seen = [await ticker.tick() for _ in range(10)]
        return seen, ticker.missed

    seen, missed = asyncio.run(main())
    assert seen[:8] == [50_000_000 * i for i in range(1, 9)]
    assert seen[8] >= 570_000_000  # after the stall
    assert missed == 2
    assert seen[9] > seen[8]
