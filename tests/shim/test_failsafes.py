"""PX4's failsafes through real MAVSDK over UDP: offboard loss, GCS heartbeat loss, geofence, battery."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable

import numpy as np
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.asyncio.system import System
from mavsdk.component_type import ComponentType
from mavsdk.plugins.offboard import VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode
from shim_helpers import (
    events_of,
    first,
    mavsdk_systems,
    mission,
    poll_until,
    served,
    wait_armable,
    wait_for,
    wait_mode,
)

from fieldbci.controllers.clock import sleep_until
from fieldbci.core.units import s_to_ns
from fieldbci.shim import SitlServer
from fieldbci.shim.server import WALL_JOBS_EVERY_S

SPEED = 5.0


async def _up(system: System, alt_m: float = 4.0) -> None:
    act, tel, par = ActionAsync(system), TelemetryAsync(system), ParamAsync(system)
    await par.set_param_float("MIS_TAKEOFF_ALT", alt_m)
    await wait_armable(tel, 5.0)
    await act.arm()
    await act.takeoff()
    await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > alt_m - 0.4, 10.0)


def _async(pred: Callable[[], bool]) -> Callable[[], Awaitable[bool]]:
    async def check() -> bool:
        return pred()

    return check


def _wait_event(srv: SitlServer, k: int, text: str, timeout_s: float) -> None:
    poll_until(lambda: bool([e for e in events_of(srv, k, "failsafe") if text in e.message]), timeout_s)


def test_offboard_loss_then_gcs_loss() -> None:
    """The client dies mid-offboard: hold after COM_OF_LOSS_T, RTL after COM_DL_LOSS_T, both wall time."""
    m = mission("tiny.yaml")
    with served(m, speed=SPEED, base_port=0) as srv:

        async def fly() -> None:
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            await sdk.add_any_connection(srv.urls()[0])
            system = await sdk.first_autopilot(timeout_s=5.0)
            assert system is not None
            par, off, tel = ParamAsync(system), OffboardAsync(system), TelemetryAsync(system)
            await par.set_param_float("COM_OF_LOSS_T", 1.0)
            await par.set_param_int("COM_DL_LOSS_T", 3)
            await par.set_param_float("RTL_RETURN_ALT", 6.0)
            await _up(system)
            await off.set_velocity_ned(VelocityNedYaw(3.0, 0.0, 0.0, 0.0))
            await off.start()
            await wait_mode(tel, FlightMode.OFFBOARD, 3.0)
            # >= 15 m from home: RTL flies back (under 5 m it lands in place).
            v = srv.vehicles[0].state
            await wait_for(_async(lambda: math.dist(v.pos_ned_m[:2], v.home_ned_m[:2]) >= 15.0), 10.0)
            sdk.destroy()  # setpoints and heartbeats stop at once

        asyncio.run(fly())
        v = srv.vehicles[0].state
        _wait_event(srv, 0, "offboard loss", 3.0)
        _wait_event(srv, 0, "GCS link loss", 6.0)
        obl = [e for e in events_of(srv, 0, "failsafe") if "offboard loss" in e.message][0]
        dll = [e for e in events_of(srv, 0, "failsafe") if "GCS link loss" in e.message][0]
        assert v.gcs_heartbeat_wall_s is not None
        obl_after_s = obl.wall_s - v.setpoint_wall_s
        dll_after_s = dll.wall_s - v.gcs_heartbeat_wall_s
        # Never early; late by at most one pass of the loop's wall-time jobs: on a quiet machine
        # that is WALL_JOBS_EVERY_S, on a loaded one the longest gap the loop itself saw.
        late_s = max(srv.stats.max_wall_jobs_gap_s, WALL_JOBS_EVERY_S) + 0.05
        assert 1.0 <= obl_after_s <= 1.0 + late_s, (obl_after_s, late_s)
        assert 3.0 <= dll_after_s <= 3.0 + late_s, (dll_after_s, late_s)
        assert srv.stats.max_wall_jobs_gap_s > 0.0
        print(f"offboard loss after {obl_after_s:.3f} s, GCS loss after {dll_after_s:.3f} s (wall)")
        assert "AUTO_LOITER" in obl.message and "AUTO_RTL" in dll.message
        modes = [e.message for e in events_of(srv, 0, "mode")]
        assert any("OFFBOARD -> AUTO_LOITER (failsafe offboard loss)" in s for s in modes), modes
        assert any("AUTO_LOITER -> AUTO_RTL (failsafe GCS link loss)" in s for s in modes), modes

        poll_until(lambda: not v.armed, 30.0)  # RTL flies home, lands and disarms with nobody connected
        assert math.dist(v.pos_ned_m[:2], v.home_ned_m[:2]) < 1.0, v.pos_ned_m


def test_geofence_hold_geofence_rtl_and_battery() -> None:
    """uav0 breaches a 15 m fence (hold), uav1 a 12 m fence with GF_ACTION = RTL, uav2 drains its battery."""
    m = mission("tiny.yaml")
    max_dist = np.zeros(m.n_vehicles)

    def on_step(st) -> None:  # type: ignore[no-untyped-def]
        d = np.hypot(st.pos_ned_m[:, 0] - st.pos_ned_m[:, 0] * 0 - 0.0, st.pos_ned_m[:, 1] - 3.0 * np.arange(m.n_vehicles))
        np.maximum(max_dist, d, out=max_dist)

    with served(m, speed=SPEED, base_port=0, on_step=on_step) as srv:

        async def main() -> None:
            async with mavsdk_systems(srv.urls()[:3]) as (systems, _):
                par = {sid: ParamAsync(s) for sid, s in systems.items()}
                await par[1].set_param_float("GF_MAX_HOR_DIST", 15.0)
                await par[2].set_param_float("GF_MAX_HOR_DIST", 12.0)
                await par[2].set_param_int("GF_ACTION", 3)
                await par[2].set_param_float("RTL_RETURN_ALT", 6.0)
                await par[3].set_param_float("BAT_LOW_THR", 0.5)
                await par[3].set_param_float("BAT_CRIT_THR", 0.4)
                await asyncio.gather(*(_up(s, 8.0 if sid == 3 else 4.0) for sid, s in systems.items()))
                await par[3].set_param_float("SIM_BAT_DRAIN", 20.0)  # from now on: 5 %/s of sim time

                async def breach(sid: int, vel: VelocityNedYaw, mode: FlightMode) -> None:
                    off, tel = OffboardAsync(systems[sid]), TelemetryAsync(systems[sid])
                    await off.set_velocity_ned(vel)
                    await off.start()
                    await wait_mode(tel, FlightMode.OFFBOARD, 3.0)
                    await wait_mode(tel, mode, 20.0)

                async def drain() -> None:
                    # 2 s of sim from low (RTL) to critical (land): the modes are checked in the
                    # vehicle's events below, MAVSDK's 1 Hz view may miss a mode that short.
                    tel = TelemetryAsync(systems[3])
                    await first(tel.subscribe_armed(), lambda a: not a, 40.0)

                await asyncio.gather(
                    breach(1, VelocityNedYaw(4.0, 0.0, 0.0, 0.0), FlightMode.HOLD),
                    breach(2, VelocityNedYaw(-4.0, 0.0, 0.0, 0.0), FlightMode.RETURN_TO_LAUNCH),
                    drain(),
                )
                # 10 s of sim: the hold settles inside, the RTL heads home.
                async with asyncio.timeout(30.0):
                    await sleep_until(srv, srv.now_ns() + s_to_ns(10.0))

        asyncio.run(main())
        v0, v1 = srv.vehicles[0].state, srv.vehicles[1].state
        gf0 = [e for e in events_of(srv, 0, "failsafe") if "geofence" in e.message]
        gf1 = [e for e in events_of(srv, 1, "failsafe") if "geofence" in e.message]
        assert len(gf0) == 1 and "AUTO_LOITER" in gf0[0].message
        assert len(gf1) == 1 and "AUTO_RTL" in gf1[0].message
        # Caught within a couple of metres of the fence (4 m/s and a 25 ms check), then back inside.
        assert 15.0 < max_dist[0] < 17.5, max_dist
        assert 12.0 < max_dist[1] < 14.5, max_dist
        assert math.dist(v0.pos_ned_m[:2], v0.home_ned_m[:2]) < 15.0
        assert math.dist(v1.pos_ned_m[:2], v1.home_ned_m[:2]) < 12.0 - 2.0  # on its way home
        bat = [e.message for e in events_of(srv, 2, "failsafe")]
        assert len(bat) == 2 and "battery low" in bat[0] and "AUTO_RTL" in bat[0], bat
        assert "battery critical" in bat[1] and "AUTO_LAND" in bat[1], bat
        assert not srv.vehicles[2].state.armed and abs(srv.vehicles[2].state.alt_above_ground_m()) < 0.3
        assert not [e for e in srv.events if e.kind == "error"]
