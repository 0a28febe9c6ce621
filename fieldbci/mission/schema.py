"""The mission YAML contract (DESIGN.md) as frozen, strictly validated pydantic models.

Unknown keys, wrong types and impossible values are errors; every section but `name`,
`swarm.followers` and `path.spiral` has the defaults of DESIGN.md.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from fieldbci.mission.faults import Fault, fault_mission_errors

_CORNER = 1.0 / math.sqrt(3.0)
SLOT_OFFSETS_FRD: dict[str, tuple[float, float, float]] = {
    "up": (0.0, 0.0, -1.0),
    "down": (0.0, 0.0, 1.0),
    "left": (0.0, -1.0, 0.0),
    "right": (0.0, 1.0, 0.0),
    "back": (-1.0, 0.0, 0.0),
    "back_left": (-1.0, -1.0, 0.0),
    "back_right": (-1.0, 1.0, 0.0),
    "back_up": (-1.0, 0.0, -1.0),
    "back_down": (-1.0, 0.0, 1.0),
    "front_left": (1.0, -1.0, 0.0),
    "front_right": (1.0, 1.0, 0.0),
    # Extension of DESIGN.md's names: unit-length cube-corner directions, so a slot behind
    # and diagonal to the master is as far from it as the axis slots (slot_spacing_m, not
    # sqrt(2) times it) and at least 0.92 spacing from every axis slot: 8 followers all
    # within the radio's reach of the master (DESIGN radio: 27 % loss at 3 m, 52 % at 4.2 m).
    "back_left_down": (-_CORNER, -_CORNER, _CORNER),
    "back_right_down": (-_CORNER, _CORNER, _CORNER),
    "back_left_up": (-_CORNER, -_CORNER, -_CORNER),
    "back_right_up": (-_CORNER, _CORNER, -_CORNER),
}
SlotName = Literal[
    "up", "down", "left", "right", "back", "back_left", "back_right",
    "back_up", "back_down", "front_left", "front_right",
    "back_left_down", "back_right_down", "back_left_up", "back_right_up",
]

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

DEFAULT_FORMATION: tuple[str, ...] = (
    "up", "down", "left", "right", "back", "back_left", "back_right", "back_up",
    "back_down", "front_left", "front_right",
)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)


class Home(Strict):
    lat_deg: Annotated[float, Field(ge=-90, le=90)] = 47.397742
    lon_deg: Annotated[float, Field(ge=-180, le=180)] = 8.545594
    alt_m: Annotated[float, Field(ge=-500, le=9000)] = 488.0


class SwarmCompute(Strict):
    master: str = "tx2"
    followers: tuple[str, ...] | None = None


class Swarm(Strict):
    followers: Annotated[int, Field(ge=1, le=11)]
    slot_spacing_m: Pos = 3.0
    formation: tuple[SlotName, ...] | None = None
    min_separation_m: Pos = 1.5
    compute: SwarmCompute = SwarmCompute()
    # A follower hearing no broadcast this long flies to its slot by the flight plan until they
    # return (fieldbci/faults/fallback.py); None: it flies its policy whatever it hears (as before).
    link_timeout_s: Pos | None = None
    # Every follower's velocity command keeps it able to stop this far from each other vehicle
    # (PX4's collision prevention, CP_DIST; fieldbci/core/collision.py); None: no such guard.
    collision_prevention_m: Pos | None = None

    @model_validator(mode="after")
    def _formation_length(self) -> Swarm:
        if self.formation is not None:
            if len(self.formation) != self.followers:
                raise ValueError(
                    f"formation: has {len(self.formation)} slot names, swarm.followers is {self.followers}"
                )
            if len(set(self.formation)) != len(self.formation):
                raise ValueError("formation: slot names must be distinct")
        if self.compute.followers is not None and len(self.compute.followers) != self.followers:
            raise ValueError(
                f"compute.followers: has {len(self.compute.followers)} profiles, swarm.followers is {self.followers}"
            )
        return self

    @property
    def slots(self) -> tuple[str, ...]:
        return tuple(self.formation) if self.formation is not None else DEFAULT_FORMATION[: self.followers]

    @property
    def follower_profiles(self) -> tuple[str, ...]:
        if self.compute.followers is not None:
            return tuple(self.compute.followers)
        return tuple("nano" if i % 2 == 0 else "tx2" for i in range(self.followers))


class Spiral(Strict):
    center_ned_m: Vec2 = (0.0, 0.0)
    start_radius_m: Pos
    end_radius_m: Pos
    turns: Pos
    start_alt_m: Pos  # above home
    end_alt_m: Pos
    start_angle_deg: float = 0.0  # angle of the start point from north, clockwise seen from above


class HoverPoint(Strict):
    at: Annotated[float, Field(ge=0, le=1)]
    hover_s: NonNeg = 10.0


class PathSpec(Strict):
    spiral: Spiral
    cruise_speed_mps: Annotated[float, Field(gt=0, le=20)] = 9.0
    hover_points: tuple[HoverPoint, ...] = (
        HoverPoint(at=0.25),
        HoverPoint(at=0.5),
        HoverPoint(at=0.75),
    )
    settle_tolerance_m: Pos = 1.0
    settle_timeout_s: NonNeg = 30.0
    accel_mps2: Annotated[float, Field(gt=0, le=10)] = 3.0  # master's speed ramps into and out of hovers

    @model_validator(mode="after")
    def _hover_order(self) -> PathSpec:
        ats = [h.at for h in self.hover_points]
        if any(b <= a for a, b in zip(ats, ats[1:], strict=False)):
            raise ValueError("hover_points: `at` values must be strictly increasing")
        return self


class Burst(Strict):
    """Gilbert-Elliott two-state loss per link, evolving in sim time.

    Each link is in a good or a bad state; it leaves good for bad at `good_to_bad_hz` and bad
    for good at `bad_to_good_hz` (exponential sojourns), and a packet sent while the link is
    bad is dropped with probability `bad_loss` (`good_loss` while good), on top of the SINR
    outage. Stationary bad fraction = g2b / (g2b + b2g); mean bad sojourn = 1 / b2g.
    `burst: {}` turns it on with these defaults; docs/radio.md has the closed forms.
    """

    good_to_bad_hz: NonNeg = 0.5
    bad_to_good_hz: Pos = 1.0
    bad_loss: Annotated[float, Field(ge=0, le=1)] = 1.0
    good_loss: Annotated[float, Field(ge=0, le=1)] = 0.0


class Radio(Strict):
    tx_power_w: Pos = 0.1
    bandwidth_hz: Pos = 1.0e6
    path_loss_exponent: Annotated[float, Field(ge=1.0, le=6.0)] = 2.5
    noise_w: Pos = 1.0e-13
    interference_w: NonNeg = 1.0e-3
    sinr_threshold_db: float = 3.0
    rayleigh_fading: bool = True
    message_bits: Annotated[int, Field(gt=0)] = 2048
    broadcast_hz: Annotated[float, Field(gt=0, le=400)] = 10.0
    # Beyond the paper's i.i.d. SINR outage (all default to off = the paper's link); applied in
    # this order by fieldbci.radio.channel, every knob documented in docs/radio.md:
    extra_loss: Annotated[float, Field(ge=0, le=1)] = 0.0  # independent drop probability per packet
    burst: Burst | None = None  # Gilbert-Elliott bursts of loss (fading, occlusion, interference)
    latency_s: NonNeg = 0.0  # extra delivery delay on top of eq. 8
    jitter_s: NonNeg = 0.0  # extra delay varies uniformly in +-jitter_s around latency_s (never below 0), as netem


class ComputeProfile(Strict):
    cpu_hz: Pos


class Compute(Strict):
    profiles: dict[str, ComputeProfile] = {
        "tx2": ComputeProfile(cpu_hz=2.0e9),
        "nano": ComputeProfile(cpu_hz=1.4e9),
    }
    workload_cycles_per_bit: Pos = 1000.0
    sample_bits: Annotated[int, Field(gt=0)] = 4096
    xi: Pos = 1.0e-28


class Sensors(Strict):
    gps_noise_m: NonNeg = 0.3  # std of the position estimate's error (per axis)
    vel_noise_mps: NonNeg = 0.1  # std of the velocity estimate's white noise (per axis)
    pos_error_tau_s: NonNeg = 2.0  # correlation time of the position error (EKF fed by GPS)


class Environment(Strict):
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    gust_std_mps: NonNeg = 0.0


class Geofence(Strict):
    max_radius_m: Pos = 150.0
    max_alt_m: Pos = 80.0
    action: Literal["hold", "rtl"] = "hold"


class Scoring(Strict):
    action_tolerance_mps: Pos = 1.0
    action_delay_s: NonNeg = 1.0


class MissionModel(Strict):
    name: Annotated[str, Field(min_length=1, max_length=100)]
    home: Home = Home()
    swarm: Swarm
    path: PathSpec
    radio: Radio = Radio()
    compute: Compute = Compute()
    sensors: Sensors = Sensors()
    environment: Environment = Environment()
    geofence: Geofence = Geofence()
    scoring: Scoring = Scoring()
    faults: tuple[Fault, ...] = ()  # scripted failures, fieldbci/mission/faults.py

    @model_validator(mode="after")
    def _faults_fit(self) -> MissionModel:
        errs = fault_mission_errors(self.faults, self.swarm.followers, len(self.path.hover_points))
        if errs:
            raise ValueError(errs[0])
        return self

    @model_validator(mode="after")
    def _profiles_exist(self) -> MissionModel:
        known = set(self.compute.profiles)
        wanted = [("swarm.compute.master", self.swarm.compute.master)] + [
            (f"swarm.compute.followers.{i}", p) for i, p in enumerate(self.swarm.follower_profiles)
        ]
        for where, name in wanted:
            if name not in known:
                raise ValueError(f"{where}: unknown compute profile {name!r} (known: {sorted(known)})")
        return self
