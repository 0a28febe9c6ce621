"""Real MAVSDK 4.1 over real UDP flies all six vehicles of spiral_5 at speed 1 and speed 5.

Every vehicle, concurrently: discovery (< 2 s), every telemetry stream of the set, params
read/set, arm, takeoff, offboard velocity and position, hold, a 4-waypoint mission flown to
`is_mission_finished()`, then RTL (even k) or land (odd k), and PX4's auto-disarm. Any
MAVSDK timeout raises, so a pass also means "no timeout at this speed".
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.asyncio.system import System
from mavsdk.plugins.mission import MissionItem, MissionPlan
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState
from shim_helpers import first, mavsdk_systems, mission, served, wait_for, wait_mode

from fieldbci.controllers.clock import sleep_until
from fieldbci.core.frames import ned_to_geodetic
from fieldbci.core.units import s_to_ns
from fieldbci.shim import SitlServer

M_PER_DEG_LAT = 111_200.0


async def _read_every_stream(tel: TelemetryAsync, home_lat: float, timeout_s: float) -> dict[str, object]:
    got: dict[str, object] = {}
    got["position"] = await first(tel.subscribe_position(), lambda p: abs(p.latitude_deg - home_lat) < 1e-3, timeout_s)
    got["home"] = await first(tel.subscribe_home(), lambda h: abs(h.latitude_deg - home_lat) < 1e-3, timeout_s)
    got["in_air"] = await first(tel.subscribe_in_air(), lambda a: a is False, timeout_s)
    got["landed"] = await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, timeout_s)
    got["armed"] = await first(tel.subscribe_armed(), lambda a: a is False, timeout_s)
    got["quat"] = await first(tel.subscribe_attitude_quaternion(), lambda q: abs(q.w**2 + q.x**2 + q.y**2 + q.z**2 - 1) < 1e-3, timeout_s)
    got["euler"] = await first(tel.subscribe_attitude_euler(), lambda e: abs(e.roll_deg) < 5, timeout_s)
    got["rates"] = await first(tel.subscribe_attitude_angular_velocity_body(), lambda r: True, timeout_s)
    got["vel"] = await first(tel.subscribe_velocity_ned(), lambda v: abs(v.north_m_s) < 1.0, timeout_s)
    got["pv"] = await first(tel.subscribe_position_velocity_ned(), lambda pv: True, timeout_s)
    got["gps_info"] = await first(tel.subscribe_gps_info(), lambda g: g.num_satellites >= 10, timeout_s)
    got["raw_gps"] = await first(tel.subscribe_raw_gps(), lambda g: abs(g.latitude_deg - home_lat) < 1e-3, timeout_s)
    got["battery"] = await first(tel.subscribe_battery(), lambda b: b.voltage_v > 10.0, timeout_s)
    got["mode"] = await first(tel.subscribe_flight_mode(), lambda m: int(m) == FlightMode.HOLD, timeout_s)
    got["health"] = await first(tel.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok, timeout_s)
    got["all_ok"] = await first(tel.subscribe_health_all_ok(), lambda ok: ok, timeout_s)
    got["epoch"] = await first(tel.subscribe_unix_epoch_time(), lambda us: abs(us / 1e6 - time.time()) < 5, timeout_s)
    got["heading"] = await first(tel.subscribe_heading(), lambda h: 0 <= h.heading_deg <= 360, timeout_s)
    return got


async def _fly(k: int, system: System, speed: float, home_lat: float, home_lon: float,
               srv: SitlServer) -> dict[str, float]:
    """The whole sequence for vehicle k; returns a few measured numbers."""
    act, tel, off = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)
    mis, par = MissionAsync(system), ParamAsync(system)
    sim_timeout = lambda sim_s: 5.0 + sim_s / speed * 2.0  # noqa: E731 - wall timeout for sim_s of flying
    out: dict[str, float] = {}

    streams = await _read_every_stream(tel, home_lat, 10.0)
    assert streams["battery"].remaining_percent > 90  # type: ignore[attr-defined]
    assert streams["raw_gps"].absolute_altitude_m == pytest.approx(488.15, abs=3)  # type: ignore[attr-defined]

    await par.set_param_float("MIS_TAKEOFF_ALT", 4.0)
    await par.set_param_float("RTL_RETURN_ALT", 8.0 + k)
    assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(4.0)
    assert await act.get_return_to_launch_altitude() == pytest.approx(8.0 + k)
    assert await par.get_param_int("NAV_DLL_ACT") == 2
    await par.set_param_int("COM_DL_LOSS_T", 30)
    assert await par.get_param_int("COM_DL_LOSS_T") == 30

    await act.arm()
    await first(tel.subscribe_armed(), lambda a: a, 3.0)
    await act.takeoff()
    up = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.6, sim_timeout(10))
    out["takeoff_alt_m"] = up.relative_altitude_m
    # PX4's land detector: in the air now (EXTENDED_SYS_STATE.landed_state = IN_AIR).
    assert await first(tel.subscribe_in_air(), lambda a: a is True, 3.0) is True
    assert await first(tel.subscribe_landed_state(), lambda s: s == LandedState.IN_AIR, 3.0) == LandedState.IN_AIR
    await wait_mode(tel, FlightMode.HOLD, sim_timeout(5))

    # Offboard velocity: 1.5 m/s north.
    await off.set_velocity_ned(VelocityNedYaw(1.5, 0.0, 0.0, 0.0))
    await off.start()
    await wait_mode(tel, FlightMode.OFFBOARD, 3.0)
    v = await first(tel.subscribe_velocity_ned(), lambda v: abs(v.north_m_s - 1.5) < 0.25, sim_timeout(5))
    out["offboard_vn_mps"] = v.north_m_s
    # Offboard position: a point 3 m further north at 5 m.
    pv = await tel.position_velocity_ned()
    target = (pv.position.north_m + 3.0, 3.0 * k, -5.0)
    await off.set_position_ned(PositionNedYaw(*target, 0.0))
    reached = await first(
        tel.subscribe_position_velocity_ned(),
        lambda pv: math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m), target) < 0.5,
        sim_timeout(10),
    )
    out["offboard_pos_err_m"] = math.dist((reached.position.north_m, reached.position.east_m, reached.position.down_m), target)

    # Hold: the vehicle stays where hold began (ground truth: telemetry carries 0.3 m of noise).
    veh = srv.vehicles[k].state
    await act.hold()
    await wait_mode(tel, FlightMode.HOLD, 3.0)
    assert veh.nav.target is not None
    target = veh.nav.target.copy()
    async with asyncio.timeout(sim_timeout(2.0) + 5.0):
        await sleep_until(srv, veh.t_ns + s_to_ns(2.0))
    out["hold_drift_m"] = math.dist(veh.pos_ned_m, target)
    assert out["hold_drift_m"] < 0.3, out
    p1 = (await tel.position_velocity_ned()).position

    # A 4-waypoint square of 6 m north of the start, at a height of its own per vehicle.
    alt = 5.0 + 2.0 * k
    corners = [(p1.north_m + dn, 3.0 * k + de) for dn, de in ((3, 0), (9, 0), (9, 4), (3, 4))]
    items = []
    for n, e in corners:
        lat, lon, _ = ned_to_geodetic(_home(home_lat, home_lon), (n, e, 0.0))
        items.append(MissionItem(latitude_deg=float(lat), longitude_deg=float(lon), relative_altitude_m=alt,
                                 speed_m_s=4.0, is_fly_through=False, gimbal_pitch_deg=float("nan"),
                                 gimbal_yaw_deg=float("nan"), camera_action=MissionItem.CameraAction.NONE,
                                 loiter_time_s=0.5, camera_photo_interval_s=float("nan"),
                                 acceptance_radius_m=1.0, yaw_deg=float("nan"),
                                 camera_photo_distance_m=float("nan"), vehicle_action=MissionItem.VehicleAction.NONE))
    await mis.upload_mission(MissionPlan(items))
    await mis.start_mission()
    await wait_mode(tel, FlightMode.MISSION, 3.0)
    out["mission_s"] = await wait_for(mis.is_mission_finished, sim_timeout(40))
    last = (await tel.position_velocity_ned()).position
    out["mission_end_err_m"] = math.dist((last.north_m, last.east_m), corners[-1])
    assert out["mission_end_err_m"] < 1.5

    # Home: RTL for even k, plain land for odd k; PX4 disarms by itself after touchdown.
    if k % 2 == 0:
        await act.return_to_launch()
        await wait_mode(tel, FlightMode.RETURN_TO_LAUNCH, 3.0)
    else:
        await act.land()
        await wait_mode(tel, FlightMode.LAND, 3.0)
    await first(tel.subscribe_armed(), lambda a: not a, sim_timeout(40))
    landed = await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 5.0)
    assert landed == LandedState.ON_GROUND
    end = (await tel.position_velocity_ned()).position
    out["end_alt_m"] = -end.down_m
    out["end_from_home_m"] = math.dist((end.north_m, end.east_m), (0.0, 3.0 * k))
    return out


def _home(lat: float, lon: float):  # type: ignore[no-untyped-def]
    from fieldbci.core.frames import Geodetic

    return Geodetic(lat, lon, 488.0)


@pytest.mark.parametrize("speed", [1.0, 5.0])
def test_mavsdk_flies_all_six_vehicles(speed: float) -> None:
    m = mission("spiral_5.yaml")
    home = m.home
    assert m.n_vehicles == 6

    async def main() -> list[dict[str, float]]:
        with served(m, speed=speed, base_port=0) as srv:
            async with mavsdk_systems(srv.urls()) as (systems, found_s):
                assert sorted(systems) == [1, 2, 3, 4, 5, 6]
                assert max(found_s.values()) < 2.0, found_s
                print(f"speed {speed:g}: discovered in " + ", ".join(f"{sid}: {t:.2f} s" for sid, t in sorted(found_s.items())))
                results = await asyncio.gather(*(
                    _fly(sid - 1, systems[sid], speed, home.lat_deg, home.lon_deg, srv) for sid in sorted(systems)))
            assert not [e for e in srv.events if e.kind == "error"]
            for k, veh in enumerate(srv.vehicles):  # ground truth: on the ground, disarmed
                v = veh.state
                results[k]["truth_agl_m"] = v.alt_above_ground_m()
                results[k]["truth_from_home_m"] = math.dist(v.pos_ned_m[:2], v.home_ned_m[:2])
                assert not v.armed
            # Never faster than asked; how close it keeps to `speed` is `fieldbci bench sitl`'s business.
            assert srv.stats.sim_wall_ratio <= speed * 1.02
            return results

    results = asyncio.run(main())
    for k, r in enumerate(results):
        print(f"uav{k}: " + ", ".join(f"{key} {val:.2f}" for key, val in r.items()))
        assert r["takeoff_alt_m"] > 3.6
        assert r["end_alt_m"] < 1.5  # telemetry carries the mission's 0.3 m position noise
        assert abs(r["truth_agl_m"]) < 0.1, (k, r)
        if k % 2 == 0:  # RTL: back where it armed
            assert r["truth_from_home_m"] < 0.3, (k, r)
