"""Load a mission YAML into a frozen `Mission`; every error names its field path."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import ValidationError

from fieldbci.core.collision import estimate_margin_m
from fieldbci.core.frames import Geodetic
from fieldbci.errors import FieldbciError
from fieldbci.mission.faults import FAULT_KINDS
from fieldbci.mission.path import SpiralPath
from fieldbci.mission.schema import (
    Compute,
    Environment,
    Geofence,
    MissionModel,
    PathSpec,
    Radio,
    Scoring,
    Sensors,
    Swarm,
)
from fieldbci.mission.slots import min_pairwise_distance_m, slot_offsets_frd_m

# The F450 in JSBSim banks at most about MAX_BANK_RAD under the flight controller's tilt
# limit; a coordinated turn at speed v and radius r needs tan(bank) = v^2 / (g r).
MAX_BANK_RAD = math.radians(30.0)
G_MPS2 = 9.80665


# Schema fields added after checkpoints and logs were first hashed (section -> field names).
HASH_LATER_FIELDS: dict[str, tuple[str, ...]] = {
    "radio": ("extra_loss", "burst", "latency_s", "jitter_s"),
    "swarm": ("link_timeout_s", "collision_prevention_m"),
}


class MissionError(FieldbciError):
    """A mission file that cannot be flown; `details` holds one line per problem."""


@dataclass(frozen=True)
class Mission:
    """A validated mission: the typed spec, the YAML text as given, and derived geometry."""

    spec: MissionModel
    yaml_text: str
    source: str = "<string>"
    _path: SpiralPath = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_path", SpiralPath(self.spec.path.spiral))

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def home(self) -> Geodetic:
        h = self.spec.home
        return Geodetic(h.lat_deg, h.lon_deg, h.alt_m)

    @property
    def swarm(self) -> Swarm:
        return self.spec.swarm

    @property
    def path(self) -> PathSpec:
        return self.spec.path

    @property
    def radio(self) -> Radio:
        return self.spec.radio

    @property
    def compute(self) -> Compute:
        return self.spec.compute

    @property
    def sensors(self) -> Sensors:
        return self.spec.sensors

    @property
    def environment(self) -> Environment:
        return self.spec.environment

    @property
    def geofence(self) -> Geofence:
        return self.spec.geofence

    @property
    def scoring(self) -> Scoring:
        return self.spec.scoring

    @property
    def spiral(self) -> SpiralPath:
        return self._path

    @property
    def n_followers(self) -> int:
        return self.spec.swarm.followers

    @property
    def n_vehicles(self) -> int:
        return self.spec.swarm.followers + 1

    def slot_offsets_frd_m(self) -> NDArray[np.float64]:
        return slot_offsets_frd_m(self.spec.swarm)

    def cpu_hz(self) -> NDArray[np.float64]:
        """(n_vehicles,) CPU frequency of each vehicle's compute profile, master first."""
        names = (self.spec.swarm.compute.master, *self.spec.swarm.follower_profiles)
        return np.array([self.spec.compute.profiles[n].cpu_hz for n in names])

    @property
    def sha256(self) -> str:
        """Hash of the validated content (not of formatting), for checkpoint/mission matching.

        Fields the schema gained later (`HASH_LATER_FIELDS`) are left out while they hold their
        default: a new knob must not change the hash of every mission written before it, or
        every earlier checkpoint and log would stop matching the mission it was made on.
        """
        exclude: dict[str, set[str]] = {}
        for section, names in HASH_LATER_FIELDS.items():
            model = getattr(self.spec, section)
            fields = type(model).model_fields
            at_default = {n for n in names if getattr(model, n) == fields[n].default}
            if at_default:
                exclude[section] = at_default
        if not self.spec.faults:  # `faults:` came later too: a mission without any hashes as before
            exclude["faults"] = True  # type: ignore[assignment]
        return hashlib.sha256(self.spec.model_dump_json(exclude=exclude).encode()).hexdigest()  # type: ignore[arg-type]

    def summary(self) -> str:
        hp = len(self.path.hover_points)
        return (
            f"{self.source}: ok: {self.name}: {self.n_followers} followers "
            f"({', '.join(self.swarm.slots)}), spiral {self.spiral.length_m:.0f} m at "
            f"{self.path.cruise_speed_mps:g} m/s, {hp} hover point{'s' if hp != 1 else ''}"
        )


def _loc(loc: tuple[int | str, ...]) -> str:
    return ".".join(str(p) for p in loc) or "<top>"


def _message(err: Any) -> str:
    kind = err.get("type", "")
    ctx = err.get("ctx") or {}
    if kind == "greater_than":
        return f"must be > {ctx.get('gt')}"
    if kind == "greater_than_equal":
        return f"must be >= {ctx.get('ge')}"
    if kind == "less_than_equal":
        return f"must be <= {ctx.get('le')}"
    if kind == "less_than":
        return f"must be < {ctx.get('lt')}"
    if kind == "missing":
        return "required field is missing"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "finite_number":
        return "must be a finite number"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}"
    if kind == "union_tag_invalid":  # faults: an unknown `kind`
        return f"unknown kind {ctx.get('tag')!r} (known: {ctx.get('expected_tags')})"
    if kind == "union_tag_not_found":
        return "required field is missing"
    msg = str(err.get("msg", "invalid"))
    return msg.removeprefix("Value error, ")


