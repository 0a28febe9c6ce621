"""Scripted faults through the real stack (shim vehicles in their own process, MAVSDK, lockstep,
MCAP, score) on missions/tiny.yaml, and the same scripts in the headless runner.

Script A: follower 2 loses GPS, follower 1 hears no broadcast, a side gust, all at the first
hover. PX4's reaction to the GPS loss (land once the estimate is invalid: EKF2_NOAID_TOUT 5 s
+ COM_POS_FS_DELAY 1 s) must come at 6 s, the follower must land and leave the formation, and
the headless runner must give the same event sequence.
Script B: follower 3's battery drops below BAT_CRIT_THR (land at once), at the second hover
follower 1 loses motor 2 (it falls: no PX4 reaction exists) and follower 2's autopilot dies.
Script C: follower 3's MAVLink link is cut (hold, then NAV_DLL_ACT), follower 1's fix jumps.
Scripts B and C headless give the same event sequence as in SITL.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fieldbci.api import Trial, TrialResult
from fieldbci.core.rates import GPS_FIX_HZ
from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission, parse_mission
from fieldbci.scoring import score_log
from fieldbci.scoring.faults import fault_event_sequence
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, FlightLogData, read_log

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
SCRIPT_A = [
    {"kind": "gps_loss", "vehicle": 2, "at_hover": 0, "duration_s": 10.0},
    {"kind": "radio_blackout", "vehicle": 1, "at_hover": 0, "duration_s": 3.0},
    {"kind": "wind_gust", "at_hover": 0, "duration_s": 3.0, "vector_ned_mps": [0.0, 3.0, 0.0]},
]
SCRIPT_B = [
    {"kind": "battery_drop", "vehicle": 3, "at_hover": 0, "remaining": 0.05},
    {"kind": "motor_failure", "vehicle": 1, "at_hover": 1, "motor": 2, "thrust_fraction": 0.0},
    {"kind": "vehicle_crash", "vehicle": 2, "at_hover": 1},
]
CONTROL_S = 0.05  # one control step: SITL applies a hover-anchored fault at the step after the hover starts


def _mission(faults: list[dict[str, Any]]) -> Mission:
    spec = yaml.safe_load((MISSIONS / "tiny.yaml").read_text())
    spec["faults"] = faults
    return parse_mission(yaml.safe_dump(spec), source="tiny + faults")


def _sitl(mission: Mission, log_path: Path) -> TrialResult:
    async def main() -> TrialResult:
        async with Trial(mission, policy="expert", speed=math.inf, seed=0, base_port=0, log_path=log_path,
                         vehicles="process") as trial:
            return await trial.run()

    return asyncio.run(main())


def _headless(mission: Mission, log_path: Path) -> None:
    log = FlightLog.create(log_path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        assert run_headless(mission, follower_policy="expert", seed=0, log=log).completed
    finally:
        log.close()


def _events(path: Path) -> list[dict[str, Any]]:
    ev = read_log(path).topic("/events")
    return [{**m, "t_s": int(t) / 1e9} for t, m in zip(ev.t_ns, ev.messages, strict=True)]


def _relative(seq: list[tuple[float, int | None, str]]) -> list[tuple[float, int | None, str]]:
    t0 = seq[0][0]
    return [(round(t - t0, 3), k, kind) for t, k, kind in seq]


def test_gps_loss_blackout_and_gust_in_sitl_match_the_headless_runner(tmp_path: Path) -> None:
    mission = _mission(SCRIPT_A)
    sitl_log, hl_log = tmp_path / "sitl.mcap", tmp_path / "headless.mcap"
    result = _sitl(mission, sitl_log)
    assert result.completed, result.summary()
    # The GPS-less follower landed on its own failsafe; everyone is on the ground.
    assert result.landed == {0: True, 1: True, 2: True, 3: True}, result.summary()
    assert [(f.k, f.kind) for f in result.failures] == [(2, "failsafe")]
    data = read_log(sitl_log)
    assert not data.truncated

    events = _events(sitl_log)
    start = next(e for e in events if e["kind"] == "fault_start" and e["vehicle"] == 2)
    failsafe = next(e for e in events if e["kind"] == "vehicle:failsafe" and e["vehicle"] == 2)
    assert failsafe["message"].startswith("position estimate invalid") and failsafe["message"].endswith("-> AUTO_LAND")
    assert failsafe["t_s"] - start["t_s"] == pytest.approx(6.0, abs=0.1)  # EKF2_NOAID_TOUT + COM_POS_FS_DELAY
    assert any(e["kind"] == "vehicle:mode" and e["vehicle"] == 2 and "-> AUTO_LAND (failsafe position" in e["message"]
               for e in events)
    touchdown = next(e for e in events if e["kind"] == "touchdown" and e["vehicle"] == 2)
    assert 0.0 < touchdown["t_s"] - failsafe["t_s"] < 20.0  # ~11 m down at PX4's landing speed
    # It landed gently, where it lost GPS (PX4 descends in place), and stayed out of the formation.
    assert float(touchdown["message"].split(" at ")[1].split(" m/s")[0]) < 1.5

    # The blackout: follower 1 heard nothing for its 3 s, and did before and after.
    radio = data.topic("/radio")
    t_r = radio.t_ns / 1e9
    rx = radio.column("receiver")
    drop = [m["drop"] for m in radio.messages]
    delivered = radio.column("delivered")
    b0 = next(e["t_s"] for e in events if e["kind"] == "fault_start" and e["vehicle"] == 1)
    b1 = next(e["t_s"] for e in events if e["kind"] == "fault_end" and e["vehicle"] == 1)
    during = [i for i in range(len(rx)) if rx[i] == 1 and b0 <= t_r[i] < b1]
    assert len(during) >= 25  # 10 Hz for ~3 s
    assert not any(delivered[i] for i in during)
    assert sum(drop[i] == "blackout" for i in during) > 0.6 * len(during)  # the rest: SINR outages first
    assert any(delivered[i] for i in range(len(rx)) if rx[i] == 1 and t_r[i] >= b1)

    # Nobody came closer than the mission's minimum separation (1.5 m) to anyone.
    score = score_log(sitl_log)
    assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5, score["min_separation_m"]
    assert score["per_vehicle"][3]["faults"] == [] and score["per_vehicle"][3]["min_separation_m"] >= 1.5
    assert [row["faults"] for row in score["per_vehicle"]] == [[], [1], [0], []]
    gps = score["faults"][0]
    assert (gps["kind"], gps["vehicles"], gps["outcome"], gps["unexpected_failures"]) == \
        ("gps_loss", [2], {"2": "touchdown"}, [])
    assert gps["failsafe_after_s"] == pytest.approx(6.0, abs=0.1) and gps["closest_m"] >= 1.5
    assert not score["complete"]  # a follower left the trial: never a good run, even when scripted

    # The same script headless: the same records in the same order, at the same times after the
    # faults started (one control step apart; the final landings fly differently).
    _headless(mission, hl_log)
    sitl_seq, hl_seq = _relative(fault_event_sequence(data)), _relative(fault_event_sequence(read_log(hl_log)))
    assert [(k, kind) for _, k, kind in sitl_seq] == [(k, kind) for _, k, kind in hl_seq] == [
        (2, "fault_start"), (1, "fault_start"), (None, "fault_start"), (2, "leave_formation"), (1, "fault_end"),
        (None, "fault_end"), (2, "vehicle:failsafe"), (2, "failsafe"), (2, "fault_end"), (2, "touchdown"),
        (1, "touchdown")]
    for (ts, k, kind), (th, _, _) in zip(sitl_seq, hl_seq, strict=True):
        # The follower sees its fix drop at once headless, at its next GPS_RAW_INT (5 Hz) in SITL.
        tol = {"touchdown": 1.0 if k == 2 else 5.0, "leave_formation": 1 / GPS_FIX_HZ + 2 * CONTROL_S}.get(
            kind, 2 * CONTROL_S)
        assert ts == pytest.approx(th, abs=tol), (k, kind, ts, th)


def test_battery_drop_dead_motor_and_dead_autopilot_in_sitl(tmp_path: Path) -> None:
    mission = _mission(SCRIPT_B)
    log_path = tmp_path / "sitl.mcap"
    result = _sitl(mission, log_path)
    assert result.completed, result.summary()
    assert {f.k: f.kind for f in result.failures} == {1: "crashed", 2: "vehicle_lost", 3: "failsafe"}
    # The battery follower landed; the two wrecks cannot land; the master came home.
    assert result.landed == {0: True, 1: False, 2: False, 3: True}, result.summary()
    events = _events(log_path)

    def first(kind: str, k: int) -> dict[str, Any]:
        return next(e for e in events if e["kind"] == kind and e["vehicle"] == k)

    bat = first("vehicle:failsafe", 3)
    assert bat["message"].startswith("battery critical: 5.0% left -> AUTO_LAND")  # BAT_CRIT_THR 7 %
    assert bat["t_s"] - first("fault_start", 3)["t_s"] <= CONTROL_S  # PX4 acts at once
    assert first("touchdown", 3)["t_s"] > bat["t_s"]
    motor = first("fault_start", 1)["t_s"]
    # Three motors cannot hold a quad: it falls ~11 m and hits the ground within 3 s.
    crash = first("crashed", 1)
    assert 0.5 < crash["t_s"] - motor < 3.0 and float(crash["message"].split(" at ")[1].split(" m/s")[0]) > 8.0
    # The dead autopilot: its controller reports it lost within a control step of sim time,
    # the wreck hits the ground, and the dead autopilot itself says nothing more.
    dead = first("fault_start", 2)["t_s"]
    assert first("vehicle_lost", 2)["t_s"] - dead <= 2 * CONTROL_S
    assert 0.5 < first("crashed", 2)["t_s"] - dead < 3.0
    assert not [e for e in events if e["vehicle"] == 2 and e["kind"].startswith("vehicle:") and e["t_s"] > dead
                and e["kind"] != "vehicle:radio"]
    score = score_log(log_path)
    assert score["separation_violations"] == 0 and score["per_vehicle"][0]["min_separation_m"] >= 1.5
    assert [f["outcome"] for f in score["faults"]] == [{"3": "touchdown"}, {"1": "crashed"}, {"2": "crashed"}]
    assert all(f["unexpected_failures"] == [] for f in score["faults"])

    # The same script headless (its battery is the shim's model, its thresholds PX4's): the same
    # records per vehicle, at the same times after each fault (the falls and landings within 0.5 s).
    hl_log = tmp_path / "headless.mcap"
    _headless(mission, hl_log)
    hl_seq = fault_event_sequence(read_log(hl_log))
    sitl_seq = fault_event_sequence(read_log(log_path))
    for k in (1, 2, 3):
        mine_s, mine_h = [x for x in sitl_seq if x[1] == k], [x for x in hl_seq if x[1] == k]
        assert [kind for _, _, kind in mine_s] == [kind for _, _, kind in mine_h], (k, mine_s, mine_h)
        for (ts, _, kind), (th, _, _) in zip(_relative(mine_s), _relative(mine_h), strict=True):
            assert ts == pytest.approx(th, abs=2 * CONTROL_S if kind.startswith(("fault", "vehicle", "failsafe"))
                                       else 0.5), (k, kind, ts, th)


def test_gcs_link_loss_holds_then_returns_and_a_gps_glitch_moves_the_estimate(tmp_path: Path) -> None:
    """Follower 3's MAVLink link is cut for 15 s: its controller reports it lost, PX4's offboard
    loss holds it (COM_OF_LOSS_T 1 s), its link loss sends it home (COM_DL_LOSS_T 10 s,
    NAV_DLL_ACT = RTL) and the trial waits for it to land. Follower 1's fix jumps 2 m east for 3 s."""
    mission = _mission([
        {"kind": "gcs_link_loss", "vehicle": 3, "at_hover": 0, "duration_s": 15.0},
        {"kind": "gps_glitch", "vehicle": 1, "at_hover": 0, "duration_s": 3.0, "offset_ned_m": [0.0, 2.0, 0.0]},
    ])
    log_path = tmp_path / "sitl.mcap"
    result = _sitl(mission, log_path)
    assert result.completed, result.summary()
    assert result.landed == {0: True, 1: True, 2: True, 3: True}, result.summary()  # 3 came home on RTL
    assert [(f.k, f.kind) for f in result.failures] == [(3, "vehicle_lost")]
    events = _events(log_path)
    cut = next(e["t_s"] for e in events if e["kind"] == "fault_start" and e["vehicle"] == 3)
    lost = next(e["t_s"] for e in events if e["kind"] == "vehicle_lost" and e["vehicle"] == 3)
    assert lost - cut <= 2 * CONTROL_S
    fs = [(e["t_s"] - cut, e["message"]) for e in events if e["kind"] == "vehicle:failsafe" and e["vehicle"] == 3]
    assert fs[0][1].startswith("offboard loss") and fs[0][1].endswith("-> AUTO_LOITER")
    assert fs[0][0] == pytest.approx(1.0, abs=0.1)
    assert fs[1][1].startswith("GCS link loss") and fs[1][1].endswith("-> AUTO_RTL")
    assert fs[1][0] == pytest.approx(10.0, abs=0.1)
    assert fs[2][1] == "ground station link regained" and fs[2][0] > 15.0
    touchdown = next(e["t_s"] for e in events if e["kind"] == "touchdown" and e["vehicle"] == 3)
    assert touchdown - cut > 15.0
    score = score_log(log_path)
    assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5
    assert score["per_vehicle"][2]["faults"] == [] and score["per_vehicle"][2]["min_separation_m"] >= 1.5

    # The same script headless: the same records, the link-loss failsafes at the same times
    # after the cut (PX4's "link regained" waits for the next 1 Hz heartbeat in SITL; the
    # return home flies the same navigator rules on different physics: within 2 s).
    hl_log = tmp_path / "headless.mcap"
    _headless(mission, hl_log)
    sitl_seq, hl_seq = _relative(fault_event_sequence(read_log(log_path))), \
        _relative(fault_event_sequence(read_log(hl_log)))
    assert [(k, kind) for _, k, kind in sitl_seq] == [(k, kind) for _, k, kind in hl_seq] == [
        (3, "fault_start"), (1, "fault_start"), (3, "vehicle_lost"), (3, "vehicle:failsafe"), (1, "fault_end"),
        (3, "vehicle:failsafe"), (3, "fault_end"), (3, "vehicle:failsafe"), (1, "touchdown"), (3, "touchdown")]
    for i, ((ts, k, kind), (th, _, _)) in enumerate(zip(sitl_seq, hl_seq, strict=True)):
        if i == 7:  # "link regained": SITL's next ground-station heartbeat (wall clock) after the link is back
            assert ts >= th == pytest.approx(15.0, abs=2 * CONTROL_S), (k, kind, ts, th)
            continue
        tol = {8: 5.0, 9: 2.0}.get(i, 2 * CONTROL_S)
        assert ts == pytest.approx(th, abs=tol), (i, k, kind, ts, th)

    # The glitch: what follower 1's controller was told minus the truth, east axis.
    data = read_log(log_path)
    tel, truth = data.vehicle(1, "telemetry"), data.vehicle(1, "truth")
    g0 = next(e["t_s"] for e in events if e["kind"] == "fault_start" and e["vehicle"] == 1)
    g1 = next(e["t_s"] for e in events if e["kind"] == "fault_end" and e["vehicle"] == 1)
    est, true = tel.vectors("pos_ned_m"), truth.vectors("pos_ned_m")

    def east_error(a_s: float, b_s: float) -> float:
        sel = [i for i, t in enumerate(tel.t_ns / 1e9) if a_s <= t < b_s]
        j = [int(np.searchsorted(truth.t_ns, tel.t_ns[i])) for i in sel]
        return float(np.mean([est[i, 1] - true[min(jj, len(true) - 1), 1] for i, jj in zip(sel, j, strict=True)]))

    assert abs(east_error(g0 - 3.0, g0)) < 0.5
    assert east_error(g0 + 0.5, g1) == pytest.approx(2.0, abs=0.6)
    assert abs(east_error(g1 + 1.0, g1 + 4.0)) < 0.6


