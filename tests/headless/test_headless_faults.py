"""Scripted faults in the headless runner: what it flies, what it refuses (exit 2), same seed same run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fieldbci.errors import FieldbciError
from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission, parse_mission
from fieldbci.scoring.faults import fault_event_sequence
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, read_log

REPO = Path(__file__).resolve().parents[2]


def _mission(faults: list[dict[str, Any]]) -> Mission:
    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    spec["faults"] = faults
    return parse_mission(yaml.safe_dump(spec), source="tiny + faults")


def _fly(mission: Mission, path: Path, policy: str = "expert", max_sim_s: float | None = None) -> Any:
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        result = run_headless(mission, follower_policy=policy, seed=0, log=log, max_sim_s=max_sim_s)
    finally:
        log.close()
    return result, read_log(path)


def test_a_gps_glitch_pulls_a_telemetry_follower_off_its_slot_and_back(tmp_path: Path) -> None:
    """Follower 1 flies on its own estimate ("expert-telemetry"): its fix jumps 2 m east for 4 s at
    the first hover, so it flies 2 m west of its slot, and returns when the glitch ends."""
    glitch = {"kind": "gps_glitch", "vehicle": 1, "at_hover": 0, "duration_s": 4.0, "offset_ned_m": [0.0, 2.0, 0.0]}
    result, data = _fly(_mission([glitch]), tmp_path / "glitch.mcap", "expert-telemetry")
    assert result.completed
    seq = fault_event_sequence(data)
    assert [(k, kind) for _, k, kind in seq] == [(1, "fault_start"), (1, "fault_end"), (1, "touchdown")]
    t0, t1 = seq[0][0], seq[1][0]
    assert t1 - t0 == pytest.approx(4.0, abs=1e-9)
    m, f = data.vehicle(0, "truth"), data.vehicle(1, "truth")
    t = f.t_ns / 1e9
    east = f.vectors("pos_ned_m")[:, 1] - m.vectors("pos_ned_m")[:, 1]  # the master hovers: its slot is fixed
    before = east[(t > t0 - 1.0) & (t < t0)].mean()
    during = east[(t > t0 + 2.5) & (t < t1)].mean()
    after = east[(t > t1 + 2.5) & (t < t1 + 3.0)].mean()
    assert during - before == pytest.approx(-2.0, abs=0.3)  # it believes it is 2 m east of where it is
    assert abs(after - before) < 0.3


def test_same_seed_same_faulted_run(tmp_path: Path) -> None:
    script = [{"kind": "gps_loss", "vehicle": 3, "at_s": 20.0, "duration_s": 8.0},
              {"kind": "wind_gust", "at_s": 21.0, "duration_s": 2.0, "vector_ned_mps": [2.0, 0.0, 0.0]}]
    # Both cut at 35 s of sim time: the faults and the failsafe are over by 28 s.
    a = fault_event_sequence(_fly(_mission(script), tmp_path / "a.mcap", max_sim_s=35.0)[1])
    b = fault_event_sequence(_fly(_mission(script), tmp_path / "b.mcap", max_sim_s=35.0)[1])
    # The GPS-less follower leaves the formation the control step after its fix drops.
    assert a == b and [kind for _, _, kind in a][:3] == ["fault_start", "leave_formation", "fault_start"]
    assert a[1][0] - a[0][0] == pytest.approx(0.05, abs=1e-6)
    fs = [t for t, k, kind in a if kind == "vehicle:failsafe"]
    assert fs and fs[0] - a[0][0] == pytest.approx(6.0, abs=0.06)


def test_faults_need_one_worker_and_bad_faults_exit_2(tmp_path: Path) -> None:
    with pytest.raises(FieldbciError, match="workers=1 only"):
        run_headless(_mission([{"kind": "gps_loss", "vehicle": 1, "at_s": 1.0}]), workers=2)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text()),
                                    "faults": [{"kind": "gcs_link_loss", "vehicle": 7, "at_s": 1.0}]}))
    proc = subprocess.run([sys.executable, "-m", "fieldbci", "sim", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert "faults.0.vehicle: no vehicle 7" in proc.stderr
    assert "Traceback" not in proc.stderr


def _events(data: Any, k: int) -> list[tuple[float, str, str]]:
    ev = data.topic("/events")
    return [(int(t) / 1e9, m["kind"], m["message"]) for t, m in zip(ev.t_ns, ev.messages, strict=True)
            if m.get("vehicle") == k]


def test_a_cut_link_holds_then_returns_home_and_lands(tmp_path: Path) -> None:
    """Follower 3's MAVLink link is cut for 15 s at the first hover: reported lost at once, PX4
    holds it after COM_OF_LOSS_T (1 s), returns it after COM_DL_LOSS_T (10 s) at RTL_RETURN_ALT
    (30 m), and it lands on its own ground position; the trial waits for it."""
    cut = {"kind": "gcs_link_loss", "vehicle": 3, "at_hover": 0, "duration_s": 15.0}
    result, data = _fly(_mission([cut]), tmp_path / "link.mcap")
    assert result.completed
    ev = _events(data, 3)
    t0 = next(t for t, kind, _ in ev if kind == "fault_start")
    after = [(round(t - t0, 2), kind, msg.split(" -> ")[-1]) for t, kind, msg in ev
             if t >= t0 and kind in ("vehicle_lost", "vehicle:failsafe", "vehicle:mode", "fault_end", "touchdown")]
    assert [(dt, kind) for dt, kind, _ in after[:6]] == [
        (0.0, "vehicle_lost"), (1.05, "vehicle:failsafe"), (1.05, "vehicle:mode"), (10.05, "vehicle:failsafe"),
        (10.05, "vehicle:mode"), (15.0, "fault_end")]
    assert after[1][2] == "AUTO_LOITER" and after[3][2] == "AUTO_RTL"
    assert after[6][1:] == ("vehicle:failsafe", "ground station link regained")
    assert after[7][1] == "touchdown" and after[7][0] > 15.0
    truth = data.vehicle(3, "truth")
    t = truth.t_ns / 1e9
    pos = truth.vectors("pos_ned_m")
    hold = (t > t0 + 3.0) & (t < t0 + 10.0)
    assert float(np.ptp(pos[hold], axis=0).max()) < 0.5  # held where the offboard loss left it
    assert float(-pos[:, 2].min()) == pytest.approx(30.0, abs=1.0)  # RTL_RETURN_ALT above home
    ground = data.vehicle(3, "truth").messages[0]["pos_ned_m"]
    assert float(np.hypot(pos[-1, 0] - ground[0], pos[-1, 1] - ground[1])) < 0.5  # home: where it armed


def test_battery_thresholds_land_or_return(tmp_path: Path) -> None:
    """Under BAT_CRIT_THR (7 %) a follower lands where it is at once; under BAT_LOW_THR (15 %) it
    returns home (RTL) and lands there; the others fly on."""
    script = [{"kind": "battery_drop", "vehicle": 1, "at_hover": 0, "remaining": 0.05},
              {"kind": "battery_drop", "vehicle": 2, "at_hover": 0, "remaining": 0.12}]
    result, data = _fly(_mission(script), tmp_path / "battery.mcap")
    assert result.completed
    for k, what, mode in ((1, "battery critical: 5.0% left", "AUTO_LAND"), (2, "battery low: 12.0% left", "AUTO_RTL")):
        ev = _events(data, k)
        t0 = next(t for t, kind, _ in ev if kind == "fault_start")
        fs = next((t, msg) for t, kind, msg in ev if kind == "vehicle:failsafe")
        assert fs == (t0, f"{what} -> {mode}")  # at once: the same control step
        out = next((t, msg) for t, kind, msg in ev if kind == "failsafe")
        assert out[0] == t0 and out[1].endswith("LAND" if k == 1 else "RETURN_TO_LAUNCH")
        assert any(kind == "touchdown" for _, kind, _ in ev)
    p1, p2 = data.vehicle(1, "truth").vectors("pos_ned_m"), data.vehicle(2, "truth").vectors("pos_ned_m")
    g2 = data.vehicle(2, "truth").messages[0]["pos_ned_m"]
    assert float(np.hypot(p2[-1, 0] - g2[0], p2[-1, 1] - g2[1])) < 0.5  # RTL: landed at home
    t1 = data.vehicle(1, "truth").t_ns / 1e9
    t_fault = next(t for t, kind, _ in _events(data, 1) if kind == "fault_start")
    at_fault = p1[int(np.searchsorted(t1, t_fault))]
    assert float(np.hypot(*(p1[-1, :2] - at_fault[:2]))) < 1.0  # critical: landed where it was


def test_a_wind_gust_pushes_every_vehicle_and_the_controllers_recover(tmp_path: Path) -> None:
    """8 m/s from the west for 3 s at the first hover: JSBSim's wind moves every hovering vehicle
    east (the F450's small drag: about 0.6 N) until its position loop takes it back; the same
    seed without the gust stays put. (Hover anchors: the same sim times in both runs.)"""
    gust = {"kind": "wind_gust", "at_hover": 0, "duration_s": 3.0, "vector_ned_mps": [0.0, 8.0, 0.0]}
    _, calm = _fly(_mission([{**gust, "vector_ned_mps": [0.0, 0.0, 0.0]}]), tmp_path / "calm.mcap")
    result, data = _fly(_mission([gust]), tmp_path / "gust.mcap")
    assert result.completed
    seq = fault_event_sequence(data)
    assert [(k, kind) for _, k, kind in seq] == [(None, "fault_start"), (None, "fault_end")]
    t0 = seq[0][0]
    assert fault_event_sequence(calm)[0][0] == t0

    def east_m(d: Any, k: int) -> tuple[Any, Any]:
        tr = d.vehicle(k, "truth")
        return tr.t_ns / 1e9, tr.vectors("pos_ned_m")[:, 1]

    for k in range(4):
        (t, windy), (t_calm, still) = east_m(data, k), east_m(calm, k)
        n = min(len(t), len(t_calm))
        assert np.array_equal(t[:n], t_calm[:n])
        diff = windy[:n] - still[:n]  # the same flight but for the wind
        assert np.abs(diff[t[:n] < t0]).max() == 0.0
        during = diff[(t[:n] > t0) & (t[:n] < t0 + 3.0)]
        assert 0.05 < during.max() < 1.0, (k, during.max())  # blown downwind, held against it


def _fly_deaf_follower_1(tmp_path: Path, spec: dict[str, Any], source: str) -> tuple[Any, list[float]]:
    """Fly `spec` (a tiny variant with follower 1 blacked out, swarm.link_timeout_s 1 s) headless with
    the broadcast-fed law; (its log, the times of the fault's start, the hold, its end and the
    rejoin), checking that those four records come first, in that order."""
    from test_runner import BroadcastFollower

    mission = parse_mission(yaml.safe_dump(spec), source=source)
    path = tmp_path / "blackout.mcap"
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        assert run_headless(mission, follower_policy=BroadcastFollower(), seed=0, log=log).completed
    finally:
        log.close()
    data = read_log(path)
    seq = fault_event_sequence(data)
    assert [(k, kind) for _, k, kind in seq[:4]] == [(1, "fault_start"), (1, "link_timeout"), (1, "fault_end"),
                                                     (1, "link_regained")], seq
    return data, [t for t, _, _ in seq[:4]]


def test_a_follower_without_broadcasts_in_the_cruise_keeps_up_with_the_flight_plan(tmp_path: Path) -> None:
    """Follower 1 hears nothing for 5 s from 1.5 s into the cruise (swarm.link_timeout_s 1 s): the
    fallback flies it to where the flight plan puts its slot, so it keeps up with the master
    (about 30 m on by the end) instead of waiting where the slot was at the timeout, and rejoins
    when broadcasts return; nobody comes within the minimum separation."""
    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    spec["path"]["spiral"]["turns"] = 1.0  # a first leg of about 14 s
    spec["path"]["hover_points"] = [{"at": 0.5, "hover_s": 2.0}, {"at": 1.0, "hover_s": 2.0}]
    spec["swarm"]["link_timeout_s"] = 1.0
    spec["faults"] = [{"kind": "radio_blackout", "vehicle": 1, "at_s": 18.0, "duration_s": 5.0}]
    data, (t_start, t_hold, t_end, t_back) = _fly_deaf_follower_1(tmp_path, spec, "tiny, one turn + blackout in the cruise")
    score, series = score_data(data, with_series=True)
    assert series is not None and t_start > score["phases_s"]["cruise_start"] + 1.0  # in the cruise
    assert score["phases_s"]["hovers"][0][0] > t_end + 2.0  # and the whole outage before hover 0
    t_s = series.t_ns / 1e9
    during = (t_s >= t_hold) & (t_s <= t_end)
    assert float(series.error_m[during, 0].max()) < 5.0  # a frozen slot is 9 m/s x 4 s behind by the end
    ev = next(m for m in data.topic("/events").messages if m["kind"] == "link_timeout")
    assert "flight plan" in ev["message"]
    frozen = np.array([float(x) for x in ev["message"].split("NED (")[1].split(")")[0].split(",")])
    truth = data.vehicle(1, "truth")
    at_end = truth.vectors("pos_ned_m")[np.searchsorted(truth.t_ns / 1e9, t_end)]
    assert float(np.linalg.norm(at_end - frozen)) > 25.0
    after = (t_s > t_back + 2.0) & (t_s < t_back + 5.0)
    assert float(series.error_m[after, 0].max()) < 2.0  # back on its policy, on its slot
    assert score["separation_violations"] == 0 and score["min_separation_m"] >= 1.5


def test_a_pushed_follower_s_policy_sees_its_own_previous_action(tmp_path: Path) -> None:
    """Follower 3's link is cut at the first hover: the others' commands are pushed out of its
    keep-clear column. Every view a policy gets carries, as its previous action, what that policy
    returned the step before, never the pushed command that flew (training has no push)."""
    from test_runner import BroadcastFollower

    class Recorder(BroadcastFollower):
        def __init__(self) -> None:
            super().__init__()
            self.out: list[np.ndarray] = []

        def act(self, views: Any) -> Any:
            a = super().act(views)
            self.out.append(np.array(a))
            return a

    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    spec["swarm"]["slot_spacing_m"] = 2.0  # neighbours inside the cut vehicle's 3 m column
    spec["faults"] = [{"kind": "gcs_link_loss", "vehicle": 3, "at_hover": 0, "duration_s": 15.0}]
    mission = parse_mission(yaml.safe_dump(spec), source="tiny + link cut")
    path = tmp_path / "push.mcap"
    policy = Recorder()
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        assert run_headless(mission, follower_policy=policy, seed=0, log=log).completed
    finally:
        log.close()
    data = read_log(path)
    pushed = {int(m["vehicle"]) for m in data.topic("/events").messages if m["kind"] == "keep_clear"} - {0}
    assert pushed, "no follower was pushed: the test shows nothing"
    nf = mission.n_followers
    prev = np.array([v.prev_action_ned_mps for v in policy.seen]).reshape(-1, nf, 3)
    own = np.array(policy.out)
    assert prev.shape == own.shape
    assert np.array_equal(prev[1:], own[:-1])
    # And the push was real: at some steps what flew for a pushed follower was not its policy's.
    t_steps = np.array([v.t_ns for v in policy.seen[::nf]])
    for k in pushed:
        sp = data.topic(f"/uav{k}/setpoint")
        by_t = {int(t): m["vel_ned_mps"] for t, m in zip(sp.t_ns, sp.messages, strict=True) if m["vel_ned_mps"] is not None}
        diffs = [float(np.linalg.norm(np.array(by_t[int(t)]) - own[j, k - 1])) for j, t in enumerate(t_steps)
                 if int(t) in by_t]
        assert len(diffs) > 100 and max(diffs) > 0.1, (k, len(diffs), max(diffs, default=0.0))
