"""The mission-family YAML contract: a mission's fields, each a value or a distribution.

A family file has `family: NAME` at the top (a mission has `name:`), and the sections of a
mission. Every numeric field takes a fixed value, `{min, max}` (uniform; `log: true` for
log-uniform) or `{choice: [...]}` (see `fieldbci.mission.dist`). Defaults are the mission
defaults (DESIGN.md), fixed. What is not a mission field: `swarm.slots` (the slot set a
formation is drawn from), `path.hover_points` (how many, where, how long), the wind as speed
and direction, `radio.loss_at_slot` (a constraint, not a draw), `generator`, and
`swarm.link_timeout_s` and `swarm.collision_prevention_m` (settings of how the swarm is flown:
plain numbers, copied, never drawn).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, PlainValidator, model_validator

from fieldbci.mission.dist import Dist, number, options
from fieldbci.mission.schema import (
    SLOT_OFFSETS_FRD,
    Compute,
    Home,
    Scoring,
    SlotName,
)

Pos = Annotated[Dist, PlainValidator(number(gt=0))]
NonNeg = Annotated[Dist, PlainValidator(number(ge=0))]
Prob = Annotated[Dist, PlainValidator(number(ge=0, le=1))]
Real = Annotated[Dist, PlainValidator(number())]
Bool = Annotated[Dist, PlainValidator(options((True, False), "true/false"))]


def _setting(unit: str) -> Callable[[object], float | None]:
    """A validator for a setting of how the swarm flies (a number of `unit` > 0), never a distribution."""
    def check(value: object) -> float | None:
        if value is None:
            return None
        if isinstance(value, dict | list):
            raise ValueError(f"a plain number of {unit} (a setting copied into every mission, not drawn)")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"must be a number of {unit} > 0, got {value!r}")
        return float(value)
    return check


class FStrict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)


class FSwarm(FStrict):
    followers: Annotated[Dist, PlainValidator(number(integer=True, ge=1, le=11))]
    # The slot set formations are drawn from (distinct names, a random subset of `followers`).
    slots: tuple[SlotName, ...] = tuple(SLOT_OFFSETS_FRD)  # type: ignore[arg-type]
    slot_spacing_m: Pos = Dist.fixed(3.0)
    min_separation_m: Pos = Dist.fixed(1.5)
    # How the swarm is flown, not a condition drawn: a plain number copied into every mission
    # (the followers' link-loss fallback, `swarm.link_timeout_s`); None: missions have none.
    link_timeout_s: Annotated[float | None, PlainValidator(_setting("seconds"))] = None
    # The followers' collision prevention (`swarm.collision_prevention_m`), copied the same way.
    collision_prevention_m: Annotated[float | None, PlainValidator(_setting("metres"))] = None

    @model_validator(mode="after")
    def _slot_set(self) -> FSwarm:
        if not self.slots:
            raise ValueError("slots: empty slot set")
        if len(set(self.slots)) != len(self.slots):
            dup = sorted({s for s in self.slots if self.slots.count(s) > 1})
            raise ValueError(f"slots: slot names must be distinct ({', '.join(dup)} repeated)")
        if int(self.followers.hi) > len(self.slots):
            raise ValueError(
                f"followers: up to {self.followers.hi} followers but swarm.slots has only "
                f"{len(self.slots)} distinct slots"
            )
        return self


class FSpiral(FStrict):
    center_ned_m: tuple[float, float] = (0.0, 0.0)
    start_radius_m: Pos
    end_radius_m: Pos
    turns: Pos
    start_alt_m: Pos
    end_alt_m: Pos
    start_angle_deg: Real = Dist.fixed(0.0)


class FHoverPoints(FStrict):
    count: Annotated[Dist, PlainValidator(number(integer=True, ge=0, le=20))] = Dist.fixed(3)
    # even: at k/count (k = 1..count, the last at the spiral's end); random: sorted uniform
    # draws in (0, 1], at least `min_gap` apart (the last at 1.0 when `last_at_end`).
    placement: Annotated[Dist, PlainValidator(options(("even", "random"), "even/random"))] = Dist.fixed("even")
    hover_s: NonNeg = Dist.fixed(10.0)  # drawn for each hover point
    min_gap: Annotated[float, Field(gt=0, le=0.5)] = 0.05
    last_at_end: bool = True


class FPath(FStrict):
    spiral: FSpiral
    cruise_speed_mps: Annotated[Dist, PlainValidator(number(gt=0, le=20))] = Dist.fixed(9.0)
    hover_points: FHoverPoints = FHoverPoints()
    settle_tolerance_m: Pos = Dist.fixed(1.0)
    settle_timeout_s: NonNeg = Dist.fixed(30.0)
    accel_mps2: Annotated[Dist, PlainValidator(number(gt=0, le=10))] = Dist.fixed(3.0)


class FBurst(FStrict):
    good_to_bad_hz: NonNeg = Dist.fixed(0.5)
    bad_to_good_hz: Pos = Dist.fixed(1.0)
    bad_loss: Prob = Dist.fixed(1.0)
    good_loss: Prob = Dist.fixed(0.0)


class LossRange(FStrict):
    """Combined loss wanted at every slot's distance from the master (a constraint)."""

    min: Annotated[float, Field(ge=0, le=1)] = 0.0
    max: Annotated[float, Field(ge=0, le=1)] = 1.0

    @model_validator(mode="after")
    def _order(self) -> LossRange:
        if self.min > self.max:
            raise ValueError(f"min: {self.min:g} is above max {self.max:g}")
        return self


