"""Followers that fail mid-flight are reported and the trial finishes with the others, on a
short five-follower spiral through the real stack: vehicle 1's policy climbs out of the
geofence (the vehicle fails safe into HOLD), vehicle 2's policy flies it into the ground (the
world wrecks it), vehicle 3 stops answering MAVLink (`silence`), vehicle 4's policy raises.
Vehicle 5 flies the whole mission in formation."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from fieldbci.api import Trial, TrialResult
from fieldbci.controllers.clock import sleep_until
from fieldbci.core.records import FollowerView
from fieldbci.core.units import s_to_ns
from fieldbci.mission import Mission, parse_mission
from fieldbci.mission.formation import expert_follower_velocity
from fieldbci.telemetry import read_log

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
FAIL_AFTER_STEPS = 60
CLIMB_AFTER_STEPS = 20
CLIMBER, DIVER, SILENT, CRASHER = 1, 2, 3, 4  # vehicle indices (follower index + 1)
DIVE_NED_MPS = (6.0, 0.0, 2.0)  # 6 m/s along the ground, 2 m/s down: no landing moves so


def _short_spiral5() -> Mission:
    spec = yaml.safe_load((MISSIONS / "spiral_5.yaml").read_text())
    spec["name"] = "spiral-5-short"
    spec["path"]["spiral"].update(turns=0.3, end_radius_m=32.0, end_alt_m=22.0)
    spec["path"]["hover_points"] = [{"at": 0.5, "hover_s": 3.0}, {"at": 1.0, "hover_s": 2.0}]
    spec["path"]["settle_timeout_s"] = 10.0
    spec["geofence"]["max_alt_m"] = 36.0  # above every transit layer, below a runaway climb
    return parse_mission(yaml.safe_dump(spec), source="spiral_5 (short)")


class BroadcastFollower:
    """A non-privileged follower: the expert law on the newest delivered broadcast,
    extrapolated by its age. The CRASHER's copy raises after a while; the CLIMBER's climbs;
    the DIVER's flies into the ground."""

    algo = "test-broadcast"
    sha256 = ""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, n_followers: int) -> None:
        self.calls = 0

    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]:
        self.calls += 1
        out = np.zeros((len(views), 3))
        for i, v in enumerate(views):
            if v.follower_index == CRASHER - 1 and self.calls > FAIL_AFTER_STEPS:
                raise RuntimeError("simulated policy crash")
            if v.follower_index == CLIMBER - 1 and self.calls > CLIMB_AFTER_STEPS:
                out[i] = (0.0, 0.0, -4.0)  # straight up, through the fence
                continue
            if v.follower_index == DIVER - 1 and self.calls > CLIMB_AFTER_STEPS:
                out[i] = DIVE_NED_MPS
                continue
            b = v.last_broadcast
            if b is None:
                continue
            m_pos = np.array(b.pos_ned_m) + np.array(b.vel_ned_mps) * v.broadcast_age_s
            out[i] = expert_follower_velocity(
                m_pos[None], np.array([b.yaw_rad]), np.zeros(1), np.array([b.vel_cmd_ned_mps]),
                np.array([[v.pos_ned_m]]), np.array([v.slot_offset_frd_m]),
            )[0, 0]
        return out


