"""Ground-station logic without a network: stage barriers, slot errors from telemetry, settle."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fieldbci.controllers.clock import ManualClock
from fieldbci.controllers.fleet import Fleet, NullLog
from fieldbci.controllers.master import SettleMonitor
from fieldbci.controllers.vehicle import TelemetrySnapshot
from fieldbci.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _fleet() -> tuple[Fleet, list[SimpleNamespace]]:
    mission = load_mission(MISSIONS / "tiny.yaml")  # followers: left, right, back; spacing 3 m
    links = [SimpleNamespace(k=k, tel=TelemetrySnapshot()) for k in range(mission.n_vehicles)]
    fleet = Fleet(mission, links, ManualClock(), NullLog(), radio=SimpleNamespace())  # type: ignore[arg-type]
    return fleet, links


def test_slot_errors_come_from_telemetry_in_the_masters_heading_frame() -> None:
    fleet, links = _fleet()
    yaw = math.pi / 2  # heading east: left is north, right is south, back is west
    links[0].tel.pos_ned_m, links[0].tel.yaw_rad = (10.0, 20.0, -10.0), yaw
    links[1].tel.pos_ned_m = (13.0, 20.0, -10.0)  # exactly in the left slot
    links[2].tel.pos_ned_m = (7.0, 20.0, -9.0)  # right slot, 1 m low
    links[3].tel.pos_ned_m = (10.0, 17.0, -10.0 - 0.5)  # back slot, 0.5 m high
    ks, err = fleet.follower_slot_errors_m()
    assert ks == [1, 2, 3]
    assert err == pytest.approx([0.0, 1.0, 0.5], abs=1e-9)
    # Averaged raw GPS fixes win over the estimates once every vehicle has them.
    for link, fix in zip(links, [(10.0, 20.0, -10.0), (13.0, 20.0, -10.0), (7.0, 20.0, -10.0),
                                 (10.0, 16.0, -10.0)], strict=True):
        link.tel.gps_fixes_ned_m = (tuple(np.add(fix, (0.2, 0.0, 0.0))), tuple(np.add(fix, (-0.2, 0.0, 0.0))))
    _, err = fleet.follower_slot_errors_m()
    assert err == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)


def test_settle_ignores_failed_followers_and_waits_for_missing_telemetry() -> None:
    fleet, links = _fleet()
    links[0].tel.pos_ned_m, links[0].tel.yaw_rad = (0.0, 0.0, -10.0), 0.0  # heading north
    links[1].tel.pos_ned_m = (0.0, -3.2, -10.0)  # left, 0.2 m off
    links[2].tel.pos_ned_m = (0.0, 3.0, -10.0)  # right, exact
    settle = SettleMonitor(fleet)
    assert not settle.update()  # follower 3 has no telemetry yet
    links[3].tel.pos_ned_m = (-3.0, 5.0, -10.0)  # back, 5 m off
    assert not settle.update()
    fleet.fail(3, "vehicle_lost", "test")
    assert settle.update()
    assert settle.last_errors_m == pytest.approx({1: 0.2, 2: 0.0})


def test_stage_barrier_drops_a_failed_vehicle_and_times_out() -> None:
    async def main() -> tuple[list[bool], bool]:
        fleet, _ = _fleet()
        async with asyncio.TaskGroup() as tg:
            waits = [tg.create_task(fleet.stage("airborne", k, timeout_s=5.0)) for k in (0, 1, 2)]
            for _ in range(20):  # let every waiter run up to its barrier
                await asyncio.sleep(0)
            assert not any(w.done() for w in waits)  # vehicle 3 has not arrived
            fleet.fail(3, "vehicle_lost", "test")  # ... and never will: the others go on
        released = [w.result() for w in waits]
        timed_out = await fleet.stage("slot", 0, timeout_s=0.05)  # 1, 2 never come
        return released, timed_out

    released, timed_out = asyncio.run(main())
    assert released == [True, True, True]
    assert timed_out is False
