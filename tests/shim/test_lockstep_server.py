"""The vehicles' side of lockstep: sim-time failsafes, the world running only as far as granted
(real JSBSim, real UDP, pymavlink as the client), the end-of-tick ATTITUDE mark, and the
`fieldbci sitl --lockstep-port` side channel."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from shim_helpers import mission, served
from test_protocol import Bench, _setpoint

from fieldbci.core.units import s_to_ns
from fieldbci.shim import failsafe
from fieldbci.shim.lockstep_link import RELEASE, grant_datagram, parse_tick
from fieldbci.shim.modes import FlightMode

MS = 1_000_000
REPO = Path(__file__).resolve().parents[2]


def test_offboard_loss_and_preflight_disarm_count_sim_time_in_lockstep() -> None:
    b = Bench()
    s = b.v.state
    s.sim_clock_failsafes = True
    _setpoint(b, 2503, (0, 0, 0), (1.0, 0.0, 0.0))
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    calls = len(b.ctrl.calls)
    changes = s.setpoint_changes
    _setpoint(b, 2503, (0, 0, 0), (1.0, 0.0, 0.0))  # the client re-sends the same setpoint
    assert len(b.ctrl.calls) == calls and s.setpoint_changes == changes  # not flown again, not a change
    _setpoint(b, 2503, (0, 0, 0), (2.0, 0.0, 0.0))
    assert len(b.ctrl.calls) == calls + 1 and b.ctrl.calls[-1][0] == "velocity"
    assert s.setpoint_changes == changes + 1
    assert s.setpoint_t_ns is not None
    t_sp = s.setpoint_t_ns
    s.now_wall_s = b.now + 100.0  # a long wall-clock pause (the world held): no failsafe
    failsafe.check_wall(s, b.v.out)
    s.t_ns = t_sp + s_to_ns(0.99)
    failsafe.check_sim(s, b.v.out)
    assert s.mode is FlightMode.OFFBOARD
    s.t_ns = t_sp + s_to_ns(1.01)  # COM_OF_LOSS_T 1 s of sim time
    failsafe.check_sim(s, b.v.out)
    assert s.mode is FlightMode.AUTO_LOITER
    assert any(k == "failsafe" and "offboard loss" in m for k, m in b.events)

    b2 = Bench()  # armed on the ground, never takes off: COM_DISARM_PRFLT (10 s) of sim time
    s2 = b2.v.state
    s2.sim_clock_failsafes = True
    assert b2.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    s2.now_wall_s = b2.now + 1000.0
    failsafe.check_wall(s2, b2.v.out)
    s2.t_ns = s2.armed_t_ns + s_to_ns(9.9)
    failsafe.check_sim(s2, b2.v.out)
    assert s2.armed
    s2.t_ns = s2.armed_t_ns + s_to_ns(10.1)
    failsafe.check_sim(s2, b2.v.out)
    assert not s2.armed


def test_a_scripted_link_cut_is_timed_on_sim_time_even_when_the_wall_clock_runs_ahead() -> None:
    """A gcs_link_loss fault on a machine slower than the world: 11 s of wall time pass while
    only 9.9 s of sim time do; the failsafe fires at COM_DL_LOSS_T (10 s) of sim time, not early
    on the wall clock (seen in the full suite: 9.1 s of sim time after the cut)."""
    b = Bench()
    s = b.v.state
    s.sim_clock_failsafes = True
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    s.has_taken_off = True
    s.gcs_heartbeat_wall_s = b.now  # a ground station was heard, then the link is cut
    cut_ns = s.t_ns
    s.link_cut_t_ns = cut_ns
    s.now_wall_s = b.now + 11.0
    failsafe.check_wall(s, b.v.out)
    s.t_ns = cut_ns + s_to_ns(9.9)
    failsafe.check_sim(s, b.v.out)
    assert not s.failsafe.dll and not any("GCS link loss" in m for _, m in b.events)
    s.t_ns = cut_ns + s_to_ns(10.1)
    failsafe.check_sim(s, b.v.out)
    assert s.failsafe.dll and s.mode is FlightMode.AUTO_RTL
    assert [m for k, m in b.events if k == "failsafe" and "GCS link loss" in m] == \
        ["GCS link loss: no ground-station heartbeat for 10.1 s -> AUTO_RTL"]
    # Without a scripted cut the heartbeat timer is the wall clock's, as before.
    b2 = Bench()
    s2 = b2.v.state
    assert b2.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    s2.has_taken_off = True
    s2.gcs_heartbeat_wall_s = b2.now
    s2.now_wall_s = b2.now + 10.5
    failsafe.check_wall(s2, b2.v.out)
    assert s2.failsafe.dll


def _messages(conn: mavutil.mavfile, until: float, stop: object) -> list[object]:
    out: list[object] = []
    while time.monotonic() < until:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is None or m.get_srcSystem() != 2:
            continue
        out.append(m)
        if stop(m):  # type: ignore[operator]
            return out
    raise AssertionError(f"no stop message within the bound; got {len(out)} messages")


def test_server_in_lockstep_runs_only_as_far_as_granted() -> None:
    m = mission("tiny.yaml")
    with served(m, speed=5.0, base_port=0, lockstep=True) as srv:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{srv.gcs_port(1)}", source_system=250,
                                          source_component=190, dialect="common")
        try:
            first = _messages(conn, time.monotonic() + 5.0, lambda x: x.get_type() == "HEARTBEAT")
            assert srv.now_ns() == 0 and not any(x.get_type() == "ATTITUDE" for x in first)  # held, heartbeats go on
            srv.grant(100 * MS)
            msgs = _messages(conn, time.monotonic() + 10.0,
                             lambda x: x.get_type() == "ATTITUDE" and x.time_boot_ms == 100)
            att = [(i, x.time_boot_ms) for i, x in enumerate(msgs) if x.get_type() == "ATTITUDE"]
            assert [t for _, t in att] == [25, 50, 75, 100]  # one per 25 ms tick in lockstep
            att_index = dict((t, i) for i, t in att)
            for i, x in enumerate(msgs):  # everything a tick sends comes before its ATTITUDE
                if x.get_type() in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS"):
                    t = x.time_boot_ms if hasattr(x, "time_boot_ms") else None
                    if t is not None:
                        assert i < att_index[t], (x.get_type(), t)
            # One more heartbeat (1 Hz of wall time): the world is still where it was granted.
            _messages(conn, time.monotonic() + 5.0, lambda x: x.get_type() == "HEARTBEAT")
            assert srv.now_ns() == 100 * MS and srv.lockstep
            srv.grant(None)  # back to the wall clock
            end = time.monotonic() + 10.0
            while srv.now_ns() <= 100 * MS and time.monotonic() < end:
                _messages(conn, end, lambda x: True)
            assert srv.now_ns() > 100 * MS and not srv.lockstep
        finally:
            conn.close()


def test_sitl_lockstep_port_grants_sim_time_to_another_process(base_port: int) -> None:
    p = subprocess.Popen([sys.executable, "-m", "fieldbci", "sitl", "missions/tiny.yaml", "--speed", "max",
                          "--base-port", str(base_port), "--lockstep-port", "0"], cwd=REPO, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(5.0)
    try:
        assert p.stdout is not None
        lines = [p.stdout.readline() for _ in range(6)]
        assert lines[-1].startswith("serving") and "at max" in lines[-1], lines
        port = int(lines[4].split("udp://127.0.0.1:")[1].split()[0])
        sock.sendto(grant_datagram(500 * MS), ("127.0.0.1", port))
        ticks = []
        while not ticks or ticks[-1] < 500 * MS:
            t = parse_tick(sock.recv(64))
            assert t is not None
            ticks.append(t)
        assert ticks == [k * 25 * MS for k in range(1, 21)]  # every tick reported, none past the grant
        sock.settimeout(1.5)
        try:
            extra = sock.recv(64)
        except TimeoutError:
            extra = b""
        assert extra == b""  # held at 500 ms for 1.5 s of wall time at --speed max
        sock.sendto(RELEASE, ("127.0.0.1", port))  # the wall clock (here: as fast as it goes) again
        sock.settimeout(5.0)
        t = parse_tick(sock.recv(64))
        assert t is not None and t > 500 * MS
        p.send_signal(2)
        _, err = p.communicate(timeout=15)
    finally:
        sock.close()
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0 and "Traceback" not in err, err
