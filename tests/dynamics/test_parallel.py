"""The swarm split over worker processes flies exactly the flight of the serial swarm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.dynamics.controller import Mode
from fieldbci.dynamics.parallel import (
    ParallelJSBSimSwarm,
    pack_controller_rows,
    unpack_controller_rows,
)
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.mission import parse_mission

REPO = Path(__file__).resolve().parents[2]


def _fly(swarm: JSBSimSwarm | ParallelJSBSimSwarm) -> list[np.ndarray]:
    ctl = swarm.controller
    start = swarm.state().pos_ned_m
    for k in range(swarm.n_vehicles):
        ctl.arm(k)
        ctl.set_position(k, [start[k, 0], start[k, 1], -6.0])
    trace = []
    for i in range(20 * 16):
        if i == 20 * 4:
            ctl.set_velocity(1, [4.0, 0.0, 0.0], yaw_rad=0.5)
            ctl.land(2)
        swarm.step(8 if i % 2 else 12)
        trace.append(swarm.state().pos_ned_m)
    return trace


def test_parallel_swarm_is_bit_identical_to_the_serial_one() -> None:
    text = (REPO / "missions" / "tiny.yaml").read_text().replace(
        "name: tiny", "name: gusty\nenvironment: {wind_ned_mps: [2.0, 0.0, 0.0], gust_std_mps: 1.0}")
    mission = parse_mission(text)
    serial = _fly(JSBSimSwarm(mission, seed=9))
    with ParallelJSBSimSwarm(mission, seed=9, workers=2) as par:
        parallel = _fly(par)
        assert par.controller.mode(2) == Mode.IDLE  # the touchdown happened in a worker
        assert par.controller.mode(1) == Mode.VELOCITY
        st = par.state()
        assert st.propulsion_power_w[0] > 50.0 and st.on_ground[2] and not st.on_ground[0]
        procs = list(par._procs)
    np.testing.assert_array_equal(np.array(parallel), np.array(serial))
    assert np.abs(serial[-1][0, 2] + 6.0) < 0.5  # and it was a real flight
    assert all(p.poll() is not None for p in procs)  # workers gone after close


def test_controller_rows_round_trip_through_the_wire_format() -> None:
    from fieldbci.dynamics.controller import FlightController

    c = FlightController(3)
    c.arm(1)
    c.set_velocity(1, [1.0, 2.0, 3.0], yaw_rad=0.25)
    rows = c.export_rows(slice(0, 3))
    back = unpack_controller_rows(pack_controller_rows(rows))
    for name, value in rows.items():
        np.testing.assert_array_equal(back[name], value)
        assert back[name].dtype == value.dtype


def test_workers_must_fit_the_swarm() -> None:
    mission = parse_mission((REPO / "missions" / "tiny.yaml").read_text())
    with pytest.raises(ValueError, match="workers must be 1..4"):
        ParallelJSBSimSwarm(mission, workers=5)
