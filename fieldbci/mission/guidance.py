"""The master's guidance along the mission: cruise the spiral, stop at hover points, settle.

Vectorised over E independent trials (the learning environment runs thousands); the
SITL master controller uses E = 1. The commanded velocity this produces is the master's
action, the thing the followers imitate.

Speed profile: the carrot (arc length `s_m`) speeds up and slows down at `accel_mps2`
(v = sqrt(2 a d) before a stop), so the master never asks for a step change of 9 m/s.
Hover rule: a hover at point k ends once `hover_s` has passed *and* the formation has
settled within `settle_tolerance_m`, or `settle_timeout_s` after `hover_s` has passed,
whichever is first; poor imitation therefore prolongs the mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import wrap_pi
from fieldbci.mission.loader import Mission


class Phase(IntEnum):
    CRUISE = 0
    HOVER = 1
    DONE = 2


@dataclass(frozen=True)
class GuidanceOutput:
    """One guidance step for E trials: commanded velocity (E, 3) NED m/s, yaw (E,) rad and
    its rate (E,) rad/s about down."""

    vel_cmd_ned_mps: NDArray[np.float64]
    yaw_cmd_rad: NDArray[np.float64]
    ref_pos_ned_m: NDArray[np.float64]
    phase: NDArray[np.int64]
    hover_index: NDArray[np.int64]  # index of the current (hover) or next hover point; n = none left
    # Transitions that happened in this step, (E,) bools each: for the /mission topic.
    hover_started: NDArray[np.bool_]
    hover_ended: NDArray[np.bool_]
    finished: NDArray[np.bool_]
    # The heading's rate of the commanded motion: the path's heading change per metre at the
    # step's midpoint times the carrot's speed over the step. Exact, where a difference of
    # successive `yaw_cmd_rad` over a jittered tick (SITL) is off by the ticks' ratio.
    yaw_rate_cmd_radps: NDArray[np.float64]


class MasterGuidance:
    """Carrot-following guidance along the spiral, with hover points, for E trials."""

    KP_POS_PER_S = 1.0  # position error -> velocity correction gain
    MAX_CORRECTION_MPS = 3.0
    HEADING_DS_M = 0.05  # arc length of the heading-rate difference

    def __init__(self, mission: Mission, n_envs: int = 1) -> None:
        self.mission = mission
        self.n_envs = n_envs
        sp = mission.spiral
        self.v_cruise = mission.path.cruise_speed_mps
        self.accel = mission.path.accel_mps2
        self.hover_s_m = np.array([sp.s_of_fraction(h.at) for h in mission.path.hover_points])
        self.hover_dur_s = np.array([h.hover_s for h in mission.path.hover_points])
        self.settle_timeout_s = mission.path.settle_timeout_s
        self.length_m = sp.length_m
        self.reset()

    def reset(self, mask: NDArray[np.bool_] | None = None, s0_m: float = 0.0) -> None:
        """Start (or restart, where `mask`) the trials at arc length `s0_m`, cruising."""
        e = self.n_envs
        if mask is None:
            mask = np.ones(e, dtype=bool)
        if not hasattr(self, "s_m"):
            self.s_m = np.zeros(e)
            self.speed_mps = np.zeros(e)
            self.phase = np.zeros(e, dtype=np.int64)
            self.hover_index = np.zeros(e, dtype=np.int64)
            self.hover_t0_s = np.zeros(e)
            self.t_s = np.zeros(e)  # the clock of the last step (for the hover's elapsed time)
        self.s_m[mask] = s0_m
        self.speed_mps[mask] = 0.0
        self.phase[mask] = Phase.CRUISE
        first = int(np.searchsorted(self.hover_s_m, s0_m - 1e-9))
        self.hover_index[mask] = first
        self.hover_t0_s[mask] = 0.0

    def _stop_s(self) -> NDArray[np.float64]:
        n = len(self.hover_s_m)
        idx = np.minimum(self.hover_index, max(n - 1, 0))
        stop = self.hover_s_m[idx] if n else np.full(self.n_envs, self.length_m)
        return np.where(self.hover_index < n, stop, self.length_m)

    def step(
        self, t_s: float | NDArray[np.float64], dt_s: float, master_pos_ned_m: NDArray[np.float64],
        settled: NDArray[np.bool_],
    ) -> GuidanceOutput:
        """Advance by `dt_s`; `master_pos_ned_m` (E, 3) is the master's position now,
        `settled` (E,) whether every follower is within settle tolerance of its slot."""
        t = np.broadcast_to(np.asarray(t_s, dtype=np.float64), (self.n_envs,))
        self.t_s = t.copy()
        n_hover = len(self.hover_s_m)
        started = np.zeros(self.n_envs, dtype=bool)
        ended = np.zeros(self.n_envs, dtype=bool)
        finished = np.zeros(self.n_envs, dtype=bool)

        # Hover: leave once hover_s has passed and settled, or the settle timeout ran out.
        hov = self.phase == Phase.HOVER
        if hov.any():
            dur = self.hover_dur_s[np.minimum(self.hover_index, n_hover - 1)]
            elapsed = t - self.hover_t0_s
            leave = hov & (elapsed >= dur) & (settled | (elapsed >= dur + self.settle_timeout_s))
            ended |= leave
            self.hover_index[leave] += 1
            at_end = leave & (self.s_m >= self.length_m - 1e-6)
            self.phase[leave] = Phase.CRUISE
            self.phase[at_end] = Phase.DONE
            finished |= at_end

        # The correction compares the master with the carrot *now*; the feed-forward then
        # carries both along for the coming step, so a perfect tracker sees no error.
        ref_now = self.mission.spiral.position_ned(self.s_m)
        s_before = self.s_m.copy()
        cru = self.phase == Phase.CRUISE
        if cru.any():
            stop = self._stop_s()
            dist = np.maximum(stop - self.s_m, 0.0)
            # Fastest speed from which a discrete-time stop at accel_mps2 still ends at the
            # stop: v dt + v^2 / (2 a) <= d.
            half = 0.5 * self.accel * dt_s
            v_brake = -half + np.sqrt(half * half + 2.0 * self.accel * dist)
            v_target = np.minimum(self.v_cruise, v_brake)
            # Braking may exceed accel_mps2 by half in discrete time so the carrot still
            # stops at the hover point; speeding up never does.
            v_new = np.maximum(
                np.minimum(self.speed_mps + self.accel * dt_s, v_target),
                self.speed_mps - 1.5 * self.accel * dt_s,
            )
            self.speed_mps = np.where(cru, v_new, self.speed_mps)
            s_new = np.minimum(self.s_m + self.speed_mps * dt_s, stop)
            self.s_m = np.where(cru, s_new, self.s_m)
            # Arrived within 1 mm: the braking profile approaches the stop geometrically.
            arrived = cru & (stop - self.s_m < 1e-3)
            self.s_m[arrived] = stop[arrived]
            self.speed_mps[arrived] = 0.0
            is_hover = arrived & (self.hover_index < n_hover)
            self.phase[is_hover] = Phase.HOVER
            self.hover_t0_s[is_hover] = t[is_hover]
            started |= is_hover
            is_end = arrived & ~is_hover
            self.phase[is_end] = Phase.DONE
            finished |= is_end

        ref = ref_now
        s_mid = 0.5 * (s_before + self.s_m)
        lo, hi = np.maximum(s_mid - self.HEADING_DS_M, 0.0), np.minimum(s_mid + self.HEADING_DS_M, self.length_m)
        # The tangents at s_mid, hi and lo in one call (elementwise: the numbers of three calls).
        tangents = self.mission.spiral.tangent_ned(np.stack([s_mid, hi, lo]))
        tangent = tangents[0]
        yaw = np.arctan2(tangent[:, 1], tangent[:, 0])
        headings = np.arctan2(tangents[1:, :, 1], tangents[1:, :, 0])
        dpsi = wrap_pi(headings[0] - headings[1])
        yaw_rate = dpsi / np.maximum(hi - lo, 1e-9) * ((self.s_m - s_before) / dt_s)
        ff = tangent * ((self.s_m - s_before) / dt_s)[:, None]
        corr = self.KP_POS_PER_S * (ref - master_pos_ned_m)
        norm = np.linalg.norm(corr, axis=1, keepdims=True)
        corr = corr * np.minimum(1.0, self.MAX_CORRECTION_MPS / np.maximum(norm, 1e-9))
        vel = ff + corr
        return GuidanceOutput(
            vel_cmd_ned_mps=vel,
            yaw_cmd_rad=yaw,
            ref_pos_ned_m=ref,
            phase=self.phase.copy(),
            hover_index=self.hover_index.copy(),
            hover_started=started,
            hover_ended=ended,
            finished=finished,
            yaw_rate_cmd_radps=yaw_rate,
        )




def plan_fields(guidance: MasterGuidance | None, env: int = 0) -> tuple[float, float, int, float]:
    """The broadcast's flight-plan fields (`MasterBroadcast.path_s_m`, `path_speed_mps`,
    `hover_index`, `hover_elapsed_s`) for trial `env` of `guidance` after its last step;
    without a guidance (before the cruise) the "no plan point" values."""
    if guidance is None:
        return math.nan, 0.0, -1, 0.0
    hovering = int(guidance.phase[env]) == Phase.HOVER
    elapsed_s = float(guidance.t_s[env] - guidance.hover_t0_s[env]) if hovering else 0.0
    return (float(guidance.s_m[env]), float(guidance.speed_mps[env]), int(guidance.hover_index[env]),
            elapsed_s)