class FRadio(FStrict):
    tx_power_w: Pos = Dist.fixed(0.1)
    bandwidth_hz: Pos = Dist.fixed(1.0e6)
    path_loss_exponent: Annotated[Dist, PlainValidator(number(ge=1.0, le=6.0))] = Dist.fixed(2.5)
    noise_w: Pos = Dist.fixed(1.0e-13)
    interference_w: NonNeg = Dist.fixed(1.0e-3)
    sinr_threshold_db: Real = Dist.fixed(3.0)
    rayleigh_fading: Bool = Dist.fixed(True)
    message_bits: Annotated[Dist, PlainValidator(number(integer=True, gt=0))] = Dist.fixed(2048)
    broadcast_hz: Annotated[Dist, PlainValidator(number(gt=0, le=400))] = Dist.fixed(10.0)
    extra_loss: Prob = Dist.fixed(0.0)
    burst: FBurst | None = None  # absent: no bursts; present: every mission gets a drawn burst section
    latency_s: NonNeg = Dist.fixed(0.0)
    jitter_s: NonNeg = Dist.fixed(0.0)
    loss_at_slot: LossRange | None = None


class FSensors(FStrict):
    gps_noise_m: NonNeg = Dist.fixed(0.3)
    vel_noise_mps: NonNeg = Dist.fixed(0.1)
    pos_error_tau_s: NonNeg = Dist.fixed(2.0)


class FEnvironment(FStrict):
    wind_speed_mps: NonNeg = Dist.fixed(0.0)  # horizontal
    wind_from_deg: Real = Dist.fixed(0.0)  # where the wind comes from, clockwise from north
    wind_down_mps: Real = Dist.fixed(0.0)
    gust_std_mps: NonNeg = Dist.fixed(0.0)


class FGeofence(FStrict):
    max_radius_m: Pos = Dist.fixed(150.0)
    max_alt_m: Pos = Dist.fixed(80.0)
    action: Annotated[Dist, PlainValidator(options(("hold", "rtl"), "hold/rtl"))] = Dist.fixed("hold")


class Generator(FStrict):
    # Draws tried per mission before the family is declared infeasible.
    max_redraws: Annotated[int, Field(ge=1, le=100_000)] = 1000


class FamilyModel(FStrict):
    family: Annotated[str, Field(min_length=1, max_length=60, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    home: Home = Home()
    swarm: FSwarm
    path: FPath
    radio: FRadio = FRadio()
    compute: Compute = Compute()
    sensors: FSensors = FSensors()
    environment: FEnvironment = FEnvironment()
    geofence: FGeofence = FGeofence()
    scoring: Scoring = Scoring()
    generator: Generator = Generator()
