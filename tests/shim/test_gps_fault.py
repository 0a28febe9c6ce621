"""A gps_loss fault on one shim vehicle, through real MAVSDK over UDP: no fix, the estimate
drifts, PX4's failsafe lands it 6 s later (EKF2_NOAID_TOUT 5 s + COM_POS_FS_DELAY 1 s)."""

from __future__ import annotations

import asyncio

import numpy as np
import yaml
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState
from shim_helpers import MISSIONS, events_of, first, mavsdk_systems, served, wait_mode
from test_failsafes import _up

from fieldbci.core.units import ns_to_s
from fieldbci.mission import parse_mission

SPEED = 5.0


def test_gps_loss_no_fix_drift_and_land_failsafe() -> None:
    spec = yaml.safe_load((MISSIONS / "tiny.yaml").read_text())
    spec["faults"] = [{"kind": "gps_loss", "vehicle": 2, "at_s": 0.0}]
    m = parse_mission(yaml.safe_dump(spec))
    with served(m, speed=SPEED, base_port=0) as srv:
        async def main() -> None:
            async with mavsdk_systems([srv.urls()[2]]) as (systems, _):
                system = systems[3]
                tel = TelemetryAsync(system)
                await _up(system)
                fix = await first(tel.subscribe_gps_info(), lambda g: True, 5.0)
                assert fix.fix_type == FixType.FIX_3D and fix.num_satellites > 0
                t_fault = srv.now_ns()
                srv.fault(0, True)  # what the trial's fault driver sends at the fault's time
                lost = await first(tel.subscribe_gps_info(), lambda g: g.fix_type == FixType.NO_FIX, 3.0)
                assert lost.num_satellites == 0
                await wait_mode(tel, FlightMode.LAND, 10.0)
                fs = [e for e in events_of(srv, 2, "failsafe") if "position estimate invalid" in e.message]
                assert len(fs) == 1 and fs[0].message.endswith("-> AUTO_LAND")
                # 6 s of sim time after the fault (applied at the next 25 ms chunk).
                assert 6.0 - 0.05 <= ns_to_s(fs[0].t_ns - t_fault) <= 6.0 + 0.1, ns_to_s(fs[0].t_ns - t_fault)
                # The estimate drifted as dead reckoning does (quadratic, horizontal only).
                drift = srv.nav_estimate.bias_m[2]
                assert drift[2] == 0.0 and float(np.linalg.norm(drift)) > 0.0
                await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 30.0)
                srv.fault(0, False)
                back = await first(tel.subscribe_gps_info(), lambda g: g.fix_type == FixType.FIX_3D, 3.0)
                assert back.num_satellites > 0
                assert float(np.abs(srv.nav_estimate.bias_m[2]).max()) == 0.0
                # The other vehicles kept their fix and their estimate.
                assert not srv.nav_estimate.gps_lost[[0, 1, 3]].any()

        asyncio.run(main())
