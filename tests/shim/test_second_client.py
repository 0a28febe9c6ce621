"""A ground station nobody here wrote: pymavlink's mavutil, used as a plain GCS over UDP.

It reads and sets parameters, lists them, arms, changes modes by PX4 name (TAKEOFF, LOITER,
LAND; POSCTL is refused without RC), and sees every change in the vehicle's heartbeats.
"""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil
from shim_helpers import mission, served

from fieldbci.core.units import s_to_ns
from fieldbci.shim import SitlServer
from fieldbci.shim.params import param_specs

WALL_CAP_S = 120.0  # bound of a sim-time wait on a machine so loaded the world barely moves
SEEN_MODES: list[str] = []  # every mode any heartbeat of sysid 2 showed, in order


def _recv(conn, msg_type: str, timeout_s: float, pred=lambda m: True, *,  # type: ignore[no-untyped-def]
          srv: SitlServer | None = None, sim_s: float | None = None):
    """The first `msg_type` from sysid 2 that satisfies `pred`, within `timeout_s` of wall time,
    or (with `srv` and `sim_s`) within `sim_s` of the server's sim time, however slow the machine."""
    sim_end = None if srv is None or sim_s is None else srv.now_ns() + s_to_ns(sim_s)
    end = time.monotonic() + (timeout_s if sim_end is None else WALL_CAP_S)  # a frozen world still ends
    while time.monotonic() < end and (sim_end is None or (srv is not None and srv.now_ns() < sim_end)):
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = conn.recv_match(type=[msg_type, "HEARTBEAT"], blocking=True, timeout=0.2)
        if m is None or m.get_srcSystem() != 2:
            continue
        if m.get_type() == "HEARTBEAT":
            mode = mavutil.interpret_px4_mode(m.base_mode, m.custom_mode)
            if not SEEN_MODES or SEEN_MODES[-1] != mode:
                SEEN_MODES.append(mode)
        if m.get_type() == msg_type and pred(m):
            return m
    raise AssertionError(f"no {msg_type} within {timeout_s if sim_end is None else sim_s} s")


def _wait_mode(conn, name: str, timeout_s: float, **sim: object) -> None:  # type: ignore[no-untyped-def]
    _recv(conn, "HEARTBEAT", timeout_s, lambda m: mavutil.interpret_px4_mode(m.base_mode, m.custom_mode) == name, **sim)


# The last case: the server offers lockstep (`--lockstep-port`) and this GCS knows nothing of it.
@pytest.mark.parametrize(("speed", "lockstep_port"), [(1.0, None), (5.0, None), (5.0, 0)])
def test_mavutil_gcs_arms_changes_modes_reads_params(speed: float, lockstep_port: int | None) -> None:
    m = mission("tiny.yaml")
    SEEN_MODES.clear()
    with served(m, speed=speed, base_port=0, lockstep_port=lockstep_port) as srv:
        # Vehicle 1 (sysid 2) sends to its ground-station port (chosen at start), where this GCS listens.
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{srv.gcs_port(1)}", source_system=250, source_component=190,
                                          dialect="common")
        try:
            hb = _recv(conn, "HEARTBEAT", 3.0)
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
            conn.target_system, conn.target_component = 2, 1

            conn.mav.param_request_read_send(2, 1, b"MIS_TAKEOFF_ALT", -1)
            pv = _recv(conn, "PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
            assert pv.param_value == pytest.approx(2.5) and pv.param_count == len(param_specs(m, 2))
            conn.mav.param_set_send(2, 1, b"MIS_TAKEOFF_ALT", 3.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            pv = _recv(conn, "PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
            assert pv.param_value == pytest.approx(3.0)
            conn.mav.param_set_send(2, 1, b"MIS_TAKEOFF_ALT", 500.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            pv = _recv(conn, "PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
            assert pv.param_value == pytest.approx(3.0)  # out of range: refused, old value echoed
            conn.mav.param_request_list_send(2, 1)
            names = set()
            while len(names) < pv.param_count:
                names.add(_recv(conn, "PARAM_VALUE", 3.0).param_id)
            assert {"RTL_RETURN_ALT", "COM_OF_LOSS_T", "GF_MAX_HOR_DIST", "BAT_LOW_THR"} <= names

            conn.set_mode("POSCTL")
            ack = _recv(conn, "COMMAND_ACK", 3.0)
            assert ack.result == mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no RC here

            conn.arducopter_arm()
            ack = _recv(conn, "COMMAND_ACK", 3.0)
            assert ack.command == 400 and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            _recv(conn, "HEARTBEAT", 5.0, lambda h: h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

            conn.set_mode("TAKEOFF")
            assert _recv(conn, "COMMAND_ACK", 3.0).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            _wait_mode(conn, "LOITER", 0.0, srv=srv, sim_s=10.0)  # PX4 holds after takeoff
            assert SEEN_MODES[-2:] == ["TAKEOFF", "LOITER"], SEEN_MODES
            pos = _recv(conn, "GLOBAL_POSITION_INT", 2.0)
            assert pos.relative_alt / 1000.0 == pytest.approx(3.0, abs=1.0)

            conn.set_mode("LAND")
            assert _recv(conn, "COMMAND_ACK", 3.0).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            _recv(conn, "HEARTBEAT", 0.0, lambda h: not h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                  srv=srv, sim_s=15.0)  # lands and disarms within 15 s of sim time
            assert "LAND" in SEEN_MODES[-2:], SEEN_MODES  # after landing and disarming PX4 shows hold
            assert abs(srv.vehicles[1].state.alt_above_ground_m()) < 0.1
            assert not srv.vehicles[0].state.armed  # the others were never touched
            assert not srv.lockstep  # nobody granted: the world ran on the wall clock throughout
        finally:
            conn.close()