class BroadcastFollower:
    """A non-privileged follower: the expert law on the newest delivered broadcast, extrapolated
    by its age (what a follower without a link would otherwise keep doing)."""

    algo = "test-broadcast"
    sha256 = ""

    def reset(self, n_followers: int) -> None:
        return None

    def act(self, views: Any) -> Any:
        from fieldbci.mission.formation import expert_follower_velocity

        out = np.zeros((len(views), 3))
        for i, v in enumerate(views):
            b = v.last_broadcast
            if b is None:
                continue
            m_pos = np.array(b.pos_ned_m) + np.array(b.vel_ned_mps) * v.broadcast_age_s
            out[i] = expert_follower_velocity(m_pos[None], np.array([b.yaw_rad]), np.zeros(1),
                                              np.array([b.vel_cmd_ned_mps]), np.array([[v.pos_ned_m]]),
                                              np.array([v.slot_offset_frd_m]))[0, 0]
        return out


def _fly_sitl_and_headless(mission: Mission, tmp_path: Path) -> tuple[Path, Path]:
    """The broadcast-fed law on `mission` through the whole SITL stack and headless, seed 0, each
    completed without a failure: (SITL log, headless log)."""
    sitl_log, hl_log = tmp_path / "sitl.mcap", tmp_path / "headless.mcap"

    async def main() -> TrialResult:
        async with Trial(mission, policy=BroadcastFollower(), speed=math.inf, seed=0, base_port=0,
                         log_path=sitl_log) as trial:
            return await trial.run()

    result = asyncio.run(main())
    assert result.completed and result.failures == [], result.summary()
    log = FlightLog.create(hl_log, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        assert run_headless(mission, follower_policy=BroadcastFollower(), seed=0, log=log).completed
    finally:
        log.close()
    return sitl_log, hl_log


def _fallback_head(data: FlightLogData) -> list[tuple[float, int | None, str]]:
    """The fault's own records and follower 1's first hold and rejoin (a natural outage of more
    than the timeout later may hold it again: the radio is not the same draw on both sides)."""
    seq = fault_event_sequence(data)
    head = seq[:4]
    assert [(k, kind) for _, k, kind in head] == [(1, "fault_start"), (1, "link_timeout"), (1, "fault_end"),
                                                  (1, "link_regained")], seq
    return head


def test_a_follower_without_broadcasts_holds_its_slot_and_rejoins(tmp_path: Path) -> None:
    """swarm.link_timeout_s = 1 s; follower 1 hears nothing for 4 s from the first hover (made
    6 s long here, so the whole outage falls in it): 1 s later it holds its slot where the flight
    plan puts it (in a hover: where the master hovers), the broadcasts return and it rejoins.
    Headless and SITL alike. (In the cruise the plan's slot moves on: `tests/faults/test_fallback.py`
    and the headless test of a blackout in the cruise.)"""
    spec = yaml.safe_load((MISSIONS / "tiny.yaml").read_text())
    spec["path"]["hover_points"][0]["hover_s"] = 6.0
    spec["swarm"]["link_timeout_s"] = 1.0
    spec["faults"] = [{"kind": "radio_blackout", "vehicle": 1, "at_hover": 0, "duration_s": 4.0}]
    mission = parse_mission(yaml.safe_dump(spec), source="tiny + blackout")
    seqs = []
    for path in _fly_sitl_and_headless(mission, tmp_path):
        data = read_log(path)
        head = _fallback_head(data)
        t0, t_hold, t_end, t_back = (t for t, _, _ in head)
        # The newest broadcast was sent at most a step before the blackout; the hold comes once it is
        # older than 1 s, checked each control step.
        assert 0.0 < t_hold - t0 <= 1.0 + 2 * CONTROL_S + 1e-6
        assert 0.0 <= t_back - t_end < 0.5  # the first broadcast delivered after it
        seqs.append([round(t - t0, 3) for t, _, _ in head])
        # While it held, it stayed on the held point (the plan keeps the master in its hover).
        ev = next(m for m in data.topic("/events").messages if m["kind"] == "link_timeout")
        hold = np.array([float(x) for x in ev["message"].split("NED (")[1].split(")")[0].split(",")])
        truth = data.vehicle(1, "truth")
        t_s = truth.t_ns / 1e9
        sel = (t_s > t_hold + 2.0) & (t_s < t_back)
        assert sel.sum() > 20
        # 0.8 m: the law flies on its own GPS estimate (0.3 m per axis, slowly correlated) to a
        # point printed to 0.1 m; a slot that moved on with a cruising master would be metres away.
        assert float(np.linalg.norm(truth.vectors("pos_ned_m")[sel] - hold, axis=1).max()) < 0.8
        score = score_log(path)
        assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5, score["min_separation_m"]
        assert score["per_vehicle"][1]["max_position_error_m"] < 6.0  # it rejoined; it did not fly off
    # The hold and the blackout's end agree between the runners; the first broadcast delivered
    # after it (t_back, checked above in each) depends on the fading draws, which the SITL world
    # takes from the POMDP's radio stream and the headless runner from its own.
    assert seqs[0][:3] == pytest.approx(seqs[1][:3], abs=0.2), seqs


def test_a_dead_master_sends_every_follower_home(tmp_path: Path) -> None:
    """The master's autopilot dies at the second hover: the trial aborts the mission, every
    follower comes home and lands, none is left in the air; headless does the same."""
    mission = _mission([{"kind": "vehicle_crash", "vehicle": 0, "at_hover": 1}])
    sitl_log, hl_log = tmp_path / "sitl.mcap", tmp_path / "headless.mcap"
    result = _sitl(mission, sitl_log)
    assert not result.completed and result.aborted
    assert result.landed == {0: False, 1: True, 2: True, 3: True}, result.summary()
    log = FlightLog.create(hl_log, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        hl = run_headless(mission, follower_policy="expert", seed=0, log=log)
    finally:
        log.close()
    assert not hl.completed
    for path in (sitl_log, hl_log):
        data = read_log(path)
        assert not data.truncated
        assert [(k, kind) for _, k, kind in fault_event_sequence(data)] == [
            (0, "fault_start"), (0, "vehicle_lost"), (0, "crashed")]
        events = _events(path)
        abort = next(e for e in events if e["kind"] == "abort")
        assert "master" in abort["message"]
        for k in (1, 2, 3):
            assert data.vehicle(k, "truth").messages[-1]["on_ground"], (path.name, k)
        score = score_log(path)
        assert not score["complete"] and score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5
        assert score["faults"][0]["outcome"] == {"0": "crashed"}


def test_a_follower_deaf_through_a_hovers_end_leaves_it_with_the_formation_in_sitl(tmp_path: Path) -> None:
    """Headless and through the real stack: follower 1 deaf for 8 s from the start of hover 0
    (swarm.link_timeout_s 1 s) holds its hover slot while the master hovers, sees the other
    followers (their telemetry; headless: their state) leave with the master and flies the plan
    on with them, instead of holding until the settle timeout (10 s here) while the master flies
    off; headless and SITL give the same event sequence."""
    spec = yaml.safe_load((MISSIONS / "tiny.yaml").read_text())
    spec["path"]["spiral"]["turns"] = 1.0
    spec["swarm"]["link_timeout_s"] = 1.0
    spec["faults"] = [{"kind": "radio_blackout", "vehicle": 1, "at_hover": 0, "duration_s": 8.0}]
    mission = parse_mission(yaml.safe_dump(spec), source="tiny, one turn + blackout over hover 0's end")
    seqs = []
    sitl_log, headless_log = _fly_sitl_and_headless(mission, tmp_path)
    for path in (sitl_log, headless_log):
        data = read_log(path)
        head = _fallback_head(data)
        t0, t_hold, t_end, _ = (t for t, _, _ in head)
        seqs.append([round(t - t0, 3) for t, _, _ in head])
        score = score_log(path)
        hover_end_s = score["phases_s"]["hovers"][0][1]
        assert t_hold < hover_end_s < t_end - 2.0  # the master left while follower 1 was deaf
        _, series = score_data(data, with_series=True)
        assert series is not None
        t_s = series.t_ns / 1e9
        if path == headless_log:
            # The headless runner's checks (until session 17 a headless test of its own flew this
            # very flight): the timeout names the hover, and follower 1 held its slot while the
            # master hovered, as the plan placed it from the last cruise broadcast (which carries
            # the master's lag behind its carrot into the hover: about 1.5 m).
            ev = next(m for m in data.topic("/events").messages if m["kind"] == "link_timeout")
            assert "hover 0" in ev["message"], ev
            hovering = (t_s > t_hold + 0.5) & (t_s < hover_end_s)
            assert float(series.error_m[hovering, 0].max()) < 2.0
        gone = (t_s > hover_end_s) & (t_s <= t_end)
        assert gone.sum() > 20
        # It kept up with its slot, which ran about 8 m on from the hover by the blackout's end at
        # the plan's 1.5 m/s^2 (a follower holding at the hover point would be that far off it).
        assert float(series.error_m[gone, 0].max()) < 3.0
        assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5
    assert seqs[0] == pytest.approx(seqs[1], abs=0.3), seqs
