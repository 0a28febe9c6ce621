"""A follower that hears no broadcast for `swarm.link_timeout_s` leaves its policy for a safe
fallback, and rejoins its policy when broadcasts return (the controllers' own reaction, the same
in the headless runner and SITL).

The fallback flies the hand-written formation law toward where the flight plan puts the
follower's slot now (`mission.predict`): the newest broadcast's place along the plan, moved on
over its age with the guidance's own speed profile, stopping at the next hover point, and never more than `MAX_PREDICT_S` ahead. In a hover that is a hold at the
slot until the master is seen to leave it, or the latest time it can (its nominal time and the
settle timeout after it): the master leaves a hover only once every follower in the formation has
settled, which a follower that hears nothing cannot know, and its own departure on the plan's
clock unsettles the formation the master is waiting for. What it can see is the formation: the
other followers, which hear the master, fly off along the path within a second of it (the
ground station's telemetry of them, which the keep-clear rules use too; never the master's own,
which would be the radio it lost). Once their median speed along the hover's departure
direction passes `DEPARTED_MPS` after the hover's nominal time, the hover is taken to have ended `CUE_LAG_S` before, and the
plan runs on from there. A follower whose link times out after the formation has already left
sees them faster than that at its first look: the master has then been ramping for as long as
their speed says (at the plan's acceleration), not `CUE_LAG_S` (taking `CUE_LAG_S` put a
follower's slot 1.1 s behind the master's, which is 10 m at 9 m/s: spiral_5 family seed 60601,
mission 015, a link deaf for 11 s from just before a hover's end). A cruise broadcast whose prediction has reached the next hover point is
treated as a broadcast of that hover from the plan's arrival there. Holding through a departure left 6 of 10 blacked-out followers of
spiral_8 behind for good (fresh fault seeds, a 5 s blackout at 50 s). With bci_8 the hovers outlast their nominal time (the
policy hovers near the 1 m settle tolerance): flying the plan on from a master that stayed took
followers to the next hover point 67 m away (fresh fault seeds, spiral_8 15007) or back into the
formation 2.5 m off (15003), while one that waits where the master was is at slot distance, where
the radio is best, when it moves off. In the cruise the follower keeps up with a master it cannot
hear, so it comes back into radio range instead of waiting where the master was (a slot frozen at the timeout left two
followers 48 m behind for a whole 40 s hover in the fault campaign: the radio reaches about 6 m
at slot distance). The prediction follows the plan, never a straight line: extrapolating the
master's velocity is how a follower ends up hundreds of metres away. A broadcast without a plan
point is from the hold before the cruise: once the follower knows the cruise has started (the go,
`since_go_s`) the master left then from rest at the plan's start, as the plan observation
predicts it (`learning.obs`); before the go, or without a plan, the slot is frozen where the
newest broadcast put it.

The command goes through the keep-clear rules like a policy's (`faults.keepclear`); the other
followers keep their slots, which are `min_separation_m` apart by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import wrap_pi
from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.formation import expert_follower_velocity
from fieldbci.mission.guidance import Phase
from fieldbci.mission.predict import MAX_PREDICT_S, FlightPlan, PlanPrediction
from fieldbci.mission.slots import slot_positions_ned

YAW_RATE_DT_S = 0.1  # the predicted heading's rate, by a difference over this
# The other followers' median speed along the hover's departure direction that says the master
# has left (they hover within a few tenths of a m/s), and how long after the master's departure
# they reach it (its 1.5 m/s^2 ramp and their lag behind it).
DEPARTED_MPS = 1.0
CUE_LAG_S = 0.7


@dataclass(frozen=True)
class FallbackStep:
    vel_ned_mps: NDArray[np.float64] | None  # None: fly the policy
    slot_ned_m: NDArray[np.float64] | None = None  # where it believes its slot is now
    event: str | None = None  # "link_timeout" / "link_regained" when it changes
    message: str = ""


class SlotHoldFallback:
    """One follower's fallback: `step(age_s, newest broadcast, own position, ...)` each control step."""

    def __init__(self, timeout_s: float, offset_frd_m: NDArray[np.float64], plan: FlightPlan | None = None) -> None:
        self.timeout_s = float(timeout_s)
        self.offset_frd_m = np.asarray(offset_frd_m, dtype=np.float64).reshape(1, 3)
        self.plan = plan
        self.active = False
        # The hover the master is believed to be in: a broadcast of it (heard, or the plan's
        # arrival at the next hover point, made up from a cruise broadcast), the newest broadcast's
        # age at which that hover began, and the age at which the others were seen leaving it.
        self._hover: tuple[int, MasterBroadcast, float] | None = None  # (for t_sent_ns, broadcast, from age)
        self._left_age_s: float | None = None

    def _effective(self, b: MasterBroadcast, age_s: float, since_go_s: float | None
                   ) -> tuple[MasterBroadcast, float] | None:
        """The broadcast to predict from and its age, None for "no plan: hold where it was".

        A hold broadcast after the go is the master leaving from rest at the plan's start then;
        a cruise broadcast whose prediction has reached the next hover point becomes a broadcast
        of that hover, sent on the plan's arrival there (so the hover rules apply to it)."""
        if self.plan is None:
            return None
        if not self._planned(b):
            if since_go_s is None:
                return None
            b = replace(b, vel_ned_mps=(0.0, 0.0, 0.0), phase=int(Phase.CRUISE), path_s_m=0.0, path_speed_mps=0.0,
                        hover_index=0, hover_elapsed_s=0.0)
            age_s = since_go_s
        age_s = min(age_s, MAX_PREDICT_S)
        if int(b.phase) != int(Phase.CRUISE):
            return b, age_s
        if self._hover is not None and self._hover[0] == b.t_sent_ns:
            _, hb, from_s = self._hover
            return (hb, age_s - from_s) if age_s >= from_s else (b, age_s)
        stop_m = float(self.plan.stop_s_m(np.array([b.hover_index], dtype=np.int64))[0])
        arrive_s = float(self.plan.time_to_stop_s(b.path_s_m, min(max(b.path_speed_mps, 0.0),
                                                                  self.plan.cruise_speed_mps), stop_m))
        if age_s < arrive_s:
            return b, age_s
        p = self._predict(b, arrive_s)
        hb = MasterBroadcast(b.t_sent_ns, tuple(float(x) for x in p.pos_ned_m[0]), (0.0, 0.0, 0.0),  # type: ignore[arg-type]
                             float(p.yaw_rad[0]), (0.0, 0.0, 0.0), int(Phase.HOVER), path_s_m=stop_m,
                             path_speed_mps=0.0, hover_index=b.hover_index, hover_elapsed_s=0.0)
        self._hover = (b.t_sent_ns, hb, arrive_s)
        return hb, age_s - arrive_s

    def _predict(self, b: MasterBroadcast, age_s: float) -> PlanPrediction:
        """The plan's prediction `age_s` and `age_s + YAW_RATE_DT_S` after broadcast `b`."""
        assert self.plan is not None
        ages = np.array([age_s, age_s + YAW_RATE_DT_S])
        n = len(ages)
        return self.plan.predict(np.tile(np.array(b.pos_ned_m), (n, 1)), np.tile(np.array(b.vel_ned_mps), (n, 1)),
                                 np.full(n, b.yaw_rad), np.full(n, b.path_s_m), np.full(n, b.path_speed_mps),
                                 np.full(n, b.hover_index), np.full(n, b.phase), ages,
                                 np.full(n, self._hover_elapsed_s(b)))

    def estimate(self, b: MasterBroadcast, age_s: float, since_go_s: float | None = None,
                 ) -> tuple[NDArray[np.float64], float, float, NDArray[np.float64]]:
        """(master position, heading, heading rate, velocity) `age_s` after broadcast `b`, by the plan
        (held where it was without a plan, or without a plan point before the go)."""
        return self._estimate(b, self._effective(b, age_s, since_go_s))

    def _estimate(self, b: MasterBroadcast, eff: tuple[MasterBroadcast, float] | None,
                  ) -> tuple[NDArray[np.float64], float, float, NDArray[np.float64]]:
        """`estimate` from `_effective`'s answer `eff` for broadcast `b`."""
        if eff is None:
            return np.array(b.pos_ned_m, dtype=np.float64), float(b.yaw_rad), 0.0, np.zeros(3)
        p = self._predict(*eff)
        if int(p.phase[0]) != int(Phase.CRUISE):  # holding at a hover point: no speed to keep
            return p.pos_ned_m[0], float(p.yaw_rad[0]), 0.0, np.zeros(3)
        rate = float(wrap_pi(p.yaw_rad[1] - p.yaw_rad[0])) / YAW_RATE_DT_S
        return p.pos_ned_m[0], float(p.yaw_rad[0]), rate, p.vel_ned_mps[0]

    def _hover_elapsed_s(self, b: MasterBroadcast) -> float:
        """The hover time to predict from: one that ends the hover `CUE_LAG_S` before the other
        followers were seen leaving it, or else at the latest time the guidance can end it."""
        if self.plan is None or int(b.phase) != int(Phase.HOVER):
            return float(b.hover_elapsed_s)
        if self._left_age_s is not None:
            nominal_s = float(self.plan.hover_s(np.array([b.hover_index], dtype=np.int64))[0])
            return nominal_s - max(self._left_age_s - CUE_LAG_S, 0.0)
        return float(b.hover_elapsed_s) - self.plan.settle_timeout_s

    def _watch_departure(self, b: MasterBroadcast, age_s: float, others_vel_ned_mps: NDArray[np.float64] | None) -> None:
        """Note when the other followers leave the hover of (effective) broadcast `b` along the path."""
        if (self._left_age_s is not None or others_vel_ned_mps is None or len(others_vel_ned_mps) == 0
                or self.plan is None or int(b.phase) != int(Phase.HOVER)):
            return
        nominal_s = float(self.plan.hover_s(np.array([b.hover_index], dtype=np.int64))[0])
        if float(b.hover_elapsed_s) + age_s < nominal_s:  # the master cannot have left yet: the others
            return  # may still be settling from the approach
        tangent = np.asarray(self.plan.path.tangent_ned(np.array([b.path_s_m]))[0], dtype=np.float64)
        along_mps = np.asarray(others_vel_ned_mps, dtype=np.float64).reshape(-1, 3) @ tangent
        speed_mps = float(np.median(along_mps))
        if speed_mps > DEPARTED_MPS:
            # They pass DEPARTED_MPS CUE_LAG_S after the master left; seen faster, the master left
            # as much earlier as its ramp takes from that speed to theirs (at the cruise speed this
            # is the least it can have been).
            ramp_s = (min(speed_mps, self.plan.cruise_speed_mps) - DEPARTED_MPS) / max(self.plan.accel_mps2, 1e-6)
            self._left_age_s = age_s - max(ramp_s, 0.0)

    def _go_broadcast(self) -> MasterBroadcast:
        """The master as it held at the plan's start before the go (no plan point: `_effective`
        then has it leave from rest at the go)."""
        assert self.plan is not None
        s0 = np.zeros(1)
        pos = tuple(float(x) for x in self.plan.path.position_ned(s0)[0])
        return MasterBroadcast(0, pos, (0.0, 0.0, 0.0), float(self.plan.path.heading_rad(s0)[0]),  # type: ignore[arg-type]
                               (0.0, 0.0, 0.0), int(Phase.CRUISE), path_s_m=math.nan)

    def _planned(self, b: MasterBroadcast) -> bool:
        """Whether `b` places the master along a plan this follower has."""
        return self.plan is not None and math.isfinite(b.path_s_m)

    def step(self, age_s: float, newest: MasterBroadcast | None, own_pos_ned_m: NDArray[np.float64],
             since_go_s: float | None = None, others_vel_ned_mps: NDArray[np.float64] | None = None) -> FallbackStep:
        """One control step: `age_s` of the newest broadcast `newest`, the follower's own position,
        the time since the go (the cruise's start, None before it), and the velocities of the other
        followers still in the formation (the ground station's telemetry; None: not known)."""
        if newest is None:
            if self.plan is None or since_go_s is None:  # nothing to go on but its own policy
                return FallbackStep(None)
            # Never heard the master, and the cruise has begun: it left its hold at the plan's
            # start at the go, which is as good as a broadcast of that hold sent then. Left to
            # its policy on an empty observation, a follower flew off at 9 m/s, out of radio
            # range for good, into the geofence (spiral_8 family seed 63873, mission 001, SITL).
            newest, age_s = self._go_broadcast(), since_go_s
        if age_s <= self.timeout_s:
            if not self.active:
                return FallbackStep(None)
            self.active = False
            return FallbackStep(None, None, "link_regained", f"broadcasts back (newest {age_s:.2f} s old): rejoining")
        if not self.active:
            self._hover, self._left_age_s = None, None
        eff = self._effective(newest, age_s, since_go_s)
        if eff is not None:
            self._watch_departure(eff[0], eff[1], others_vel_ned_mps)
        m_pos, m_yaw, m_rate, m_vel = self._estimate(newest, eff)
        slot = slot_positions_ned(m_pos, m_yaw, self.offset_frd_m)[0]
        vel = expert_follower_velocity(m_pos[None], np.array([m_yaw]), np.array([m_rate]), m_vel[None],
                                       np.asarray(own_pos_ned_m, dtype=np.float64).reshape(1, 1, 3),
                                       self.offset_frd_m)[0, 0]
        if self.active:
            return FallbackStep(vel, slot)
        self.active = True
        where = ", ".join(f"{x:.1f}" for x in slot)
        how = "following the flight plan's estimate of it" if eff is not None else "holding it"
        if eff is not None and int(eff[0].phase) == int(Phase.HOVER):
            how = (f"holding it: the master was in hover {eff[0].hover_index}, until the other followers "
                   "leave it or its settle timeout runs out")
        return FallbackStep(vel, slot, "link_timeout", f"no broadcast for {age_s:.2f} s (swarm.link_timeout_s "
                            f"{self.timeout_s:g} s): estimated slot at NED ({where}) m, {how}")
