"""Lockstep's setpoint accounting: the world steps on once every setpoint change the client
announced has arrived, so the count the client announces must be what it really sent, and a
change that never comes may cost one wait, never one per grant (real JSBSim, real UDP, a
real MAVSDK link).

Issue 13's crawl: a trial's abort cancelled the followers while a setpoint of theirs still
waited for its thread; the link had counted it, nothing was sent, and the world waited
LATE_SETPOINT_WALL_S of wall time at every later grant (456 s of wall time for a 13 s abort).
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest
from shim_helpers import mission, poll_until, served

from fieldbci.controllers.vehicle import VehicleLink
from fieldbci.shim.server import LATE_SETPOINT_WALL_S

MS = 1_000_000


async def _let_ready_tasks_run() -> None:
    """Yield to the loop once: tasks made ready before this call run up to their next await."""
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    loop.call_soon(done.set_result, None)
    await done


def test_a_setpoint_cancelled_before_it_was_sent_is_not_announced() -> None:
    m = mission("tiny.yaml")
    with served(m, speed=5.0, base_port=0) as srv:
        vehicle = srv.vehicles[1].state

        async def main() -> tuple[int, int]:
            link = VehicleLink(1, srv.urls()[1])
            await link.connect(10.0)
            try:
                await link.set_position_ned((0.0, 0.0, -5.0), 0.0)
                assert link.setpoint_changes == 1
                # The vehicle's worker thread is busy (an offboard start waiting for its ACK on a
                # loaded machine): the next setpoint follows it there, in order, and its caller
                # is cancelled meanwhile (a trial's abort).
                gate = threading.Event()
                busy = asyncio.create_task(link._offboard_call(gate.wait))
                await _let_ready_tasks_run()  # `busy` holds the worker thread now
                cancelled = asyncio.create_task(link.set_velocity_ned((1.0, 0.0, 0.0), 0.0))
                await _let_ready_tasks_run()
                assert not cancelled.done()  # waiting for the setpoint thread
                cancelled.cancel()
                with pytest.raises(asyncio.CancelledError):
                    await cancelled
                gate.set()
                await busy
                await link.set_velocity_ned((2.0, 0.0, 0.0), 0.0)
                # The last setpoint is in: everything sent before it is too (UDP on loopback keeps order).
                poll_until(lambda: vehicle.setpoint is not None and vehicle.setpoint.vel_ned_mps is not None
                           and bool(np.allclose(vehicle.setpoint.vel_ned_mps, (2.0, 0.0, 0.0))), 10.0)
                return link.setpoint_changes, vehicle.setpoint_changes
            finally:
                link.close()

        announced, received = asyncio.run(main())
    # The cancelled setpoint never left: not counted (the old count said 3, the vehicle had 2).
    assert (announced, received) == (2, 2)


def test_a_lost_setpoint_change_costs_one_wait_not_one_per_grant() -> None:
    m = mission("tiny.yaml")
    with served(m, speed=20.0, base_port=0, lockstep=True) as srv:
        # Vehicle 1 is told of a setpoint change that no client sends (a lost datagram).
        for k in range(1, 6):
            srv.grant(k * 100 * MS, [0, 1, 0, 0])
            poll_until(lambda t=k * 100 * MS: srv.now_ns() >= t, 10.0 + LATE_SETPOINT_WALL_S)
        assert srv.now_ns() == 500 * MS
        # Given up on once, at the first grant, then written off: not waited for at the next four.
        assert srv.stats.late_setpoints == 1
        srv.grant(600 * MS, [0, 2, 0, 0])  # a second lost change: one more wait, for it alone
        poll_until(lambda: srv.now_ns() >= 600 * MS, 10.0 + LATE_SETPOINT_WALL_S)
        srv.grant(700 * MS, [0, 2, 0, 0])
        poll_until(lambda: srv.now_ns() >= 700 * MS, 10.0 + LATE_SETPOINT_WALL_S)
        assert srv.stats.late_setpoints == 2