def _without_union_tags(loc: tuple[int | str, ...]) -> tuple[int | str, ...]:
    """`faults.0.gps_loss.at_s` -> `faults.0.at_s`: pydantic names the kind a fault was read
    as; the user's file has no such level."""
    out: list[int | str] = []
    for i, p in enumerate(loc):
        if i >= 2 and loc[i - 2] == "faults" and isinstance(loc[i - 1], int) and p in FAULT_KINDS:
            continue
        out.append(p)
    return tuple(out)


def _format_validation(exc: ValidationError) -> list[str]:
    lines: list[str] = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        loc = _without_union_tags(loc)
        msg = _message(err)
        if err.get("type") in ("union_tag_invalid", "union_tag_not_found"):
            loc = (*loc, "kind")
        # Model-level validators report "field: problem" in their message; keep the path whole.
        if err.get("type") == "value_error" and ": " in msg:
            sub, _, rest = msg.partition(": ")
            loc = (*loc, sub)
            msg = rest
        lines.append(f"{_loc(loc)}: {msg}")
    return lines


def geometry_errors(m: Mission) -> list[str]:
    """Checks a schema cannot make: slot spacing, bank needed by the spiral, the geofence."""
    errs: list[str] = []
    sw = m.swarm
    pts = np.vstack([np.zeros((1, 3)), m.slot_offsets_frd_m()])
    dmin = min_pairwise_distance_m(pts)
    if dmin < sw.min_separation_m:
        errs.append(
            f"swarm.slot_spacing_m: slots come {dmin:.2f} m apart, closer than "
            f"swarm.min_separation_m ({sw.min_separation_m:g} m)"
        )
    cp = sw.collision_prevention_m
    cp_margin_m = estimate_margin_m(m.sensors.gps_noise_m)  # the guard keeps its distance plus the estimates' error
    if cp is not None and cp + cp_margin_m >= dmin:
        # The guard would keep every pair of neighbours further apart than their slots are.
        errs.append(
            f"swarm.collision_prevention_m: {cp:g} m plus the estimates' error ({cp_margin_m:.2f} m, "
            f"sqrt(2) sensors.gps_noise_m) is not below the distance between the closest "
            f"slots ({dmin:.2f} m): the followers could not hold their slots"
        )
    v = m.path.cruise_speed_mps
    r_min = m.spiral.min_radius_of_curvature_m()
    bank = math.atan(v * v / (G_MPS2 * r_min))
    if bank > MAX_BANK_RAD:
        r_needed = v * v / (G_MPS2 * math.tan(MAX_BANK_RAD))
        errs.append(
            f"path.spiral: tightest turn radius {r_min:.1f} m at {v:g} m/s needs "
            f"{math.degrees(bank):.0f} deg of bank, more than the airframe's "
            f"{math.degrees(MAX_BANK_RAD):.0f} deg (radius >= {r_needed:.1f} m needed)"
        )
    s = np.linspace(0.0, m.spiral.length_m, 512)
    path_pts = m.spiral.position_ned(s)
    # The followers fly around the master: the fence must hold the path plus the formation.
    reach_m = float(np.linalg.norm(m.slot_offsets_frd_m(), axis=1).max())
    radius = float(np.linalg.norm(path_pts[:, :2], axis=1).max()) + reach_m
    if radius > m.geofence.max_radius_m:
        errs.append(
            f"geofence.max_radius_m: path and formation reach {radius:.1f} m from home, "
            f"outside the fence ({m.geofence.max_radius_m:g} m)"
        )
    alt = float((-path_pts[:, 2]).max()) + reach_m
    if alt > m.geofence.max_alt_m:
        errs.append(
            f"geofence.max_alt_m: path and formation reach {alt:.1f} m above home, "
            f"above the fence ({m.geofence.max_alt_m:g} m)"
        )
    low = float((-path_pts[:, 2]).min()) - reach_m
    if low < 2.0:
        errs.append(
            f"path.spiral: the formation comes down to {low:.1f} m above home; keep it above 2 m"
        )
    return errs



def yaml_mapping(text: str, source: str, kind: str, error: type[FieldbciError]) -> dict[str, Any]:
    """`yaml.safe_load` of a file that must hold one mapping (a mission, a family, a campaign):
    YAML syntax errors with line and column, an empty file and a non-mapping become `error`."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise error(f"{source}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        raise error(f"{source}: empty {kind} file")
    if not isinstance(data, dict):
        raise error(f"{source}: a {kind} must be a YAML mapping, got {type(data).__name__}")
    return data


def parse_mission(text: str, source: str = "<string>") -> Mission:
    """Parse and validate mission YAML text. Raises MissionError listing every problem."""
    data = yaml_mapping(text, source, "mission", MissionError)
    try:
        spec = MissionModel.model_validate(data)
    except ValidationError as exc:
        raise MissionError(f"{source}: invalid mission", details=_format_validation(exc)) from None
    mission = Mission(spec=spec, yaml_text=text, source=source)
    errs = geometry_errors(mission)
    if errs:
        raise MissionError(f"{source}: mission cannot be flown", details=errs)
    return mission


def load_mission(path: str | Path) -> Mission:
    """Load a mission YAML file. Raises MissionError naming the file and each problem."""
    p = Path(path)
    if p.is_dir():
        raise MissionError(f"{p}: is a directory, not a mission file")
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise MissionError(f"{p}: no such file") from None
    except OSError as exc:
        raise MissionError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise MissionError(f"{p}: not a text file (not UTF-8)") from None
    return parse_mission(text, source=str(p))
