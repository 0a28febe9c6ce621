"""The F450s on real JSBSim under the flight controller: take off, hover, cruise, land.

One module-scoped flight of tiny.yaml's four vehicles, each given its own task, serves
every assert: vehicle 0 hovers at 10 m, vehicle 1 cruises north at 9 m/s, vehicle 2 takes
off and lands, vehicle 3 stays disarmed on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fieldbci.dynamics.controller import Mode
from fieldbci.dynamics.jsbsim_vehicle import GROUND_CG_HEIGHT_M
from fieldbci.dynamics.state import SwarmState
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.mission import load_mission, parse_mission

# One xdist worker flies this module's module-scoped flight once for all its tests (`make test`
# runs `--dist loadgroup`; split over two workers the fixture flew on both).
pytestmark = pytest.mark.xdist_group("jsbsim_swarm")


REPO = Path(__file__).resolve().parents[2]
STEPS_PER_SAMPLE = 20  # sample the state at 20 Hz


@dataclass
class Flight:
    initial: SwarmState
    t_s: list[float] = field(default_factory=list)
    states: list[SwarmState] = field(default_factory=list)
    touchdown_vz_mps: float | None = None
    landed_at_s: float | None = None
    cruise_cmd_at_s: float = 0.0
    land_cmd_at_s: float = 0.0

    def series(self, attr: str, k: int) -> np.ndarray:
        return np.array([getattr(s, attr)[k] for s in self.states])


@pytest.fixture(scope="module")
def flight() -> Flight:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    swarm = JSBSimSwarm(mission, seed=1)
    ctl = swarm.controller
    fl = Flight(initial=swarm.state())
    start = fl.initial.pos_ned_m
    for k in range(3):
        ctl.arm(k)
        ctl.set_position(k, [start[k, 0], start[k, 1], -10.0])

    def run(seconds: float) -> None:
        prev = swarm.state()
        for _ in range(round(seconds * 20)):
            swarm.step(STEPS_PER_SAMPLE)
            s = swarm.state()
            fl.t_s.append(s.t_ns * 1e-9)
            fl.states.append(s)
            if ctl.mode(2) == Mode.LAND and s.on_ground[2] and fl.touchdown_vz_mps is None:
                fl.touchdown_vz_mps = float(prev.vel_ned_mps[2, 2])  # the last airborne sample
            if ctl.mode(2) == Mode.IDLE and fl.land_cmd_at_s > 0 and fl.landed_at_s is None:
                fl.landed_at_s = fl.t_s[-1]
            prev = s

    run(8.0)
    fl.cruise_cmd_at_s = swarm.t_ns * 1e-9
    ctl.set_velocity(1, [9.0, 0.0, 0.0], yaw_rad=0.0)
    fl.land_cmd_at_s = fl.cruise_cmd_at_s
    ctl.land(2)
    run(12.0)
    return fl


def test_vehicles_start_on_the_ground_at_their_offsets(flight: Flight) -> None:
    s = flight.initial
    np.testing.assert_allclose(s.pos_ned_m[:, :2], np.array([[0, 0], [0, 3], [0, 6], [0, 9]]), atol=0.01)
    np.testing.assert_allclose(s.pos_ned_m[:, 2], -GROUND_CG_HEIGHT_M, atol=0.01)
    assert s.on_ground.all()
    assert s.geodetic[:, 0] == pytest.approx(47.397742, abs=1e-7)
    assert s.geodetic[3, 1] > s.geodetic[0, 1]  # east of home


def test_hover_at_10_m_holds_within_10_cm(flight: Flight) -> None:
    t = np.array(flight.t_s)
    pos = flight.series("pos_ned_m", 0)
    hold = t >= 8.0
    assert hold.sum() >= 200  # ten seconds of hover
    err = np.linalg.norm(pos[hold] - np.array([0.0, 0.0, -10.0]), axis=1)
    assert err.max() < 0.1, f"hover error up to {err.max():.3f} m"


def test_9_mps_cruise_is_reached_within_5_s(flight: Flight) -> None:
    t = np.array(flight.t_s) - flight.cruise_cmd_at_s
    vel = flight.series("vel_ned_mps", 1)
    after = (t >= 5.0) & (t <= 12.0)
    speed_err = np.linalg.norm(vel[after] - np.array([9.0, 0.0, 0.0]), axis=1)
    assert speed_err.max() < 0.3, f"velocity error up to {speed_err.max():.2f} m/s after 5 s"
    alt = flight.series("pos_ned_m", 1)[after, 2]
    assert np.abs(alt + 10.0).max() < 0.5


def test_landing_is_soft_and_ends_in_idle(flight: Flight) -> None:
    assert flight.touchdown_vz_mps is not None and flight.landed_at_s is not None
    assert 0.0 < flight.touchdown_vz_mps < 0.8, f"touchdown at {flight.touchdown_vz_mps:.2f} m/s"
    last = flight.states[-1]
    assert last.on_ground[2]
    assert last.motor_cmd[2] == pytest.approx([0.05] * 4)
    # It came down where it took off (3 m east of vehicle 1's start), not somewhere else.
    assert np.linalg.norm(last.pos_ned_m[2, :2] - np.array([0.0, 6.0])) < 0.3
    # Never bounced back up after touchdown.
    t = np.array(flight.t_s)
    z = flight.series("pos_ned_m", 2)[t >= flight.landed_at_s, 2]
    assert z.min() > -0.3


def test_disarmed_vehicle_stays_put_with_motors_off(flight: Flight) -> None:
    z = flight.series("pos_ned_m", 3)[:, 2]
    assert np.abs(z + GROUND_CG_HEIGHT_M).max() < 0.02
    assert all(s.motor_cmd[3].max() == 0.0 for s in flight.states)


def test_state_arrays_are_si_and_consistent(flight: Flight) -> None:
    s = flight.states[len(flight.states) // 3]
    assert s.pos_ned_m.shape == (4, 3) and s.motor_cmd.shape == (4, 4)
    assert np.all(s.rpy_rad[:, 2] >= -np.pi) and np.all(s.rpy_rad[:, 2] < np.pi)
    # Hovering: the accelerometer reads about -g along body z, the motors draw power.
    assert s.accel_frd_mps2[0, 2] == pytest.approx(-9.81, abs=0.3)
    assert 80.0 < s.propulsion_power_w[0] < 300.0
    assert s.propulsion_power_w[3] == 0.0
    assert s.vehicle(0).pos_ned_m[2] == pytest.approx(float(s.pos_ned_m[0, 2]))


def test_wind_is_rejected_and_gusts_are_seeded() -> None:
    text = (REPO / "missions" / "tiny.yaml").read_text().replace(
        "name: tiny", "name: windy\nenvironment: {wind_ned_mps: [3.0, -2.0, 0.0], gust_std_mps: 1.0}"
    )
    mission = parse_mission(text)
    a = JSBSimSwarm(mission, seed=7)
    b = JSBSimSwarm(mission, seed=7)
    for sw in (a, b):
        sw.controller.arm(0)
        sw.controller.set_position(0, [0.0, 0.0, -8.0])
        sw.step(400 * 12)
    np.testing.assert_array_equal(a.state().pos_ned_m, b.state().pos_ned_m)
    drift = np.linalg.norm(a.state().pos_ned_m[0] - np.array([0.0, 0.0, -8.0]))
    assert drift < 1.0, f"{drift:.2f} m off the setpoint in 3 m/s wind with 1 m/s gusts"
    assert a.vehicles[0].fdm["atmosphere/gust-north-fps"] != 0.0


def test_setpoints_need_an_armed_vehicle() -> None:
    swarm = JSBSimSwarm(load_mission(REPO / "missions" / "tiny.yaml"))
    with pytest.raises(RuntimeError, match="disarmed"):
        swarm.controller.set_velocity(0, [1.0, 0.0, 0.0])


def test_jsbsim_is_silent(capfd: pytest.CaptureFixture[str]) -> None:
    JSBSimSwarm(load_mission(REPO / "missions" / "tiny.yaml")).step(4)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
