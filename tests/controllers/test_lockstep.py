"""The lockstep clock's rule, with the world's reports made by hand (no world runs here):
the bound it grants, who wakes when and in what order, barriers, stale vehicles."""

from __future__ import annotations

import asyncio

from fieldbci.controllers.lockstep import BUSY, Lockstep

MS = 1_000_000


class Grants:
    """The grants a Lockstep sends, and a way to wait for one."""

    def __init__(self) -> None:
        self.values: list[int] = []
        self.setpoints: list[list[int]] = []
        self._changed = asyncio.Event()

    def __call__(self, t_ns: int, setpoints: list[int]) -> None:
        self.values.append(t_ns)
        self.setpoints.append(setpoints)
        self._changed.set()

    async def until(self, t_ns: int, timeout_s: float = 5.0) -> None:
        async with asyncio.timeout(timeout_s):
            while not self.values or self.values[-1] != t_ns:
                self._changed.clear()
                await self._changed.wait()


def _world(lock: Lockstep, t_ns: int, markers: tuple[int, ...] = (0, 1)) -> None:
    lock.on_world(t_ns)
    for k in markers:
        lock.on_marker(k, t_ns)


def test_world_runs_to_the_smallest_bound_and_waiters_wake_in_join_order() -> None:
    async def main() -> None:
        grants = Grants()
        sent = [3, 7]
        lock = Lockstep(2, 5.0, grants, lambda: list(sent))
        lock.start()
        _world(lock, 0)
        woke: list[tuple[str, int]] = []

        async def part(name: str, targets: list[int]) -> None:
            for t in targets:
                woke.append((name, await lock.wait_until(t)))

        a = asyncio.create_task(part("a", [50 * MS, 100 * MS]))
        b = asyncio.create_task(part("b", [50 * MS]))
        lock.join(a)
        lock.join(b)
        assert grants.values[-1] == BUSY  # joined busy: the world holds
        await grants.until(50 * MS)  # both wait for 50 ms: the world may run exactly there
        assert grants.setpoints[-1] == [3, 7]  # with the setpoints it must have received first
        _world(lock, 25 * MS)
        lock.on_world(50 * MS)
        lock.on_marker(0, 50 * MS)
        assert lock.now_ns() == 25 * MS  # vehicle 1's telemetry of 50 ms is not in yet
        assert not woke
        lock.on_marker(1, 50 * MS)
        await asyncio.wait_for(b, 5.0)
        assert woke == [("a", 50 * MS), ("b", 50 * MS)]  # in join order, each at 50 ms
        await grants.until(100 * MS)  # b left, a waits for 100 ms
        _world(lock, 100 * MS)
        await asyncio.wait_for(a, 5.0)
        assert woke[-1] == ("a", 100 * MS)
        # Nobody is left to bound it: the world holds where it is, at its grant (no hold is
        # sent to a world that holds already: see the next test).
        await lock.stop()

    asyncio.run(main())


def test_a_hold_goes_out_only_to_a_world_that_could_still_run() -> None:
    """A participant turning busy holds the world; a world at its grant holds already, so
    it is not told (that message went out once per controller per step), one below its
    grant is told at once."""

    async def main() -> None:
        grants = Grants()
        lock = Lockstep(1, 5.0, grants, lambda: [0])
        lock.start()
        _world(lock, 0, (0,))
        sent_when_woken: list[int] = []

        async def part() -> None:
            await lock.wait_until(50 * MS)
            sent_when_woken.append(len(grants.values))  # busy now, the world at 50 ms
            await lock.wait_until(100 * MS)

        p = asyncio.create_task(part())
        lock.join(p)
        await grants.until(50 * MS)
        _world(lock, 50 * MS, (0,))
        await grants.until(100 * MS)
        assert grants.values[sent_when_woken[0] - 1] == 50 * MS  # no hold went out at 50 ms
        assert grants.values[-2:] == [50 * MS, 100 * MS]
        _world(lock, 75 * MS, (0,))  # on its way to 100 ms: a new busy participant must stop it
        go = asyncio.Event()
        q = asyncio.create_task(go.wait())
        lock.join(q)
        assert grants.values[-1] == BUSY
        go.set()
        await asyncio.wait_for(q, 5.0)
        await grants.until(100 * MS)  # q left: p's bound again
        _world(lock, 100 * MS, (0,))
        await asyncio.wait_for(p, 5.0)
        assert grants.values[-1] == 100 * MS  # p left too; the world at 100 ms holds by itself
        await lock.stop()

    asyncio.run(main())


