"""A campaign expanded: missions x policies x vary values into cells, cells into runs.

Everything a run needs is checked here, before anything flies: mission files and family
entries, checkpoints (readable, and their swarm size), dotted paths, and every varied
mission re-validated by the mission loader.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fieldbci.campaign.spec import BUILTIN_POLICIES, CampaignError, CampaignModel, FamilyEntry
from fieldbci.campaign.vary import canonical, numeric_value, path_problem, set_path
from fieldbci.errors import FieldbciError
from fieldbci.mission.family import generate, load_family
from fieldbci.mission.loader import Mission, load_mission, parse_mission

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MissionSource:
    label: str  # as the campaign names it: the file, or "FAMILY@seed/i"
    mission: Mission


@dataclass(frozen=True)
class PolicySource:
    label: str  # as the campaign names it
    path: str  # absolute checkpoint path, or the builtin's name
    n_followers: int | None  # from the checkpoint header; None = fits every mission
    algo: str
    sha256: str


@dataclass(frozen=True)
class Cell:
    """One point of the grid; `key` (JSON) identifies it, `cell_id` is its hash."""

    mission_label: str
    policy: PolicySource
    vary: tuple[tuple[str, Any], ...]
    mission: Mission  # with the vary values applied, validated
    key: str
    cell_id: str

    @property
    def n_followers(self) -> int:
        return self.mission.n_followers


@dataclass(frozen=True)
class RunTask:
    cell: Cell
    index: int  # k: 0..runs-1
    seed: int  # campaign seed + k
    run_id: str


@dataclass
class Plan:
    spec: CampaignModel
    cells: list[Cell]
    runs_per_cell: int
    skipped: list[str] = field(default_factory=list)  # one line per (mission, policy) that does not fit

    @property
    def vary_paths(self) -> tuple[str, ...]:
        return tuple(self.spec.grid.vary)

    def tasks(self) -> list[RunTask]:
        out = []
        for cell in self.cells:
            for k in range(self.runs_per_cell):
                s = self.spec.seed + k
                out.append(RunTask(cell=cell, index=k, seed=s, run_id=run_id(cell.cell_id, s)))
        return out


def run_id(cell_id: str, seed: int) -> str:
    """A run's identity: its cell and its seed (the executor, the order, the machine: no)."""
    return hashlib.sha256(f"{cell_id}/{seed}".encode()).hexdigest()[:20]


def _resolve(path_text: str, base: Path) -> Path | None:
    p = Path(path_text)
    if p.exists():
        return p
    alt = base / p
    return alt if not p.is_absolute() and alt.exists() else None


def _generate(entry: FamilyEntry, base: Path, where: str) -> list[MissionSource]:
    fam = _resolve(entry.family, base)
    if fam is None:
        raise CampaignError(f"{where}.family: no such file {entry.family!r}")
    try:
        missions = generate(load_family(fam), entry.n, entry.seed).missions
    except FieldbciError as exc:
        raise CampaignError(f"{where}: {exc}") from None
    return [MissionSource(f"{entry.family}@{entry.seed}/{i}", m) for i, m in enumerate(missions)]


def _missions(spec: CampaignModel, base: Path, problems: list[str]) -> list[MissionSource]:
    out: list[MissionSource] = []
    for i, entry in enumerate(spec.grid.mission):
        where = f"grid.mission.{i}"
        try:
            if isinstance(entry, FamilyEntry):
                out.extend(_generate(entry, base, where))
                continue
            p = _resolve(entry, base)
            if p is None:
                problems.append(f"{where}: no such file {entry!r}")
                continue
            out.append(MissionSource(entry, load_mission(p)))
        except FieldbciError as exc:
            problems.append(f"{where}: {exc}".replace("\n", "\n    "))
    return out


def _policies(spec: CampaignModel, base: Path, problems: list[str]) -> list[PolicySource]:
    out: list[PolicySource] = []
    for i, name in enumerate(spec.grid.policy):
        where = f"grid.policy.{i}"
        if name in BUILTIN_POLICIES:
            if name == "hover" and spec.runner == "sitl":
                problems.append(f"{where}: 'hover' followers exist only for runner: headless")
            out.append(PolicySource(name, name, None, name, ""))
            continue
        p = _resolve(name, base)
        if p is None:
            problems.append(f"{where}: no such checkpoint {name!r} (or one of {', '.join(BUILTIN_POLICIES)})")
            continue
        # torch is imported only when a checkpoint is named
        from fieldbci.learning.checkpoint import load_checkpoint
        from fieldbci.learning.policy import file_sha256

        try:
            header, _ = load_checkpoint(p)
        except FieldbciError as exc:
            problems.append(f"{where}: {exc}".replace("\n", "\n    "))
            continue
        n = header.get("n_followers")
        out.append(PolicySource(name, str(p.resolve()), None if n is None else int(n),
                                str(header.get("algorithm", "?")), file_sha256(p)))
    return out


