"""Frozen records passed between parts of the world. Units in the names, NED local frame."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleState:
    """Ground truth of one vehicle at sim time `t_ns` (what `/uav{k}/truth` logs)."""

    t_ns: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]  # roll, pitch, yaw (yaw in [-pi, pi))
    rates_frd_radps: tuple[float, float, float]
    motor_cmd: tuple[float, float, float, float]  # 0..1, JSBSim engine order FR, AL, FL, AR
    propulsion_power_w: float
    on_ground: bool


@dataclass(frozen=True)
class VelocitySetpoint:
    """Offboard velocity command in NED with an optional yaw (rad, NED heading)."""

    t_ns: int
    vel_ned_mps: tuple[float, float, float]
    yaw_rad: float | None = None


@dataclass(frozen=True)
class MasterBroadcast:
    """What the master puts on the radio at `broadcast_hz`: its state and commanded action.

    A follower only ever learns these through the radio model: lost below the SINR
    threshold, delivered `bits / R` later otherwise.
    """

    t_sent_ns: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    yaw_rad: float
    vel_cmd_ned_mps: tuple[float, float, float]
    phase: int  # fieldbci.mission.guidance.Phase value
    # Where the master is along the flight plan (fieldbci.mission.predict): its guidance's arc
    # length (NaN before the cruise starts), the carrot's speed, the current or next hover
    # point and how long the current hover has lasted (0 outside a hover).
    path_s_m: float = math.nan
    path_speed_mps: float = 0.0
    hover_index: int = -1
    hover_elapsed_s: float = 0.0


@dataclass(frozen=True)
class FollowerView:
    """Everything a (non-privileged) follower policy may see at one control step.

    Built by whoever flies the follower (headless runner, SITL controller) from the
    follower's own noisy sensors and the broadcasts its link delivered; never from truth.
    """

    t_ns: int
    follower_index: int  # 0..N-1; vehicle k = follower_index + 1
    pos_ned_m: tuple[float, float, float]  # own GPS position (with the mission's noise)
    vel_ned_mps: tuple[float, float, float]  # own velocity estimate (with noise)
    yaw_rad: float
    slot_offset_frd_m: tuple[float, float, float]
    last_broadcast: MasterBroadcast | None  # newest delivered, None before the first
    broadcast_age_s: float  # t_ns - last_broadcast.t_sent_ns in s; inf when none
    # The policy's own previous action (after the runner's speed limit), not what flew instead of
    # it: a keep-clear push, an escape or the link fallback are the harness's, and a recurrent
    # policy fed commands it never chose (training has none) drifts off (spiral_8 seed 14004,
    # gcs_link_loss: a follower pushed at a hover's end flew 17 m off its slot).
    prev_action_ned_mps: tuple[float, float, float]
    # The control step at which this follower saw the cruise start (its policy's first step):
    # the mission's "go". None where unknown (a policy tested on views alone).
    cruise_start_ns: int | None = None
