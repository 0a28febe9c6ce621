"""Where the master is now, from an old broadcast and the mission's flight plan.

Every vehicle of a field trial carries the flight plan (the spiral, its cruise speed and
acceleration, the hover points): a follower that last heard the master `age_s` ago knows
more than "it kept going straight". The master's broadcast carries where it is along the
plan (its guidance's arc length `path_s_m`, the carrot's speed and the next hover point), so
a follower moves that point along the plan over the message's age with the guidance's own
speed profile (speed up at `accel_mps2` to the cruise speed, never past the next hover
point), and keeps the master's offset from the plan as it was sent. In a turn the heading
turns with the path; in a hover the master stays. A straight-line guess (position + velocity
x age) leaves a follower outside a turn after a few lost messages, and on a spiral it then
falls out of radio range: the cliff that lost followers on unseen missions (issue 11).

Vectorised over any leading shape; NaN `path_s_m` means "no plan point" (a broadcast sent
before the cruise started, or by a sender that does not know it): the straight-line guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.core.frames import wrap_pi
from fieldbci.mission.guidance import Phase
from fieldbci.mission.loader import Mission
from fieldbci.mission.path import SpiralPath

# A prediction older than this is not trusted further (the master may have been stopped by
# a hover that outlasted its nominal time, or lost); the point stays where it got to.
MAX_PREDICT_S = 30.0


@dataclass(frozen=True)
class PlanPrediction:
    """The master's predicted state now: position NED (m), heading (rad), velocity NED (m/s),
    and how far its heading turned since the message (rad)."""

    pos_ned_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    vel_ned_mps: NDArray[np.float64]
    turned_rad: NDArray[np.float64]
    # How much the plan's velocity changed since the message (the carrot's speed then and now,
    # along the path now), and the phase the plan puts the master in now.
    vel_change_ned_mps: NDArray[np.float64]
    phase: NDArray[np.int64]


@dataclass(frozen=True)
class FlightPlan:
    """What a follower knows of the master's plan: the path and its speed profile."""

    path: SpiralPath
    hover_s_m: NDArray[np.float64]  # arc length of each hover point
    hover_dur_s: NDArray[np.float64]  # its nominal duration, and 0 for "past the last"
    cruise_speed_mps: float
    accel_mps2: float
    # How long past its nominal time a hover may wait for the formation to settle (the
    # guidance's `settle_timeout_s`); 0 when unknown.
    settle_timeout_s: float = 0.0

    @classmethod
    def from_mission(cls, mission: Mission) -> FlightPlan:
        sp = mission.spiral
        points = mission.path.hover_points
        hover = np.array([sp.s_of_fraction(h.at) for h in points], dtype=np.float64)
        dur = np.array([h.hover_s for h in points] + [0.0], dtype=np.float64)
        return cls(sp, hover, dur, float(mission.path.cruise_speed_mps), float(mission.path.accel_mps2),
                   float(mission.path.settle_timeout_s))

    def stop_s_m(self, hover_index: NDArray[np.int64]) -> NDArray[np.float64]:
        """Arc length where the carrot stops next: hover point `hover_index`, or the path's end."""
        n = len(self.hover_s_m)
        if n == 0:
            return np.full(hover_index.shape, self.path.length_m)
        idx = np.clip(hover_index, 0, n - 1)
        return np.where((hover_index >= 0) & (hover_index < n), self.hover_s_m[idx], self.path.length_m)

    def hover_s(self, hover_index: NDArray[np.int64]) -> NDArray[np.float64]:
        """Nominal duration (s) of hover point `hover_index` (0 past the last)."""
        return self.hover_dur_s[np.clip(hover_index, 0, len(self.hover_s_m))]

    def _profile(self, s0_m: NDArray[np.float64], v0_mps: NDArray[np.float64], stop_m: NDArray[np.float64],
                 ) -> tuple[NDArray[np.float64], ...]:
        """The carrot's speed profile from (s0, v0) to `stop_m`: (v0, peak speed, braking rate, and
        the times spent speeding up, cruising and braking)."""
        a, vc = max(self.accel_mps2, 1e-6), self.cruise_speed_mps
        dist = np.maximum(stop_m - s0_m, 0.0)
        v0 = np.minimum(v0_mps, vc)
        # Where acceleration from v0 meets braking into the stop (or the cruise speed, lower).
        v_peak = np.minimum(vc, np.sqrt(np.maximum(0.5 * v0 * v0 + a * dist, 0.0)))
        # Already above the braking curve (discrete guidance): brake harder, as it does.
        over = v0 * v0 > 2.0 * a * dist
        v_peak = np.where(over, v0, np.maximum(v_peak, v0))
        a_brake = np.where(over, v0 * v0 / np.maximum(2.0 * dist, 1e-9), a)
        t1 = (v_peak - v0) / a
        d1 = (v_peak**2 - v0**2) / (2.0 * a)
        d3 = np.minimum(v_peak**2 / (2.0 * a_brake), dist)
        t3 = v_peak / a_brake
        d2 = np.maximum(dist - d1 - d3, 0.0)
        t2 = d2 / np.maximum(v_peak, 1e-9)
        return v0, v_peak, a_brake, t1, t2, t3

    def time_to_stop_s(self, s0_m: ArrayLike, v0_mps: ArrayLike, stop_m: ArrayLike) -> NDArray[np.float64]:
        """How long the carrot takes from (s0, v0) to rest at `stop_m`."""
        *_, t1, t2, t3 = self._profile(np.asarray(s0_m, dtype=np.float64), np.asarray(v0_mps, dtype=np.float64),
                                       np.asarray(stop_m, dtype=np.float64))
        return np.asarray(t1 + t2 + t3, dtype=np.float64)

    def carrot(self, s0_m: NDArray[np.float64], v0_mps: NDArray[np.float64], stop_m: NDArray[np.float64],
               t_s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Arc length and speed of the guidance's carrot `t_s` after (s0, v0), stopping at
        `stop_m`: speed up at accel to the cruise speed, cruise, brake at accel to the stop."""
        a = max(self.accel_mps2, 1e-6)
        v0, v_peak, a_brake, t1, t2, t3 = self._profile(s0_m, v0_mps, stop_m)
        ta = np.minimum(t_s, t1)
        tb = np.clip(t_s - t1, 0.0, t2)
        tc = np.clip(t_s - t1 - t2, 0.0, t3)
        s = s0_m + v0 * ta + 0.5 * a * ta**2 + v_peak * tb + v_peak * tc - 0.5 * a_brake * tc**2
        v = np.where(t_s < t1, v0 + a * t_s, np.where(t_s < t1 + t2, v_peak, np.maximum(v_peak - a_brake * tc, 0.0)))
        return np.minimum(s, np.maximum(stop_m, s0_m)), v

    def predict(
        self, pos_ned_m: ArrayLike, vel_ned_mps: ArrayLike, yaw_rad: ArrayLike, path_s_m: ArrayLike,
        path_speed_mps: ArrayLike, hover_index: ArrayLike, phase: ArrayLike, age_s: ArrayLike,
        hover_elapsed_s: ArrayLike = 0.0,
    ) -> PlanPrediction:
        """Predict the master's state `age_s` after a broadcast of these fields.

        A hover is predicted to end at its nominal `hover_s` (the guidance leaves then once the
        formation has settled, the usual case); the next broadcast corrects a longer one.
        """
        pos = np.asarray(pos_ned_m, dtype=np.float64)
        vel = np.asarray(vel_ned_mps, dtype=np.float64)
        yaw = np.asarray(yaw_rad, dtype=np.float64)
        s0 = np.asarray(path_s_m, dtype=np.float64)
        v0 = np.asarray(path_speed_mps, dtype=np.float64)
        hi = np.asarray(hover_index, dtype=np.int64)
        ph = np.asarray(phase, dtype=np.int64)
        age = np.clip(np.nan_to_num(np.asarray(age_s, dtype=np.float64), nan=0.0, posinf=MAX_PREDICT_S),
                      0.0, MAX_PREDICT_S)
        planned = np.isfinite(s0)
        s0 = np.where(planned, s0, 0.0)
        v0 = np.clip(np.nan_to_num(v0), 0.0, self.cruise_speed_mps)
        # A hover that will have ended by now: cruise from rest towards the next stop for the rest.
        hovering = ph == Phase.HOVER
        left_s = np.maximum(self.hover_s(hi) - np.asarray(hover_elapsed_s, dtype=np.float64), 0.0)
        departed = hovering & (age > left_s)
        hi_next = np.where(departed, hi + 1, hi)
        t_move = np.where(departed, age - left_s, age)
        v_start = np.where(hovering, 0.0, v0)
        moving = planned & ((ph == Phase.CRUISE) | departed)
        stop = self.stop_s_m(hi_next)
        s1, v1 = self.carrot(s0, v_start, stop, t_move)
        s1 = np.where(moving, s1, s0)
        v1 = np.where(moving, v1, 0.0)
        # The master's offset from the plan as it was sent, carried along.
        # Positions and tangents at s0 and s1, each pair in one (elementwise) evaluation.
        s01 = np.stack(np.broadcast_arrays(s0, s1))
        p01, t01 = self.path.position_ned(s01), self.path.tangent_ned(s01)
        p0, p1, tangent1 = p01[0], p01[1], t01[1]
        heading01 = np.arctan2(t01[..., 1], t01[..., 0])
        turned = np.where(moving, wrap_pi(heading01[1] - heading01[0]), 0.0)
        plan_pos = pos - p0 + p1
        plan_vel = tangent1 * v1[..., None]
        straight_pos = pos + vel * age[..., None]
        use = planned[..., None]
        # Holding (a hover, or done): the master stays; its broadcast velocity is noise about zero.
        held = (planned & ~moving)[..., None]
        out_pos = np.where(use, np.where(held, pos, plan_pos), straight_pos)
        out_vel = np.where(use, np.where(held, vel, plan_vel), vel)
        change = np.where(moving[..., None], tangent1 * (v1 - v_start)[..., None], 0.0)
        # Moving until the carrot stops at the next hover point (the last one ends the path).
        arrived = moving & (v1 <= 1e-9) & (s1 >= stop - 1e-6)
        phase_now = np.where(moving, np.where(arrived, int(Phase.HOVER), int(Phase.CRUISE)), ph)
        return PlanPrediction(out_pos, wrap_pi(yaw + turned), out_vel, turned, change, phase_now)
