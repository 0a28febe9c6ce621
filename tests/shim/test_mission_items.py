"""Mission items beyond waypoints, uploaded raw through MAVSDK's mission_raw: takeoff, speed change,
loiter time, RTL, land; and `SitlServer.silence(k)` (a vehicle whose radio dies)."""

from __future__ import annotations

import asyncio
import math

import numpy as np
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission_raw import MissionItem
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from shim_helpers import (
    events_of,
    first,
    mavsdk_systems,
    mission,
    poll_until,
    served,
    wait_armable,
    wait_for,
)

from fieldbci.core.frames import ned_to_geodetic
from fieldbci.mission import Mission

SPEED = 8.0


def _items(m: Mission, spec: list[tuple[int, float, float, float, float, float]]) -> list[MissionItem]:
    """(command, north_m, east_m, alt_m, param1, param2) -> raw items in GLOBAL_RELATIVE_ALT_INT."""
    out = []
    for seq, (cmd, n, e, alt, p1, p2) in enumerate(spec):
        lat, lon, _ = ned_to_geodetic(m.home, (n, e, 0.0))
        out.append(MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if cmd != M.MAV_CMD_DO_CHANGE_SPEED
                               else M.MAV_FRAME_MISSION, cmd, int(seq == 0), 1, p1, p2, 0.0, math.nan,
                               int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), alt, 0))
    return out


def test_takeoff_speed_loiter_rtl_and_land_items() -> None:
    m = mission("tiny.yaml")
    max_hspeed = np.zeros(1)

    def on_step(st) -> None:  # type: ignore[no-untyped-def]
        max_hspeed[0] = max(max_hspeed[0], float(np.hypot(st.vel_ned_mps[0, 0], st.vel_ned_mps[0, 1])))

    with served(m, speed=SPEED, base_port=0, on_step=on_step) as srv:
        v = srv.vehicles[0].state

        async def main() -> None:
            async with mavsdk_systems(srv.urls()[:1]) as (systems, _):
                s = systems[1]
                act, tel, raw, par = ActionAsync(s), TelemetryAsync(s), MissionRawAsync(s), ParamAsync(s)
                await par.set_param_float("RTL_RETURN_ALT", 6.0)
                await raw.upload_mission(_items(m, [
                    (M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 6.0, 0.0, 0.0),
                    (M.MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.0, 0.0, 1.0, 3.0),
                    (M.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 6.0, 0.0, 1.0),
                    (M.MAV_CMD_NAV_LOITER_TIME, 10.0, 5.0, 6.0, 2.0, 0.0),
                    (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, 0.0, 0.0),
                ]))
                downloaded = await raw.download_mission()
                assert [it.command for it in downloaded] == [22, 178, 16, 19, 20]
                await wait_armable(tel, 5.0)
                await act.arm()
                await raw.start_mission()
                await first(tel.subscribe_armed(), lambda a: not a, 60.0)  # RTL lands and disarms

                # Second mission: fly 5 m north and land 3 m east of there.
                await raw.upload_mission(_items(m, [
                    (M.MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 4.0, 0.0, 1.0),
                    (M.MAV_CMD_NAV_LAND, 5.0, 3.0, 0.0, 0.0, 0.0),
                ]))
                await act.hold()
                await wait_armable(tel, 5.0)
                await act.arm()
                await raw.start_mission()
                await wait_for(raw.is_mission_finished, 40.0)
                await first(tel.subscribe_armed(), lambda a: not a, 20.0)

        asyncio.run(main())
        mission_events = [e for e in events_of(srv, 0, "mission")]
        t_reached = {int(e.message.split()[1]): e.t_ns for e in mission_events if e.message.startswith("item")}
        loiter_s = (t_reached[4] - t_reached[3]) * 1e-9
        assert 2.0 <= loiter_s <= 2.2, loiter_s  # param1 of LOITER_TIME, in sim seconds
        assert max_hspeed[0] < 3.4, max_hspeed  # DO_CHANGE_SPEED to 3 m/s held on every leg
        assert any("AUTO_MISSION -> AUTO_RTL (mission RTL item)" in e.message for e in events_of(srv, 0, "mode"))
        assert math.dist(v.pos_ned_m[:2], (5.0, 3.0)) < 0.3 and abs(v.alt_above_ground_m()) < 0.1
        assert mission_events[-1].message == "mission complete"


def test_silence_stops_a_vehicle_answering() -> None:
    m = mission("tiny.yaml")
    with served(m, speed=1.0, base_port=0) as srv:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{srv.gcs_port(1)}", source_system=250, dialect="common")
        try:
            assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
            srv.silence(1)
            conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)  # one may be in flight
            assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is None
            conn.mav.param_request_read_send(2, 1, b"MIS_TAKEOFF_ALT", -1)
            assert conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0) is None
            srv.silence(1, False)
            assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0) is not None
            poll_until(lambda: srv.vehicles[1].state.t_ns > 1e9, 5.0)  # its world went on meanwhile
        finally:
            conn.close()


def test_goto_location_and_its_geofence_check() -> None:
    """MAVSDK's goto_location (DO_REPOSITION): flown in hold; a target beyond the fence is denied."""
    from mavsdk.plugins.action.action import ActionError, ActionResult

    m = mission("tiny.yaml")
    with served(m, speed=SPEED, base_port=0) as srv:
        v = srv.vehicles[0].state

        async def main() -> None:
            async with mavsdk_systems(srv.urls()[:1]) as (systems, _):
                act, tel = ActionAsync(systems[1]), TelemetryAsync(systems[1])
                await ParamAsync(systems[1]).set_param_float("MIS_TAKEOFF_ALT", 4.0)
                await wait_armable(tel, 5.0)
                await act.arm()
                await act.takeoff()
                await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.6, 10.0)
                lat, lon, _ = ned_to_geodetic(m.home, (8.0, 2.0, 0.0))
                await act.goto_location(float(lat), float(lon), m.home.alt_m + 6.0, 90.0)
                await wait_for(lambda: _near(v.pos_ned_m, (8.0, 2.0, -6.0), 0.3), 10.0)
                far_lat, far_lon, _ = ned_to_geodetic(m.home, (400.0, 0.0, 0.0))
                try:
                    await act.goto_location(float(far_lat), float(far_lon), m.home.alt_m + 6.0, 0.0)
                except ActionError as exc:
                    assert exc.result == ActionResult.COMMAND_DENIED
                else:
                    raise AssertionError("a goto beyond the geofence was accepted")

        asyncio.run(main())
        assert abs(math.degrees(float(v.rpy_rad[2])) - 90.0) < 5.0  # the yaw it was given
        assert math.dist(v.pos_ned_m, (8.0, 2.0, -6.0)) < 0.3  # and it stayed there


async def _near_async(p: np.ndarray, q: tuple[float, float, float], tol: float) -> bool:
    return math.dist(p, q) < tol


def _near(p: np.ndarray, q: tuple[float, float, float], tol: float):  # type: ignore[no-untyped-def]
    return _near_async(p, q, tol)
