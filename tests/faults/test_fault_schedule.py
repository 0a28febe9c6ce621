"""The fault schedule, the GPS fault model, the radio blackout and a dead motor, each on its own
with numbers (the trials that fly them are in tests/headless and tests/trial)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fieldbci.core.units import s_to_ns
from fieldbci.dynamics.sensors import NavErrorModel
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.faults.nav import POSITION_INVALID_AFTER_S, GpsFaults, position_invalid
from fieldbci.faults.schedule import FaultSchedule
from fieldbci.mission import parse_mission
from fieldbci.mission.schema import Radio
from fieldbci.radio.broadcast import BroadcastLinks
from fieldbci.radio.channel import Channel

REPO = Path(__file__).resolve().parents[2]


def _mission(faults: list[dict[str, object]]):  # type: ignore[no-untyped-def]
    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    spec["faults"] = faults
    return parse_mission(yaml.safe_dump(spec))


def test_schedule_anchors_order_and_ends() -> None:
    m = _mission([
        {"kind": "gps_loss", "vehicle": 2, "at_s": 10.0, "duration_s": 5.0},
        {"kind": "radio_blackout", "vehicle": "followers", "at_hover": 1, "duration_s": 2.0},
        {"kind": "wind_gust", "at_s": 15.0, "duration_s": 1.0, "vector_ned_mps": [0, 3, 0]},
        {"kind": "battery_drop", "vehicle": 1, "at_hover": 0, "remaining": 0.1},
    ])
    s = FaultSchedule(m.spec.faults, m.n_vehicles)
    assert s.due(s_to_ns(100.0)) == []  # nothing is anchored before the takeoff
    s.takeoff(s_to_ns(1.0))
    s.takeoff(s_to_ns(3.0))  # only the first takeoff counts
    assert s.due(s_to_ns(10.95)) == []
    got = s.due(s_to_ns(11.0))
    assert [(t.index, t.start, t.vehicles, t.t_ns) for t in got] == [(0, True, (2,), s_to_ns(11.0))]
    assert s.due(s_to_ns(11.0)) == []  # handed out once
    s.hover_started(0, s_to_ns(12.0))
    s.hover_started(1, s_to_ns(14.0))
    s.hover_started(1, s_to_ns(30.0))  # a later start of the same hover does not move it
    # At 16 s: the blackout (14 s) and battery (12 s) started, gps ended (16 s), wind starts (16 s):
    # time order, an end before a start at the same time.
    got = s.due(s_to_ns(16.0))
    assert [(t.index, t.start, t.t_ns) for t in got] == [
        (3, True, s_to_ns(12.0)), (1, True, s_to_ns(14.0)), (0, False, s_to_ns(16.0)),
        (1, False, s_to_ns(16.0)), (2, True, s_to_ns(16.0))]
    assert got[1].vehicles == (1, 2, 3)
    assert got[1].event_records() == [(k, "fault_start", "fault 1: radio_blackout at hover 1 for 2 s")
                                      for k in (1, 2, 3)]
    assert got[4].event_records() == [(None, "fault_start", "fault 2: wind_gust at 15 s for 1 s, "
                                       "vector_ned_mps=(0.0, 3.0, 0.0)")]
    assert [(t.index, t.start) for t in s.due(s_to_ns(1000.0))] == [(2, False)]
    assert s.pending() == [] and s.active(3)  # the battery drop never ends
    assert s.end_ns(3) is None


def test_gps_loss_drifts_as_dead_reckoning_and_resets_on_regain() -> None:
    nav = NavErrorModel((3,), gps_noise_m=0.0, vel_noise_mps=0.0, tau_s=2.0, rng=np.random.default_rng(0))
    gps = GpsFaults(nav, seed=4)
    gps.lose(1, fault_index=0)
    a = gps.accel_bias_mps2[1].copy()
    assert a[2] == 0.0 and 0.0 < np.linalg.norm(a) < 0.5  # horizontal only: the barometer keeps the height
    for _ in range(100):  # 5 s in 50 ms steps
        gps.step(0.05)
    np.testing.assert_allclose(nav.bias_m[1], 0.5 * a * 5.0**2, rtol=1e-9)
    np.testing.assert_array_equal(nav.bias_m[[0, 2]], 0.0)
    assert nav.gps_lost.tolist() == [False, True, False]
    assert not position_invalid(nav, 1)  # 5 s < EKF2_NOAID_TOUT + COM_POS_FS_DELAY
    for _ in range(20):
        gps.step(0.05)
    assert POSITION_INVALID_AFTER_S == 6.0 and position_invalid(nav, 1)
    gps.regain(1)
    np.testing.assert_array_equal(nav.bias_m, 0.0)
    assert not nav.gps_lost.any() and not position_invalid(nav, 1)
    # Same seed and fault: the same drift (SITL and headless draw alike).
    again = GpsFaults(NavErrorModel((3,), gps_noise_m=0.0, vel_noise_mps=0.0, tau_s=2.0,
                                    rng=np.random.default_rng(9)), seed=4)
    again.lose(1, fault_index=0)
    np.testing.assert_array_equal(again.accel_bias_mps2[1], a)
    gps.glitch(2, (3.0, -4.0, 0.0))
    np.testing.assert_array_equal(nav.bias_m[2], [3.0, -4.0, 0.0])
    assert not nav.gps_lost[2]


def test_blackout_drops_only_its_link_and_changes_no_other_draw() -> None:
    radio = Radio()
    d = np.array([3.0, 3.0, 3.0])
    plain = Channel(radio, 3, 11)
    dark = Channel(radio, 3, 11)
    n = 400
    ok_plain = np.zeros((n, 3), dtype=bool)
    ok_dark = np.zeros((n, 3), dtype=bool)
    for i in range(n):
        ok_plain[i] = plain.send(i * 100_000_000, d).delivered
        pk = dark.send(i * 100_000_000, d, blackout=np.array([False, True, False]))
        ok_dark[i] = pk.delivered
        if ok_plain[i, 1]:
            assert pk.drop_cause(1) == "blackout"
    np.testing.assert_array_equal(ok_dark[:, [0, 2]], ok_plain[:, [0, 2]])
    assert ok_dark[:, 1].sum() == 0 and ok_plain[:, 1].sum() > 0.6 * n  # ~27 % SINR loss at 3 m
    assert dark.delivered[1] == 0 and dark.sent[1] == n
    links = BroadcastLinks(3, radio, 5)
    links.blackout[2] = True
    assert links.blackout.tolist() == [False, False, True]


def test_a_dead_motor_brings_a_hovering_quad_down_and_a_weak_one_does_not() -> None:
    """Real JSBSim F450: hover at 10 m, then motor 1 dead on vehicle 1, at 70 % on vehicle 2."""
    m = _mission([])
    swarm = JSBSimSwarm(m, seed=0)
    ctl = swarm.controller
    st = swarm.state()
    targets = st.pos_ned_m.copy()
    targets[:, 2] -= 10.0
    for k in range(m.n_vehicles):
        ctl.arm(k)
        ctl.set_position(k, targets[k])
    swarm.step(400 * 8)  # 8 s: up and settled
    st = swarm.state()
    assert np.all(np.abs(st.pos_ned_m[:, 2] - targets[:, 2]) < 0.3)
    swarm.set_motor_thrust_fraction(1, 1, 0.0)
    swarm.set_motor_thrust_fraction(2, 1, 0.7)
    peak_down_mps = 0.0
    for _ in range(30):  # 3 s
        swarm.step(40)
        peak_down_mps = max(peak_down_mps, float(swarm.state().vel_ned_mps[1, 2]))
    st = swarm.state()
    # A quad cannot hover on three motors: it fell the 10 m and hit the ground hard (> 8 m/s),
    # which wrecked it (every motor's thrust 0); 70 % of one motor is within the margin.
    assert peak_down_mps > 8.0, peak_down_mps
    assert swarm.thrust_fraction[1].tolist() == [0.0, 0.0, 0.0, 0.0] and swarm.wrecked.tolist() == [0, 1, 0, 0]
    assert float(np.linalg.norm(st.vel_ned_mps[1])) < 0.01  # the wreck lies where it hit
    assert targets[1, 2] + 9.5 < st.pos_ned_m[1, 2] < targets[1, 2] + 10.1
    assert swarm.thrust_fraction[2].tolist() == [0.7, 1.0, 1.0, 1.0]
    assert abs(st.pos_ned_m[2, 2] - targets[2, 2]) < 1.0
    assert abs(st.pos_ned_m[0, 2] - targets[0, 2]) < 0.3  # the others fly on
