"""The campaign file: a sweep in one YAML file, validated with field paths like a mission.

    name: hover-points
    runner: headless          # headless (JSBSim in-process) or sitl (the full MAVLink stack)
    runs: 100                 # independent runs per cell; run k of a cell uses seed + k
    seed: 1000
    timeout_s: 1800           # wall-clock limit of one run; past it the run is a failed row
    max_sim_s: null           # optional: stop each flight after this much sim time
    speed: 5.0                # sitl only, lockstep: at most x real time (0.1..20) or max (default 5)
    grid:
      mission: [missions/spiral_5.yaml, {family: missions/families/f.yaml, n: 4, seed: 7}]
      policy: [missions/policies/bci_spiral5.pt, expert-telemetry]
      vary: {compute.workload_cycles_per_bit: [500, 1000, 2000]}

Paths in `grid` are relative to the current directory (as on the command line) or, failing
that, to the campaign file's directory.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fieldbci.core.rates import MAX_SPEED, MIN_SPEED
from fieldbci.errors import FieldbciError

# The loader's formatter turns pydantic errors into "field.path: problem" lines; reused so
# campaign and mission errors read the same.
from fieldbci.mission.loader import _format_validation, yaml_mapping

BUILTIN_POLICIES: tuple[str, ...] = ("expert", "expert-telemetry", "hover")
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"


class CampaignError(FieldbciError):
    """A campaign file that cannot be run; `details` holds one line per problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class FamilyEntry(_Strict):
    """Missions generated from a family file by seed (`fieldbci.api.generate_missions`)."""

    family: Annotated[str, Field(min_length=1)]
    n: Annotated[int, Field(ge=1, le=10_000)]
    seed: Annotated[int, Field(ge=0)] = 0


MissionEntry = Annotated[str, Field(min_length=1)] | FamilyEntry


class Grid(_Strict):
    mission: Annotated[tuple[MissionEntry, ...], Field(min_length=1)]
    policy: Annotated[tuple[Annotated[str, Field(min_length=1)], ...], Field(min_length=1)]
    vary: dict[str, Annotated[tuple[Any, ...], Field(min_length=1)]] = {}


class CampaignModel(_Strict):
    name: Annotated[str, Field(min_length=1, max_length=100, pattern=NAME_PATTERN)]
    runner: Literal["headless", "sitl"] = "headless"
    runs: Annotated[int, Field(ge=1, le=100_000)]
    seed: Annotated[int, Field(ge=0)] = 0
    timeout_s: Annotated[float, Field(gt=0)] = 1800.0
    max_sim_s: Annotated[float, Field(gt=0)] | None = None
    # SITL runs fly in lockstep: `speed` is an upper bound (0.1..20, as `fly --speed`), "max"
    # as fast as the machine allows; the numbers are the same either way.
    speed: float | Literal["max"] | None = None
    grid: Grid

    @field_validator("speed", mode="before")
    @classmethod
    def _speed_range(cls, v: Any) -> Any:
        if v is None or v == "max":
            return v
        if isinstance(v, bool) or not isinstance(v, int | float) or not MIN_SPEED <= v <= MAX_SPEED:
            raise ValueError(f"a number {MIN_SPEED:g}..{MAX_SPEED:g} (an upper bound in lockstep) or max, not {v!r}")
        return float(v)

    @model_validator(mode="after")
    def _speed_only_for_sitl(self) -> CampaignModel:
        if self.speed is not None and self.runner != "sitl":
            raise ValueError("speed: only for runner: sitl (headless runs fly as fast as the CPU allows)")
        return self

    @property
    def sitl_speed(self) -> float:
        """The SITL runs' speed bound (inf: "max")."""
        if self.speed == "max":
            return math.inf
        return 5.0 if self.speed is None else self.speed

    @property
    def sitl_speed_label(self) -> float | str:
        """`sitl_speed` as JSON can hold it: "max" or the number."""
        return "max" if self.speed == "max" else self.sitl_speed


def parse_campaign_text(text: str, source: str = "<string>") -> CampaignModel:
    """YAML text -> validated model (structure only; files and paths are checked by `cells`)."""
    data = yaml_mapping(text, source, "campaign", CampaignError)
    grid = data.get("grid")
    if isinstance(grid, dict) and not grid:
        raise CampaignError(f"{source}: invalid campaign", details=["grid: empty: give grid.mission and grid.policy"])
    try:
        return CampaignModel.model_validate(data)
    except ValidationError as exc:
        raise CampaignError(f"{source}: invalid campaign", details=_friendlier(_format_validation(exc))) from None


def _friendlier(lines: list[str]) -> list[str]:
    """A bad mission entry fails both branches of `file | {family, n, seed}`; pydantic names
    them after their types. Keep the branch the entry meant (a mapping meant a family)."""
    out: list[str] = []
    for line in lines:
        if ".constrained-str:" in line:
            entry = line.split(".constrained-str:")[0]
            if any(other.startswith(entry + ".FamilyEntry.") for other in lines):
                continue  # a mapping: its family errors say what is wrong
            out.append(f"{entry}: must be a mission file name or {{family: FILE, n: N, seed: S}}")
            continue
        if ".FamilyEntry:" in line:
            continue  # said by the line above
        field, _, msg = line.partition(": ")
        if "should have at least 1 item" in msg and any(o.startswith(field + ".") for o in lines):
            continue  # pydantic's echo of the bad items above, not an empty list
        out.append(line.replace(".FamilyEntry.", "."))
    return out


def read_campaign(path: str | os.PathLike[str]) -> tuple[CampaignModel, str]:
    """Read and structurally validate a campaign file; returns (model, YAML text)."""
    p = Path(path)
    if p.is_dir():
        raise CampaignError(f"{p}: is a directory, not a campaign file")
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise CampaignError(f"{p}: no such file") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{p}: not a text file (not UTF-8)") from None
    except OSError as exc:
        raise CampaignError(f"{p}: cannot read: {exc.strerror}") from None
    return parse_campaign_text(text, source=str(p)), text
