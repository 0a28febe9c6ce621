"""Helpers of the shim tests: a served mission in a thread, MAVSDK systems by id, waits with timeouts."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager, contextmanager
from pathlib import Path
from typing import Any

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.system import System
from mavsdk.component_type import ComponentType

from fieldbci.mission import Mission, load_mission
from fieldbci.shim import SitlServer

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def mission(name: str) -> Mission:
    return load_mission(MISSIONS / name)


@contextmanager
def served(m: Mission, *, speed: float, base_port: int, **kw: Any):  # type: ignore[no-untyped-def]
    srv = SitlServer(m, speed=speed, base_port=base_port, **kw)
    srv.start_in_thread()
    try:
        yield srv
    finally:
        srv.stop()
        srv.join(10.0)


@asynccontextmanager
async def mavsdk_systems(urls: list[str], timeout_s: float = 10.0) -> AsyncIterator[tuple[dict[int, System], dict[int, float]]]:
    """One MAVSDK instance listening on every url; yields ({sysid: System}, {sysid: discovery s})."""
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    t0 = time.monotonic()
    found: dict[int, System] = {}
    found_s: dict[int, float] = {}
    try:
        for url in urls:
            await sdk.add_any_connection(url)
        async with asyncio.timeout(timeout_s):
            while len(found) < len(urls):
                for s in await sdk.get_systems():
                    if await s.has_autopilot():
                        sid = await s.get_system_id()
                        if sid not in found:
                            found[sid] = s
                            found_s[sid] = time.monotonic() - t0
                await asyncio.sleep(0.02)
        yield found, found_s
    finally:
        sdk.destroy()


async def wait_for(pred: Callable[[], Awaitable[bool]], timeout_s: float, poll_s: float = 0.05) -> float:
    """Wall seconds until `pred()` holds; raises TimeoutError after `timeout_s`."""
    t0 = time.monotonic()
    async with asyncio.timeout(timeout_s):
        # MAVSDK's getters (is_mission_finished, flight_mode) have no event to await.
        while not await pred():  # noqa: ASYNC110
            await asyncio.sleep(poll_s)
    return time.monotonic() - t0


async def first(gen: Any, pred: Callable[[Any], bool], timeout_s: float) -> Any:
    """The first item of async generator `gen` that satisfies `pred`, within `timeout_s`."""
    try:
        async with asyncio.timeout(timeout_s):
            async for item in gen:
                if pred(item):
                    return item
    finally:
        await gen.aclose()
    raise AssertionError("stream ended")


def poll_until(pred: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> float:
    """Wall seconds until `pred()` holds (checked from outside the server's thread)."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"condition not met within {timeout_s} s")
        time.sleep(poll_s)
    return time.monotonic() - t0


def events_of(srv: SitlServer, k: int, kind: str) -> list[Any]:
    return [e for e in srv.events if e.k == k and e.kind == kind]


async def wait_mode(tel: Any, mode: int, timeout_s: float) -> float:
    """Poll the latest flight mode (a subscription only reports changes after it starts)."""

    async def is_mode() -> bool:
        return int(await tel.flight_mode()) == int(mode)

    return await wait_for(is_mode, timeout_s)


async def wait_armable(tel: Any, timeout_s: float) -> float:
    async def armable() -> bool:
        return bool((await tel.health()).is_armable)

    return await wait_for(armable, timeout_s)
