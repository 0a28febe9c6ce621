"""`faults:` in a mission: scripted failures, as PX4's `failure` command and ArduPilot's SIM_* do.

    faults:
      - {kind: gps_loss, vehicle: 2, at_s: 30.0, duration_s: 10.0}
      - {kind: motor_failure, vehicle: 4, at_hover: 1, motor: 2, thrust_fraction: 0.0}
      - {kind: wind_gust, at_s: 20.0, duration_s: 5.0, vector_ned_mps: [0.0, 6.0, 0.0]}

Every fault has a `kind`, a start and (where it makes sense) a `duration_s`:
- `vehicle`: an index (0 = master, 1..N = followers) or `followers` (all of them); not for
  `wind_gust`, which blows on every vehicle.
- start: `at_s` (sim seconds after the master's takeoff command, the /mission `takeoff`
  record, in the headless runner and SITL alike) or `at_hover: N` (when the master starts
  hover point N, 0-based, its /mission `hover_start`); exactly one of the two.
- `duration_s`: absent = until the end of the trial. Kinds that cannot end (`vehicle_crash`,
  `battery_drop`: charge does not come back) take none; `gps_glitch` and `wind_gust` need one.

Kind-specific fields: `gps_glitch.offset_ned_m` (the position jump, NED metres),
`motor_failure.motor` (1..4, PX4's numbering of the quad X: 1 front right, 2 back left,
3 front left, 4 back right) and `thrust_fraction` (0 = dead), `battery_drop.remaining` (the
charge jumps to that fraction), `wind_gust.vector_ned_mps` (added to the mission's wind).
Checks needing the whole mission (a vehicle that does not exist, a hover point the path
lacks) are in `fault_mission_errors`, called by the mission's own validator.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

FAULT_KINDS: tuple[str, ...] = (
    "gps_loss", "gps_glitch", "motor_failure", "radio_blackout", "gcs_link_loss",
    "vehicle_crash", "battery_drop", "wind_gust",
)

NonNeg = Annotated[float, Field(ge=0)]
Pos = Annotated[float, Field(gt=0)]


def _vehicle_ref(value: Any) -> Any:
    """An index >= 0 or `followers`, said in one message (not one per union branch)."""
    if value == "followers" or (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
        return value
    raise ValueError(f"must be a vehicle index (0 = master, 1..N = followers) or `followers`, got {value!r}")


VehicleRef = Annotated[int | Literal["followers"], BeforeValidator(_vehicle_ref)]


class _Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)

    at_s: NonNeg | None = None
    at_hover: Annotated[int, Field(ge=0)] | None = None
    duration_s: Pos | None = None

    @model_validator(mode="after")
    def _one_start(self) -> _Fault:
        if (self.at_s is None) == (self.at_hover is None):
            raise ValueError("at_s: give exactly one start, `at_s` or `at_hover`")
        return self

    @property
    def kind_name(self) -> str:
        return str(getattr(self, "kind"))  # noqa: B009 - every subclass declares `kind`

    def vehicles(self, n_vehicles: int) -> tuple[int, ...]:
        """The vehicle indices this fault hits (wind: every vehicle)."""
        ref = getattr(self, "vehicle", "all")
        if ref == "followers":
            return tuple(range(1, n_vehicles))
        if ref == "all":
            return tuple(range(n_vehicles))
        return (int(ref),)

    def describe(self) -> str:
        """One line for /events: what, where (the vehicle is in the record), how long."""
        start = f"at {self.at_s:g} s" if self.at_s is not None else f"at hover {self.at_hover}"
        dur = f"for {self.duration_s:g} s" if self.duration_s is not None else "until the end"
        extra = "".join(f", {n}={getattr(self, n)}" for n in type(self).model_fields
                        if n not in ("kind", "vehicle", "at_s", "at_hover", "duration_s"))
        return f"{self.kind_name} {start} {dur}{extra}"


class _OnVehicle(_Fault):
    vehicle: VehicleRef


class GpsLoss(_OnVehicle):
    """No fix: fix type 0, no satellites; the estimate drifts as an EKF without GPS does."""

    kind: Literal["gps_loss"]


class GpsGlitch(_OnVehicle):
    """The position fix (and so the estimate) jumps by `offset_ned_m` for `duration_s`."""

    kind: Literal["gps_glitch"]
    offset_ned_m: tuple[float, float, float]
    duration_s: Pos


class MotorFailure(_OnVehicle):
    """Motor `motor`'s thrust scaled by `thrust_fraction` in the JSBSim model (0 = dead)."""

    kind: Literal["motor_failure"]
    motor: Annotated[int, Field(ge=1, le=4)]
    thrust_fraction: Annotated[float, Field(ge=0, le=1)] = 0.0


class RadioBlackout(_OnVehicle):
    """The follower hears no broadcast of the master."""

    kind: Literal["radio_blackout"]


class GcsLinkLoss(_OnVehicle):
    """The MAVLink link between the vehicle and its controller is cut both ways."""

    kind: Literal["gcs_link_loss"]


class _Permanent(_OnVehicle):
    @model_validator(mode="after")
    def _no_end(self) -> _Permanent:
        if self.duration_s is not None:
            raise ValueError(f"duration_s: a {self.kind_name} does not end; leave duration_s out")
        return self


class VehicleCrash(_Permanent):
    """A dead autopilot: the vehicle stops answering and its motors stop."""

    kind: Literal["vehicle_crash"]


class BatteryDrop(_Permanent):
    """The battery's charge jumps to `remaining` (0..1); PX4's thresholds then act."""

    kind: Literal["battery_drop"]
    remaining: Annotated[float, Field(ge=0, le=1)]


class WindGust(_Fault):
    """`vector_ned_mps` added to the wind on every vehicle for `duration_s`."""

    kind: Literal["wind_gust"]
    vector_ned_mps: tuple[float, float, float]
    duration_s: Pos


Fault = Annotated[
    GpsLoss | GpsGlitch | MotorFailure | RadioBlackout | GcsLinkLoss | VehicleCrash | BatteryDrop | WindGust,
    Field(discriminator="kind"),
]


def fault_mission_errors(faults: tuple[Fault, ...], n_followers: int, n_hover_points: int) -> list[str]:
    """What only the whole mission can say: each line `faults.I.FIELD: problem`."""
    errs: list[str] = []
    for i, f in enumerate(faults):
        ref = getattr(f, "vehicle", None)
        if isinstance(ref, int) and ref > n_followers:
            errs.append(f"faults.{i}.vehicle: no vehicle {ref}: the mission has vehicles 0..{n_followers} "
                        "(0 = master)")
        if f.kind == "radio_blackout" and ref == 0:
            errs.append(f"faults.{i}.vehicle: radio_blackout is for a follower (the master sends, it hears "
                        "no broadcast); give 1..N or `followers`")
        if f.at_hover is not None and f.at_hover >= n_hover_points:
            errs.append(f"faults.{i}.at_hover: no hover point {f.at_hover}: the path has {n_hover_points} "
                        f"(0..{n_hover_points - 1})")
    return errs
