"""The link fallback (`fieldbci.faults.fallback`): where a follower that hears nothing flies, with
numbers, against the flight plan's own prediction."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fieldbci.core.records import MasterBroadcast
from fieldbci.faults.fallback import SlotHoldFallback
from fieldbci.faults.keepclear import neighbour_limit
from fieldbci.mission import load_mission
from fieldbci.mission.formation import KP_SLOT_PER_S
from fieldbci.mission.guidance import Phase
from fieldbci.mission.predict import MAX_PREDICT_S, FlightPlan
from fieldbci.mission.slots import slot_positions_ned

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
TIMEOUT_S = 2.0


def _setup() -> tuple[FlightPlan, np.ndarray]:
    m = load_mission(MISSIONS / "spiral_5.yaml")
    return FlightPlan.from_mission(m), m.slot_offsets_frd_m()[4]  # `back`


def _broadcast(plan: FlightPlan, s_m: float, speed_mps: float, phase: Phase, hover_index: int,
               hover_elapsed_s: float = 0.0) -> MasterBroadcast:
    pos = plan.path.position_ned(s_m)
    t = plan.path.tangent_ned(s_m)
    yaw = float(plan.path.heading_rad(s_m))
    vel = tuple(float(x) for x in t * speed_mps)
    return MasterBroadcast(0, tuple(float(x) for x in pos), vel, yaw, vel, int(phase),  # type: ignore[arg-type]
                           path_s_m=s_m, path_speed_mps=speed_mps, hover_index=hover_index,
                           hover_elapsed_s=hover_elapsed_s)


def _slot_at(plan: FlightPlan, off: np.ndarray, s_m: float) -> np.ndarray:
    return slot_positions_ned(plan.path.position_ned(s_m), float(plan.path.heading_rad(s_m)), off[None])[0]


def test_in_the_cruise_it_flies_to_where_the_plan_has_moved_its_slot() -> None:
    plan, off = _setup()
    b = _broadcast(plan, 20.0, plan.cruise_speed_mps, Phase.CRUISE, 0)
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    frozen = _slot_at(plan, off, 20.0)
    assert fb.step(1.0, b, frozen).vel_ned_mps is None  # within the timeout: the policy flies
    first = fb.step(TIMEOUT_S + 0.05, b, frozen)
    assert first.event == "link_timeout" and "flight plan" in first.message
    for age_s in (2.5, 3.5):
        st = fb.step(age_s, b, frozen)
        assert st.event is None and st.slot_ned_m is not None and st.vel_ned_mps is not None
        # 9 m/s along the path from s = 20 m (it brakes for hover 0 at 78.7 m from s = 51.7 m): the slot
        # moved age x 9 m on.
        want = _slot_at(plan, off, 20.0 + plan.cruise_speed_mps * age_s)
        assert float(np.linalg.norm(st.slot_ned_m - want)) < 0.05
        assert float(np.linalg.norm(st.slot_ned_m - frozen)) > 0.9 * plan.cruise_speed_mps * age_s
        # On its slot the command is the slot's own speed (the plan's 9 m/s, turned with the path).
        on_slot = fb.step(age_s, b, want).vel_ned_mps
        assert on_slot is not None and float(np.linalg.norm(on_slot)) == pytest.approx(plan.cruise_speed_mps, rel=0.05)
    back = fb.step(0.05, b, frozen)
    assert back.event == "link_regained" and back.vel_ned_mps is None


def test_it_stops_at_the_next_hover_point_and_never_runs_past_the_cap() -> None:
    plan, off = _setup()
    s_hover = float(plan.hover_s_m[0])
    b = _broadcast(plan, s_hover - 30.0, plan.cruise_speed_mps, Phase.CRUISE, 0)
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    fb.step(TIMEOUT_S + 0.05, b, np.zeros(3))
    at_hover = _slot_at(plan, off, s_hover)
    # 30 m at 9 m/s braking at 1.5 m/s^2: there by 6.4 s; then it stays (a broadcast from the
    # cruise cannot say when that hover will end: the next one heard will).
    for age_s in (7.0, 20.0):
        st = fb.step(age_s, b, at_hover)
        assert st.slot_ned_m is not None and st.vel_ned_mps is not None
        assert float(np.linalg.norm(st.slot_ned_m - at_hover)) < 0.05
        assert float(np.linalg.norm(st.vel_ned_mps)) < 0.05  # a hold: no speed on its slot
    # The cap, on a leg longer than it: past the last hover point the carrot runs to the path's
    # end (315 m from s = 0, about 36 s); the prediction stops where 30 s took it (s = 270 m).
    last = _broadcast(plan, 0.0, plan.cruise_speed_mps, Phase.CRUISE, len(plan.hover_s_m))
    fb2 = SlotHoldFallback(TIMEOUT_S, off, plan)
    fb2.step(TIMEOUT_S + 0.05, last, np.zeros(3))
    capped = fb2.step(MAX_PREDICT_S, last, np.zeros(3)).slot_ned_m
    late = fb2.step(MAX_PREDICT_S + 20.0, last, np.zeros(3)).slot_ned_m
    assert late is not None and capped is not None and np.allclose(late, capped)
    assert float(np.linalg.norm(capped - _slot_at(plan, off, plan.cruise_speed_mps * MAX_PREDICT_S))) < 0.05
    assert float(np.linalg.norm(capped - _slot_at(plan, off, plan.path.length_m))) > 20.0


def test_in_a_hover_it_holds_and_the_command_is_the_formation_law_toward_the_slot() -> None:
    plan, off = _setup()
    s_hover = float(plan.hover_s_m[1])
    b = _broadcast(plan, s_hover, 0.0, Phase.HOVER, 1, hover_elapsed_s=1.0)
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    slot = _slot_at(plan, off, s_hover)
    own = slot + np.array([1.0, -0.5, 0.2])
    st = fb.step(5.0, b, own)
    assert st.slot_ned_m is not None and st.vel_ned_mps is not None
    assert np.allclose(st.slot_ned_m, slot, atol=1e-6)
    assert np.allclose(st.vel_ned_mps, KP_SLOT_PER_S * (slot - own), atol=1e-6)


def test_without_a_plan_point_the_slot_is_frozen_where_the_newest_broadcast_put_it() -> None:
    plan, off = _setup()
    b = _broadcast(plan, 20.0, plan.cruise_speed_mps, Phase.CRUISE, 0)
    nb = MasterBroadcast(b.t_sent_ns, b.pos_ned_m, b.vel_ned_mps, b.yaw_rad, b.vel_cmd_ned_mps, b.phase)
    assert math.isnan(nb.path_s_m)
    for fb, bc in ((SlotHoldFallback(TIMEOUT_S, off, plan), nb), (SlotHoldFallback(TIMEOUT_S, off, None), b)):
        first = fb.step(TIMEOUT_S + 0.05, bc, np.zeros(3))
        assert first.event == "link_timeout" and "holding it" in first.message
        later = fb.step(10.0, bc, np.zeros(3)).slot_ned_m
        assert later is not None and np.allclose(later, _slot_at(plan, off, 20.0), atol=1e-6)


def test_the_catch_up_never_closes_on_a_neighbour_faster_than_it_could_stop_clear_of_it() -> None:
    clear_m = 2.0
    pos = np.array([0.0, 0.0, -20.0])
    cmd = np.array([4.0, 0.0, 0.0])  # straight at a neighbour 3 m ahead that hovers
    other = np.array([[3.0, 0.0, -20.0]])
    out = neighbour_limit(pos, cmd, other, np.zeros((1, 3)), clear_m)
    assert out[0] == pytest.approx((3.0 - clear_m) / 1.0)  # LOOKAHEAD_S = 1 s
    # On another layer, or with nobody about, the command is kept.
    assert np.allclose(neighbour_limit(pos, cmd, other + [0.0, 0.0, 2.5], np.zeros((1, 3)), clear_m), cmd)
    assert np.allclose(neighbour_limit(pos, cmd, None, None, clear_m), cmd)


def test_within_the_clearance_the_fallback_backs_away_from_a_neighbour() -> None:
    """A neighbour 1.5 m away (0.5 m inside a 2 m clearance) drifting onto it at 0.3 m/s: the
    command is turned into an opening speed of 0.3 m/s + 1.5 /s x 0.5 m."""
    from fieldbci.faults.keepclear import PUSH_GAIN_PER_S

    pos = np.array([0.0, 0.0, -20.0])
    other = np.array([[1.5, 0.0, -20.0]])
    out = neighbour_limit(pos, np.array([1.0, 0.7, 0.0]), other, np.array([[-0.3, 0.0, 0.0]]), 2.0)
    assert out[0] == pytest.approx(-0.3 - PUSH_GAIN_PER_S * 0.5)
    assert out[1] == pytest.approx(0.7)  # across the line between them: kept


def test_a_hover_is_held_until_the_latest_time_the_master_can_leave_it() -> None:
    plan, off = _setup()
    s_hover = float(plan.hover_s_m[0])
    nominal_s = float(plan.hover_dur_s[0])
    assert plan.settle_timeout_s == pytest.approx(30.0)
    slot = _slot_at(plan, off, s_hover)
    for elapsed_s in (nominal_s - 4.0, nominal_s + 2.0):  # within its nominal time, and past it
        # The master leaves once the formation has settled, or 30 s after the nominal time: the
        # follower holds its hover slot until then ...
        b = _broadcast(plan, s_hover, 0.0, Phase.HOVER, 0, hover_elapsed_s=elapsed_s)
        fb = SlotHoldFallback(TIMEOUT_S, off, plan)
        first = fb.step(TIMEOUT_S + 0.05, b, slot)
        assert first.event == "link_timeout" and "settle timeout" in first.message
        left_s = nominal_s + plan.settle_timeout_s - elapsed_s
        for age_s in (5.0, 15.0, min(left_s, MAX_PREDICT_S) - 0.5):
            st = fb.step(age_s, b, slot)
            assert st.slot_ned_m is not None and float(np.linalg.norm(st.slot_ned_m - slot)) < 1e-6
            assert st.vel_ned_mps is not None and float(np.linalg.norm(st.vel_ned_mps)) < 1e-6
        # ... and moves on along the plan once the guidance must have left, not before: from rest at
        # 1.5 m/s^2 for what is left before the 30 s cap (2 s past it: 3 m; within: nothing).
        gone = fb.step(MAX_PREDICT_S, b, slot).slot_ned_m
        moved_s = max(MAX_PREDICT_S - left_s, 0.0)
        assert gone is not None
        assert float(np.linalg.norm(gone - slot)) == pytest.approx(0.5 * plan.accel_mps2 * moved_s**2, abs=0.05)


def test_after_the_go_a_hold_broadcast_is_the_master_leaving_from_rest_at_the_plans_start() -> None:
    plan, off = _setup()
    hold = _broadcast(plan, 0.0, 0.0, Phase.CRUISE, 0)
    hold = MasterBroadcast(hold.t_sent_ns, hold.pos_ned_m, (0.0, 0.0, 0.0), hold.yaw_rad, (0.0, 0.0, 0.0),
                           int(Phase.HOVER))  # the hold before the cruise: at rest, no plan point
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    # The link dropped 0.5 s before the go; 4 s after it the master is 0.5 x 1.5 x 4^2 = 12 m along.
    first = fb.step(TIMEOUT_S + 0.05, hold, np.zeros(3), since_go_s=1.55)
    assert first.event == "link_timeout" and "flight plan" in first.message
    st = fb.step(4.5, hold, np.zeros(3), since_go_s=4.0)
    assert st.slot_ned_m is not None
    want = _slot_at(plan, off, 0.5 * plan.accel_mps2 * 4.0**2)
    assert float(np.linalg.norm(st.slot_ned_m - want)) < 0.05
    # Before the go the same broadcast is a master holding where it was.
    fb2 = SlotHoldFallback(TIMEOUT_S, off, plan)
    fb2.step(TIMEOUT_S + 0.05, hold, np.zeros(3))
    still = fb2.step(4.5, hold, np.zeros(3)).slot_ned_m
    assert still is not None and float(np.linalg.norm(still - _slot_at(plan, off, 0.0))) < 1e-6


def test_a_follower_that_never_heard_the_master_follows_the_plan_from_the_go() -> None:
    # Nothing heard at all (SITL, spiral_8 family seed 63873, mission 001: the follower flew its
    # policy on an empty observation at 9 m/s into the geofence). Before the go and within the
    # timeout after it: its policy (it is still in its assembled slot). Then: the plan's slot,
    # the master having left its hold at the plan's start at the go.
    plan, off = _setup()
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    assert fb.step(math.inf, None, np.zeros(3)).vel_ned_mps is None  # before the go
    assert fb.step(math.inf, None, np.zeros(3), since_go_s=TIMEOUT_S - 0.05).vel_ned_mps is None
    first = fb.step(math.inf, None, np.zeros(3), since_go_s=TIMEOUT_S + 0.05)
    assert first.event == "link_timeout" and "flight plan" in first.message and first.vel_ned_mps is not None
    st = fb.step(math.inf, None, np.zeros(3), since_go_s=4.0)
    assert st.slot_ned_m is not None and st.event is None
    want = _slot_at(plan, off, 0.5 * plan.accel_mps2 * 4.0**2)  # 12 m along at 1.5 m/s^2
    assert float(np.linalg.norm(st.slot_ned_m - want)) < 0.05
    # Without a plan nothing is known of the master: the policy flies.
    assert SlotHoldFallback(TIMEOUT_S, off, None).step(math.inf, None, np.zeros(3), since_go_s=5.0).vel_ned_mps is None


def test_in_a_hover_it_leaves_when_the_other_followers_do_and_not_before_the_nominal_time() -> None:
    from fieldbci.faults.fallback import CUE_LAG_S, DEPARTED_MPS

    plan, off = _setup()
    s_hover = float(plan.hover_s_m[0])
    nominal_s = float(plan.hover_dur_s[0])
    slot = _slot_at(plan, off, s_hover)
    tangent = plan.path.tangent_ned(np.array([s_hover]))[0]
    side = np.cross(tangent, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    b = _broadcast(plan, s_hover, 0.0, Phase.HOVER, 0, hover_elapsed_s=nominal_s - 4.0)
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    still = np.zeros((4, 3))
    assert fb.step(TIMEOUT_S + 0.05, b, slot, others_vel_ned_mps=still).event == "link_timeout"
    # Before the hover's nominal time the others may still be settling from the approach: no cue.
    early = fb.step(3.0, b, slot, others_vel_ned_mps=np.tile(3.0 * tangent, (4, 1))).slot_ned_m
    assert early is not None and float(np.linalg.norm(early - slot)) < 1e-6
    # Past it, the others drifting sideways, or one of four leaving alone, is no departure either.
    for vel in (np.tile(3.0 * side, (4, 1)), np.vstack([3.0 * tangent, still[:3]])):
        st = fb.step(5.0, b, slot, others_vel_ned_mps=vel).slot_ned_m
        assert st is not None and float(np.linalg.norm(st - slot)) < 1e-6
    # The formation flies off along the path at 6 s, first seen at DEPARTED_MPS + 0.5: the hover
    # ended CUE_LAG_S before they reached DEPARTED_MPS, which is 0.5 m/s of the master's ramp
    # earlier still, and 2 s later the slot is where the plan's ramp from rest took it since then.
    moving = np.tile((DEPARTED_MPS + 0.5) * tangent, (4, 1))
    fb.step(6.0, b, slot, others_vel_ned_mps=moving)
    later = fb.step(8.0, b, slot, others_vel_ned_mps=moving).slot_ned_m
    ramp_m = 0.5 * plan.accel_mps2 * (8.0 - (6.0 - CUE_LAG_S - 0.5 / plan.accel_mps2)) ** 2
    assert later is not None
    assert float(np.linalg.norm(later - _slot_at(plan, off, s_hover + ramp_m))) < 0.05


def test_a_cruise_broadcast_becomes_the_hover_it_arrives_at_and_leaves_with_the_others() -> None:
    from fieldbci.faults.fallback import CUE_LAG_S, DEPARTED_MPS

    plan, off = _setup()
    s_hover = float(plan.hover_s_m[0])
    nominal_s = float(plan.hover_dur_s[0])
    b = _broadcast(plan, s_hover - 30.0, plan.cruise_speed_mps, Phase.CRUISE, 0)
    arrive_s = float(plan.time_to_stop_s(s_hover - 30.0, plan.cruise_speed_mps, s_hover))
    assert 5.0 < arrive_s < 8.0
    tangent = plan.path.tangent_ned(np.array([s_hover]))[0]
    moving = np.tile(2.0 * tangent, (3, 1))
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    fb.step(TIMEOUT_S + 0.05, b, np.zeros(3), others_vel_ned_mps=np.zeros((3, 3)))
    at_hover = _slot_at(plan, off, s_hover)
    # In the hover's nominal time the others' motion is no cue (they settle from the approach).
    st = fb.step(arrive_s + nominal_s - 1.0, b, at_hover, others_vel_ned_mps=moving).slot_ned_m
    assert st is not None and float(np.linalg.norm(st - at_hover)) < 0.05
    # After it, it is: seen at 2 m/s, the hover ended CUE_LAG_S plus the ramp from DEPARTED_MPS
    # to 2 m/s before, and the plan runs on from rest.
    cue_s = arrive_s + nominal_s + 1.0
    fb.step(cue_s, b, at_hover, others_vel_ned_mps=moving)
    later = fb.step(cue_s + 2.0, b, at_hover, others_vel_ned_mps=moving).slot_ned_m
    ramp_m = 0.5 * plan.accel_mps2 * (2.0 + CUE_LAG_S + (2.0 - DEPARTED_MPS) / plan.accel_mps2) ** 2
    assert later is not None and float(np.linalg.norm(later - _slot_at(plan, off, s_hover + ramp_m))) < 0.1


def test_a_link_lost_after_the_formation_left_a_hover_puts_the_slot_where_the_ramp_has_taken_it() -> None:
    """The link times out 1.8 s after the master left a hover: the others are already at 2.5 m/s
    (the ramp's speed then, less their lag). The slot is where the plan's ramp from the real
    departure puts it, not CUE_LAG_S behind the first look (10 m behind at 9 m/s: spiral_5
    family seed 60601, mission 015, session 15)."""
    from fieldbci.faults.fallback import CUE_LAG_S, DEPARTED_MPS

    plan, off = _setup()
    s_hover = float(plan.hover_s_m[0])
    nominal_s = float(plan.hover_dur_s[0])
    a = plan.accel_mps2
    tangent = plan.path.tangent_ned(np.array([s_hover]))[0]
    # The last broadcast: the hover 0.25 s before its end; the master leaves at its nominal time.
    b = _broadcast(plan, s_hover, 0.0, Phase.HOVER, 0, hover_elapsed_s=nominal_s - 0.25)
    left_s = 0.25  # broadcast age at the departure
    lag_s = CUE_LAG_S - DEPARTED_MPS / a  # how far the others' speed trails the master's ramp
    first_s = TIMEOUT_S + 0.05
    seen_mps = a * (first_s - left_s - lag_s)
    assert 2.0 < seen_mps < 3.0
    fb = SlotHoldFallback(TIMEOUT_S, off, plan)
    assert fb.step(first_s, b, _slot_at(plan, off, s_hover), others_vel_ned_mps=np.tile(seen_mps * tangent, (4, 1))
                   ).event == "link_timeout"
    t_s = first_s + 3.0
    later = fb.step(t_s, b, np.zeros(3), others_vel_ned_mps=np.tile(seen_mps * tangent, (4, 1))).slot_ned_m
    assert later is not None
    true_slot = _slot_at(plan, off, s_hover + 0.5 * a * (t_s - left_s) ** 2)
    assert float(np.linalg.norm(later - true_slot)) < 0.1
    # Taking the first look as the cue (the hover ended CUE_LAG_S before it) is metres behind.
    old_slot = _slot_at(plan, off, s_hover + 0.5 * a * (t_s - (first_s - CUE_LAG_S)) ** 2)
    assert float(np.linalg.norm(old_slot - true_slot)) > 3.0