def test_barrier_waiters_are_held_by_whoever_completes_the_barrier() -> None:
    async def main() -> None:
        grants = Grants()
        lock = Lockstep(2, 5.0, grants)
        lock.start()
        _world(lock, 0)
        event = asyncio.Event()
        got: list[bool] = []

        async def waiter(ev: asyncio.Event, deadline_ns: int) -> None:
            got.append(await lock.wait_event(ev, deadline_ns))

        async def clearing_waiter() -> None:  # as Fleet.stage does: clear, then wait again if need be
            got.append(await lock.wait_event(event, 1000 * MS))
            event.clear()

        w0 = asyncio.create_task(clearing_waiter())
        lock.join(w0)
        w = asyncio.create_task(waiter(event, 1000 * MS))
        lock.join(w)
        await grants.until(1000 * MS)  # waiting on the others bounds the world only by its deadline
        done = asyncio.Event()

        async def completer() -> None:
            lock.hold_event_waiters()
            assert grants.values[-1] == BUSY  # held before the event is even set
            event.set()
            await done.wait()

        c = asyncio.create_task(completer())
        lock.join(c)
        await asyncio.wait_for(w, 5.0)
        assert got == [True, True]  # the second one too, though the first cleared the event
        done.set()
        await c

        w2 = asyncio.create_task(waiter(asyncio.Event(), 200 * MS))
        lock.join(w2)
        await grants.until(200 * MS)
        _world(lock, 200 * MS)  # the deadline came first
        await asyncio.wait_for(w2, 5.0)
        assert got == [True, True, False]
        await lock.stop()

    asyncio.run(main())


def test_a_vehicle_whose_telemetry_stops_goes_stale_and_stops_holding_the_clock() -> None:
    async def main() -> None:
        grants = Grants()
        lock = Lockstep(2, 5.0, grants, stale_wall_s=0.2)
        lock.start()
        _world(lock, 0)

        async def part() -> int:
            return await lock.wait_until(50 * MS)

        p = asyncio.create_task(part())
        lock.join(p)
        await grants.until(50 * MS)
        _world(lock, 50 * MS, markers=(0,))  # vehicle 1 went silent
        assert lock.now_ns() == 0 and not lock.is_stale(1)
        assert await asyncio.wait_for(p, 5.0) == 50 * MS  # once vehicle 1 is stale (0.2 s wall)
        assert lock.is_stale(1) and not lock.is_stale(0)
        await lock.stop()

    asyncio.run(main())


def test_a_world_that_reports_at_once_still_wakes_waiters_in_join_order() -> None:
    """The world's thread may report t between the last waiter's grant and its wait: the
    last waiter must still run after those that joined before it (the master before its
    followers, or a follower reads the master's previous command)."""

    async def main() -> None:
        lock: Lockstep

        def grant(t_ns: int, setpoints: list[int]) -> None:
            if t_ns > 0:  # a world so fast it is there before the grant call returns
                _world(lock, t_ns)

        lock = Lockstep(2, 5.0, grant)
        lock.start()
        _world(lock, 0)
        ran: list[str] = []

        async def part(name: str) -> None:
            await lock.wait_until(50 * MS)
            ran.append(name)

        tasks = [asyncio.create_task(part(n)) for n in ("master", "follower")]
        for t in tasks:
            lock.join(t)
        await asyncio.wait_for(asyncio.gather(*tasks), 5.0)
        assert ran == ["master", "follower"]
        await lock.stop()

    asyncio.run(main())
