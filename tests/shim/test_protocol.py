"""The protocol in memory: codec round trips, PX4 modes, params, command ACKs, offboard checks, mission transfer.

The flight controller here is a recorder (the unit under test is the MAVLink state machine);
every flight-level claim is tested against the real JSBSim swarm in the other files.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from shim_helpers import mission

from fieldbci.core.frames import ned_to_geodetic
from fieldbci.shim.codec import MavCodec, cdeg_heading, cms, lat_e7, mm
from fieldbci.shim.modes import FlightMode, mode_from_custom, mode_from_main_sub
from fieldbci.shim.params import ParamStore, bytewise_to_int, int_to_bytewise, param_specs
from fieldbci.shim.vehicle import Vehicle


class RecordingController:
    def __init__(self) -> None:
        self.calls: list[tuple[str, Any]] = []

    def arm(self, k: int) -> None:
        self.calls.append(("arm", k))

    def disarm(self, k: int) -> None:
        self.calls.append(("disarm", k))

    def set_velocity(self, k: int, vel_ned_mps: Any, yaw_rad: float | None = None) -> None:
        self.calls.append(("velocity", np.asarray(vel_ned_mps, dtype=float).copy()))

    def set_position(self, k: int, pos_ned_m: Any, yaw_rad: float | None = None, vel_ff_ned_mps: Any = None) -> None:
        self.calls.append(("position", np.asarray(pos_ned_m, dtype=float).copy()))

    def land(self, k: int) -> None:
        self.calls.append(("land", k))


class Bench:
    """One vehicle, a GCS codec, and everything the vehicle sent, decoded."""

    def __init__(self) -> None:
        self.mission = mission("tiny.yaml")
        self.ctrl = RecordingController()
        self.out: list[Any] = []
        self.events: list[tuple[str, str]] = []
        self.gcs = MavCodec(245, 190)
        self.v = Vehicle(self.mission, 0, self.ctrl, np.array([0.0, 0.0, -0.15]), send=self._sent,
                         emit=lambda kind, msg: self.events.append((kind, msg)), rng=np.random.default_rng(0))
        self.now = 100.0

    def _sent(self, data: bytes) -> None:
        self.out.extend(self.gcs.decode(data))

    def send(self, msg: Any) -> list[Any]:
        self.out.clear()
        for m in self.v.codec.decode(self.gcs.encode(msg)):
            self.v.handle(m, self.now)
        return list(self.out)

    def cmd(self, command: int, *params: float) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        replies = self.send(self.gcs.mav.command_long_encode(1, 1, command, 0, *p))
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == command
        return int(acks[0].result)


def test_codec_round_trip_and_bad_frames() -> None:
    veh, gcs = MavCodec(3), MavCodec(245, 190)
    hb = veh.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 1, 123, 3)
    a, b = veh.encode(hb), veh.encode(hb)
    assert a[0] == 0xFD and a[4] + 1 == b[4]  # MAVLink 2, sequence number advances
    (got,) = gcs.decode(a)
    assert (got.get_srcSystem(), got.get_srcComponent(), got.custom_mode, got.autopilot) == (3, 1, 123, 12)
    assert len(gcs.decode(a + b)) == 2
    assert gcs.decode(a[:-4]) == [] and gcs.bad_frames == 1
    bad = bytearray(a)
    bad[-1] ^= 0xFF
    assert gcs.decode(bytes(bad)) == [] and gcs.bad_frames == 2
    assert len(gcs.decode(a)) == 1  # a bad datagram leaves no state behind


def test_scaled_integers_saturate() -> None:
    assert lat_e7(47.397742) == 473977420 and mm(488.0) == 488000 and cms(-9.87) == -987
    assert mm(1e30) == 2**31 - 1 and mm(math.nan) == 0 and cms(1e9) == 32767
    assert cdeg_heading(-math.pi / 2) == 27000 and cdeg_heading(math.nan) == 65535


def test_px4_custom_modes() -> None:
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    assert FlightMode.AUTO_LOITER.custom_mode == 4 << 16 | 3 << 24
    assert mode_from_custom(FlightMode.AUTO_RTL.custom_mode) is FlightMode.AUTO_RTL
    assert mode_from_main_sub(4, 0) is FlightMode.AUTO_LOITER
    assert mode_from_main_sub(math.nan, 3) is None and mode_from_main_sub(9, 0) is None


def test_params_bytewise_and_ranges() -> None:
    store = ParamStore(param_specs(mission("tiny.yaml"), 1))
    assert bytewise_to_int(int_to_bytewise(30)) == 30
    assert store.from_wire("COM_DL_LOSS_T", int_to_bytewise(7), M.MAV_PARAM_TYPE_INT32) == 7.0
    assert store.set("MIS_TAKEOFF_ALT", 500.0) is not None and store["MIS_TAKEOFF_ALT"] == 2.5
    assert store.set("MAV_SYS_ID", 9) is not None and store.set("NOPE", 1) is not None
    assert store.set("BAT_CRIT_THR", 0.4000000059604645) is None  # float32 of the 0.4 maximum
    assert store["GF_MAX_HOR_DIST"] == 150.0 and store.get_int("GF_ACTION") == 2  # from the mission


def test_command_acks() -> None:
    b = Bench()
    assert b.cmd(31000) == M.MAV_RESULT_UNSUPPORTED
    assert b.cmd(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_TEMPORARILY_REJECTED  # not armed
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 3.0) == M.MAV_RESULT_DENIED
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED and b.v.state.armed
    b.v.state.on_ground = False
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_TEMPORARILY_REJECTED and b.v.state.armed
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == M.MAV_RESULT_ACCEPTED and not b.v.state.armed
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 3, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED  # POSCTL: no RC
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_TEMPORARILY_REJECTED  # no mission
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 99, 0) == M.MAV_RESULT_DENIED
    assert b.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_DENIED
    assert b.cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10000) == M.MAV_RESULT_ACCEPTED
    assert b.v.state.streams.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == 10000
    replies = b.send(b.gcs.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    assert [r.get_type() for r in replies] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert replies[1].capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    # Not for us: no answer at all.
    assert b.send(b.gcs.mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)) == []


def _setpoint(b: Bench, mask: int, pos: tuple[float, float, float], vel: tuple[float, float, float]) -> None:
    b.send(b.gcs.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *pos, *vel,
                                                          0, 0, 0, 0.0, 0.0))


def test_offboard_rules() -> None:
    b = Bench()
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED  # no stream yet
    _setpoint(b, 2503, (0, 0, 0), (math.nan, 0, 0))
    assert b.v.state.setpoint is None  # NaN in a used field: ignored, and it does not count as a stream
    _setpoint(b, 2503, (0, 0, 0), (100.0, 0.0, -50.0))
    sp = b.v.state.setpoint
    assert sp is not None and sp.vel_ned_mps is not None
    assert sp.vel_ned_mps[0] == pytest.approx(12.0) and sp.vel_ned_mps[2] == pytest.approx(-3.0)
    _setpoint(b, 2552, (500.0, 0.0, -500.0), (0, 0, 0))
    sp = b.v.state.setpoint
    assert sp is not None and sp.pos_ned_m is not None
    assert math.hypot(sp.pos_ned_m[0], sp.pos_ned_m[1]) == pytest.approx(149.0)  # inside the 150 m fence
    assert -sp.pos_ned_m[2] == pytest.approx(80.0 - 1.0 + 0.15, abs=0.01)  # under the 80 m ceiling
    assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    assert b.ctrl.calls[-1][0] == "position"  # arming in OFFBOARD applies the setpoint
    b.now += 0.99
    from fieldbci.shim import failsafe

    b.v.state.now_wall_s = b.now
    failsafe.check_wall(b.v.state, b.v.out)
    assert b.v.state.mode is FlightMode.OFFBOARD
    b.v.state.now_wall_s = b.now + 0.02  # 1.01 s after the last setpoint: PX4's COM_OF_LOSS_T is 1 s
    failsafe.check_wall(b.v.state, b.v.out)
    assert b.v.state.mode is FlightMode.AUTO_LOITER
    assert any(k == "failsafe" and "offboard loss" in m for k, m in b.events)


def _item(b: Bench, seq: int, n_m: float, e_m: float, alt_m: float, command: int = 16) -> Any:
    lat, lon, _ = ned_to_geodetic(b.mission.home, (n_m, e_m, 0.0))
    return b.gcs.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1,
                                             0, 1.0, 0, math.nan, lat_e7(float(lat)), lat_e7(float(lon)), alt_m, 0)


def _acks(msgs: list[Any]) -> list[Any]:
    return [m for m in msgs if m.get_type() == "MISSION_ACK"]


def test_mission_upload_download_and_checks() -> None:
    b = Bench()
    r = b.send(b.gcs.mav.mission_count_encode(1, 1, 2, 0))
    assert [(m.get_type(), m.seq) for m in r] == [("MISSION_REQUEST_INT", 0)]
    r = b.send(_item(b, 1, 10, 0, 5))  # out of sequence: asked again for 0
    assert [(m.get_type(), m.seq) for m in r] == [("MISSION_REQUEST_INT", 0)]
    assert [m.seq for m in b.send(_item(b, 0, 10, 0, 5))] == [1]
    r = b.send(_item(b, 1, 10, 10, 6))
    assert [(m.get_type(), m.type) for m in r if m.get_type() == "MISSION_ACK"] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]
    assert len(b.v.state.mission.items) == 2
    (count,) = b.send(b.gcs.mav.mission_request_list_encode(1, 1, 0))
    assert count.count == 2
    (it,) = b.send(b.gcs.mav.mission_request_int_encode(1, 1, 1, 0))
    assert it.z == pytest.approx(6.0) and it.command == 16
    (bad,) = b.send(b.gcs.mav.mission_request_int_encode(1, 1, 5, 0))
    assert bad.type == M.MAV_MISSION_INVALID_SEQUENCE
    # A new upload with an item beyond the 150 m fence is refused; the old mission stays.
    b.send(b.gcs.mav.mission_count_encode(1, 1, 1, 0))
    (ack,) = _acks(b.send(_item(b, 0, 400, 0, 5)))
    assert ack.type == M.MAV_MISSION_DENIED and len(b.v.state.mission.items) == 2
    b.send(b.gcs.mav.mission_count_encode(1, 1, 1, 0))
    (ack,) = _acks(b.send(_item(b, 0, 1, 0, 5, command=M.MAV_CMD_DO_JUMP)))
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    (ack,) = _acks(b.send(b.gcs.mav.mission_count_encode(1, 1, 3, 1)))  # fence plans are not served
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    r = b.send(b.gcs.mav.mission_clear_all_encode(1, 1, 0))
    assert [m.type for m in r if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED] and not b.v.state.mission.items


def test_fast_geodetic_matches_core_frames() -> None:
    b = Bench()
    for p in ([0.0, 0.0, 0.0], [150.0, -150.0, -80.0], [-3.0, 27.0, 0.2]):
        assert np.allclose(b.v.state.to_geodetic(np.array(p)), ned_to_geodetic(b.mission.home, p), rtol=0, atol=1e-9)


def test_battery_discharges_with_power() -> None:
    from fieldbci.shim.battery import BatteryModel

    b = BatteryModel(capacity_mah=5000.0, n_cells=3)
    v_full = b.voltage_v
    for _ in range(600):  # 10 minutes at 150 W, 1 s steps
        b.step(1.0, 150.0, armed=True)
    # 155 W at about 11-12 V is about 13 A: 10 minutes take about 2.2 Ah of 5 Ah.
    assert 0.50 < b.remaining < 0.62 and 2000 < b.consumed_mah < 2500
    assert b.voltage_v < v_full and 3 * 3.5 < b.voltage_v < 3 * 4.2
    idle = BatteryModel(drain_s=100.0)
    idle.step(10.0, 0.0, armed=False)
    assert idle.remaining == pytest.approx(0.9)  # SIM_BAT_DRAIN: linear, whatever the load


def test_global_setpoint_is_converted_to_local_ned() -> None:
    b = Bench()
    lat, lon, _ = ned_to_geodetic(b.mission.home, (20.0, -10.0, 0.0))
    b.send(b.gcs.mav.set_position_target_global_int_encode(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2552, lat_e7(float(lat)), lat_e7(float(lon)), 12.0,
        0, 0, 0, 0, 0, 0, 0.5, 0))
    sp = b.v.state.setpoint
    assert sp is not None and sp.pos_ned_m is not None and sp.yaw_rad == pytest.approx(0.5)
    assert np.allclose(sp.pos_ned_m, [20.0, -10.0, -0.15 - 12.0], atol=0.02)  # relative to home (on the ground)


def test_geofence_action_follows_the_mission() -> None:
    from fieldbci.mission import parse_mission

    text = (mission("tiny.yaml").yaml_text + "\ngeofence: {max_radius_m: 60.0, max_alt_m: 40.0, action: rtl}\n")
    specs = {s.name: s.default for s in param_specs(parse_mission(text), 1)}
    assert (specs["GF_ACTION"], specs["GF_MAX_HOR_DIST"], specs["GF_MAX_VER_DIST"]) == (3, 60.0, 40.0)


def test_body_frame_setpoints_turn_with_the_heading() -> None:
    b = Bench()
    b.v.state.rpy_rad = np.array([0.0, 0.0, math.pi / 2])  # facing east
    b.send(b.gcs.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_BODY_NED, 2503, 0, 0, 0,
                                                          2.0, 1.0, 0.0, 0, 0, 0, 0.0, 0.0))
    sp = b.v.state.setpoint
    assert sp is not None and sp.vel_ned_mps is not None
    # Forward 2 m/s is east, right 1 m/s is south.
    assert np.allclose(sp.vel_ned_mps, [-1.0, 2.0, 0.0], atol=1e-9)
    start = np.array(b.v.state.pos_ned_m, dtype=np.float64)
    b.send(b.gcs.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_BODY_OFFSET_NED, 2552, 3.0, 0.0, -2.0,
                                                          0, 0, 0, 0, 0, 0, 0.0, 0.0))
    sp = b.v.state.setpoint
    assert sp is not None and sp.pos_ned_m is not None
    assert np.allclose(sp.pos_ned_m, start + [0.0, 3.0, -2.0], atol=0.2)