def _vary_problems(spec: CampaignModel) -> list[str]:
    problems = []
    for dotted in spec.grid.vary:
        why = path_problem(dotted)
        if why is not None:
            problems.append(f"grid.vary.{dotted}: unknown mission field: {why}")
    return problems


def _apply(src: MissionSource, assignment: tuple[tuple[str, Any], ...]) -> Mission:
    """The mission of `src` with the assignment applied, re-validated (MissionError if not)."""
    if not assignment:
        return src.mission
    data = yaml.safe_load(src.mission.yaml_text)
    for dotted, value in assignment:
        try:
            data = set_path(data, dotted, value)
        except (IndexError, KeyError, ValueError, TypeError):
            raise FieldbciError(f"{dotted}: the mission has no such item to set") from None
    text = yaml.safe_dump(data, sort_keys=False)
    return parse_mission(text, source=f"{src.label} with {', '.join(f'{k}={canonical(v)}' for k, v in assignment)}")


def _check_values(spec: CampaignModel, missions: list[MissionSource], problems: list[str]) -> None:
    """Each value alone on each mission first: the error then names the value at fault."""
    for dotted, values in spec.grid.vary.items():
        for j, value in enumerate(values):
            for src in missions:
                try:
                    _apply(src, ((dotted, value),))
                except FieldbciError as exc:
                    detail = "; ".join([exc.message.split(": ", 1)[-1], *exc.details]) if exc.details else exc.message
                    problems.append(f"grid.vary.{dotted}.{j}: value {canonical(value)} on {src.label}: {detail}")
                    break


def cell_key(spec: CampaignModel, mission_label: str, policy_label: str,
             assignment: tuple[tuple[str, Any], ...]) -> str:
    key: dict[str, Any] = {
        "campaign": spec.name, "runner": spec.runner, "mission": mission_label, "policy": policy_label,
        "vary": {k: v for k, v in assignment}, "max_sim_s": spec.max_sim_s,
    }
    if spec.runner == "sitl":
        key["speed"] = spec.sitl_speed_label
    return json.dumps(key, sort_keys=True, separators=(",", ":"), default=str)


def expand(spec: CampaignModel, *, base_dir: str | os.PathLike[str] = ".", runs: int | None = None) -> Plan:
    """Check everything and build the plan; CampaignError listing every problem otherwise.

    `runs` overrides the file's runs per cell (recorded in every row).
    """
    base = Path(base_dir)
    problems = _vary_problems(spec)
    missions = _missions(spec, base, problems)
    policies = _policies(spec, base, problems)
    if not problems:
        _check_values(spec, missions, problems)
    if problems:
        raise CampaignError("campaign cannot be run", details=problems)
    paths = list(spec.grid.vary)
    combos = list(itertools.product(*(spec.grid.vary[p] for p in paths))) if paths else [()]
    cells: list[Cell] = []
    skipped: list[str] = []
    for src in missions:
        fits = [p for p in policies if p.n_followers is None or p.n_followers == src.mission.n_followers]
        for p in policies:
            if p not in fits:
                skipped.append(f"skipped: policy {p.label} (trained for {p.n_followers} followers) does not fit "
                               f"mission {src.label} ({src.mission.n_followers} followers)")
        for combo in combos:
            assignment = tuple(zip(paths, combo, strict=True))
            try:
                mission = _apply(src, assignment)
            except FieldbciError as exc:
                problems.append(f"grid.vary: {exc}".replace("\n", "\n    "))
                continue
            for p in fits:
                key = cell_key(spec, src.label, p.label, assignment)
                cid = hashlib.sha256(key.encode()).hexdigest()[:16]
                cells.append(Cell(src.label, p, assignment, mission, key, cid))
    if problems:
        raise CampaignError("campaign cannot be run", details=problems)
    if not cells:
        raise CampaignError("campaign has no cell to run: no policy fits any mission", details=skipped)
    if len({c.cell_id for c in cells}) != len(cells):
        raise CampaignError("campaign names the same cell twice (a mission or policy listed twice?)")
    return Plan(spec=spec, cells=cells, runs_per_cell=spec.runs if runs is None else runs, skipped=skipped)


def vary_columns(cell: Cell) -> dict[str, Any]:
    """The cell's vary values as result columns: `vary.PATH` (canonical JSON) and
    `vary_x.PATH` (its position on a figure's x axis)."""
    out: dict[str, Any] = {}
    for dotted, value in cell.vary:
        out[f"vary.{dotted}"] = canonical(value)
        out[f"vary_x.{dotted}"] = numeric_value(value)
    return out