def test_failsafe_silence_and_crashed_policy_are_reported_and_the_rest_finish(tmp_path: Path) -> None:
    log_path = tmp_path / "failures.mcap"

    async def main() -> TrialResult:
        mission = _short_spiral5()
        async with Trial(mission, policy=BroadcastFollower(), speed=math.inf, log_path=log_path,
                         base_port=0) as trial:
            fleet = trial.fleet
            assert fleet is not None

            async def saboteur() -> None:
                async with asyncio.timeout(60.0):
                    await fleet.cruise_started.wait()
                    await sleep_until(trial.truth, trial.truth.now_ns() + s_to_ns(3.0))  # 3 s into the spiral
                trial.silence(SILENT)

            async with asyncio.TaskGroup() as tg:
                tg.create_task(saboteur())
                result = await trial.run()
            return result

    result = asyncio.run(main())
    assert result.completed, result.summary()
    kinds = {f.k: f.kind for f in result.failures}
    assert kinds == {CLIMBER: "failsafe", DIVER: "crashed", SILENT: "vehicle_lost", CRASHER: "policy_failed"}, \
        result.summary()
    assert "simulated policy crash" in next(f.message for f in result.failures if f.k == CRASHER)
    # The wreck is named as the headless runner names it, with the speed it was flown at.
    assert "flown into the ground at 6." in next(f.message for f in result.failures if f.k == DIVER)
    # The silent vehicle cannot be landed from here, nor the wreck; everyone else is on the
    # ground, including the failsafed and the crashed-policy followers, which held position and
    # then came home.
    assert result.landed == {0: True, 1: True, 2: False, 3: False, 4: True, 5: True}, result.summary()

    data = read_log(log_path)
    assert not data.truncated
    events = data.topic("/events").messages
    assert any(e["vehicle"] == SILENT and e["kind"] == "vehicle_lost" for e in events)
    assert any(e["vehicle"] == CRASHER and e["kind"] == "policy_failed" for e in events)
    assert any(e["vehicle"] == CLIMBER and e["kind"] == "failsafe" for e in events)
    # The shim's own records of what happened to the vehicles.
    assert any(e["vehicle"] == SILENT and e["kind"] == "vehicle:radio" for e in events)
    assert any(e["vehicle"] == CLIMBER and "geofence" in e["kind"] + e["message"] for e in events)
    climber_alt = max(-m["pos_ned_m"][2] for m in data.vehicle(CLIMBER, "truth").messages)
    assert 36.0 <= climber_alt < 45.0, climber_alt  # it crossed the fence and was stopped
    for k in (0, 1, 4, 5):  # the wreck (2) may lie on its side: its height is checked below
        assert data.vehicle(k, "truth").messages[-1]["on_ground"], k
    # The wreck: the world's record and the controller's failure at the same sim time (within
    # one 50 ms control step), and it stayed where it hit (within 1 m of the ground and of
    # the point it came down at) until the end, as in the headless runner.
    ev = data.topic("/events")
    world_t = [int(t) for t, e in zip(ev.t_ns, ev.messages, strict=True)
               if e["vehicle"] == DIVER and e["kind"] == "vehicle:crashed"]
    fail_t = [int(t) for t, e in zip(ev.t_ns, ev.messages, strict=True)
              if e["vehicle"] == DIVER and e["kind"] == "crashed"]
    assert len(world_t) == 1 and len(fail_t) == 1 and 0 <= fail_t[0] - world_t[0] <= 50_000_000, (world_t, fail_t)
    truth = data.vehicle(DIVER, "truth")
    pos = truth.vectors("pos_ned_m")
    after = truth.t_ns >= world_t[0]
    assert after.sum() > 100
    ground_down_m = float(pos[0, 2])  # on its pad at the start
    assert float((ground_down_m - pos[after, 2]).max()) < 1.0
    assert float(np.linalg.norm(pos[after, :2] - pos[after][0, :2], axis=1).max()) < 1.0
    # The master stopped waiting for the failed followers at the hover points: no hover ran
    # into its settle timeout (hover_s + 10 s; the climber alone would never settle), and
    # the healthy followers stayed in formation.
    score = result.score
    assert score is not None
    # Scored as the failure it is (not a vehicle that "did not land" after a 90 s wait).
    diver_reasons = [r["message"] for r in score["incomplete_reasons"] if r["message"].startswith(f"vehicle {DIVER} ")]
    assert len(diver_reasons) == 1 and diver_reasons[0].startswith(f"vehicle {DIVER} crashed: flown into the ground at 6."), \
        score["incomplete_reasons"]
    hovers = score["phases_s"]["hovers"]
    assert all(b - a < hover_s + 10.0 - 0.5 for (a, b), hover_s in zip(hovers, (3.0, 2.0), strict=True)), hovers
    for k in (5,):
        row = score["per_vehicle"][k]
        # Within half a slot spacing (3 m) of its slot: a non-privileged follower on noisy GPS.
        # The reward (time within the velocity tolerance of the master) of one follower on one
        # noise draw: 0.75 for vehicle 5 on the draw it has shared with the headless runner
        # since session 14, above 0.8 on the draw before. The slot error bound is the formation
        # check; the reward bound says it also kept the master's pace most of the time.
        assert row["mean_position_error_cruise_m"] < 1.5 and row["normalized_reward"] > 0.7, row


def test_master_lost_mid_cruise_lands_every_follower(tmp_path: Path) -> None:
    """Without the master there is no mission: the trial aborts and the followers come home.

    In lockstep (the default). The abort cancels the followers in the middle of a step, with a
    setpoint of theirs maybe still waiting for its thread: one counted but never sent made the
    world wait 1 s of wall time at every later grant (456 s for this trial instead of 13 s).
    Every setpoint change announced to the world must arrive: none is given up as lost."""
    log_path = tmp_path / "master_lost.mcap"

    async def main() -> TrialResult:
        async with Trial(MISSIONS / "tiny.yaml", policy="expert", speed=math.inf, log_path=log_path,
                         base_port=0) as trial:
            fleet = trial.fleet
            assert fleet is not None

            async def saboteur() -> None:
                async with asyncio.timeout(60.0):
                    await fleet.cruise_started.wait()
                    await sleep_until(trial.truth, trial.truth.now_ns() + s_to_ns(2.0))
                trial.silence(0)

            async with asyncio.TaskGroup() as tg:
                tg.create_task(saboteur())
                result = await trial.run()
            return result

    result = asyncio.run(main())
    assert not result.completed and result.aborted
    assert "master failed" in result.abort_reason
    assert [(f.k, f.kind) for f in result.failures] == [(0, "vehicle_lost")]
    assert result.landed == {0: False, 1: True, 2: True, 3: True}
    assert result.late_setpoints == 0, result.summary()
    data = read_log(log_path)
    assert not data.truncated
    mission = data.topic("/mission")
    phases = [m["phase"] for m in mission.messages]
    assert "cruise_end" not in phases and phases[-2:] == ["land", "landed"]
    for k in (1, 2, 3):
        assert data.vehicle(k, "truth").messages[-1]["on_ground"], k
    # The world held from the master's failure to the landing's start: the followers stopped
    # flying the cruise at the sim time the master was lost, as in every run of this seed.
    events = data.topic("/events")
    abort_t = [int(t) for t, e in zip(events.t_ns, events.messages, strict=True) if e["kind"] == "abort"]
    land_t = int(mission.t_ns[phases.index("land")])
    assert abort_t == [result.failures[0].t_ns] and land_t == abort_t[0], (abort_t, land_t, result.failures)
