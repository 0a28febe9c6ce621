"""The fault campaign's table: per fault kind and mission, what the faults did across the runs.

For every run of a campaign whose missions carry `faults:` (a `vary: {faults: ...}` grid, or
faults in the mission files), from its results row and, where the row cannot settle it, its
log:
- the log: present, scored and not truncated (`logs complete`);
- followers lost: a follower that left the trial (taken out by a failsafe, its link, a crash)
  or whose slot error stayed above 5 m for 5 s while it was still in the formation
  (`scoring.lost`). Expected: a follower hit by a fault; a faulted master ends the mission and
  every follower holds, returns and lands (then a follower that did not land is unexpected);
- each separation violation (a pair closer than `swarm.min_separation_m`, one of them in the
  air) with its pair, time, closest distance and the fault it goes with: the fault that hit
  one of the two, else the newest fault started before it, else none;
- each fault's expected reaction (`EXPECTED`: PX4's parameters, the swarm's own timeout) raised
  within its limit, per run.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldbci.campaign.store import read_results
from fieldbci.errors import FieldbciError
from fieldbci.faults.nav import POSITION_INVALID_AFTER_S
from fieldbci.headless.autopilot import BAT_CRIT_THR, BAT_LOW_THR, COM_DL_LOSS_T_S, COM_OF_LOSS_T_S
from fieldbci.mission.loader import Mission
from fieldbci.scoring.lost import LOST_DURATION_S, LOST_ERROR_M, followers_lost_in_flight

STEP_TOL_S = 0.1  # two control steps: SITL acts at the step after the anchor, the check at the next
FALL_LIMIT_S = 5.0  # a dead quad falls from the formation's 20-35 m in under 3 s


@dataclass(frozen=True)
class Reaction:
    """What must follow a fault on its vehicle: a record `kind` whose message starts with `prefix`,
    within `limit_s` of the fault's start."""

    what: str
    kind: str
    prefix: str
    limit_s: float
    # The swarm's own reaction, due only while the formation flies (a follower landing after the
    # master's cruise ended flies no policy to leave).
    formation_only: bool = False


def expected(f: Any, link_timeout_s: float | None) -> list[Reaction]:
    """The reactions a fault `f` (a `mission.faults` entry) must get, with their limits."""
    kind, tol = f.kind, STEP_TOL_S
    if kind == "gps_loss" and (f.duration_s is None or f.duration_s > POSITION_INVALID_AFTER_S):
        return [Reaction(f"land at EKF2_NOAID_TOUT + COM_POS_FS_DELAY ({POSITION_INVALID_AFTER_S:g} s)",
                         "vehicle:failsafe", "position estimate invalid", POSITION_INVALID_AFTER_S + tol)]
    if kind == "gcs_link_loss":
        out = [Reaction("ground station reports it lost", "vehicle_lost", "", tol),
               Reaction(f"hold at COM_OF_LOSS_T ({COM_OF_LOSS_T_S:g} s)", "vehicle:failsafe", "offboard loss",
                        COM_OF_LOSS_T_S + tol)]
        if f.duration_s is None or f.duration_s > COM_DL_LOSS_T_S:
            out.append(Reaction(f"RTL at COM_DL_LOSS_T ({COM_DL_LOSS_T_S:g} s)", "vehicle:failsafe", "GCS link loss",
                                COM_DL_LOSS_T_S + tol))
        return out
    if kind == "battery_drop":
        if f.remaining <= BAT_CRIT_THR:
            return [Reaction(f"land at once (BAT_CRIT_THR {BAT_CRIT_THR:g})", "vehicle:failsafe", "battery critical",
                             tol)]
        if f.remaining <= BAT_LOW_THR:
            return [Reaction(f"RTL at once (BAT_LOW_THR {BAT_LOW_THR:g})", "vehicle:failsafe", "battery low", tol)]
        return []
    if kind == "motor_failure" and f.thrust_fraction == 0.0:
        return [Reaction(f"falls (no PX4 reaction): crashed within {FALL_LIMIT_S:g} s", "crashed", "", FALL_LIMIT_S)]
    if kind == "vehicle_crash":
        return [Reaction("ground station reports it lost", "vehicle_lost", "", tol),
                Reaction(f"falls: crashed within {FALL_LIMIT_S:g} s", "crashed", "", FALL_LIMIT_S)]
    if kind == "radio_blackout" and link_timeout_s is not None and (f.duration_s is None
                                                                    or f.duration_s > link_timeout_s + tol):
        return [Reaction(f"fly to its plan slot at swarm.link_timeout_s ({link_timeout_s:g} s)", "link_timeout", "",
                         link_timeout_s + tol, formation_only=True)]
    return []  # gps_glitch, wind_gust, a short fault: no failsafe is due (PX4 has none)


@dataclass
class Violation:
    mission: str
    seed: int
    pair: tuple[int, int]
    t_s: float
    closest_m: float
    duration_s: float
    fault: str  # "I kind (vehicles)" or "none"


@dataclass
class Group:
    """Runs of one fault kind on one mission."""

    kind: str
    mission: str
    script: str
    runs: int = 0
    flown: int = 0  # the trial ran to its end (landing) and wrote its log
    logs_complete: int = 0
    lost: int = 0
    expected_lost: int = 0
    unexpected: list[str] = field(default_factory=list)  # "seed N: follower K (why)"
    violations: list[Violation] = field(default_factory=list)
    reactions: dict[str, list[bool]] = field(default_factory=lambda: defaultdict(list))
    late_seeds: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))  # per reaction
    outcomes: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    failed_runs: list[str] = field(default_factory=list)


def _faults_of(row: dict[str, Any]) -> tuple[str, str]:
    """(kind label, script JSON) of a run's fault script."""
    script = row.get("vary.faults")
    faults = json.loads(script) if isinstance(script, str) else []
    kinds = sorted({f["kind"] for f in faults}) if faults else []
    return ("+".join(kinds) or "none"), (script or "[]")


def _row_json(row: dict[str, Any], key: str) -> Any:
    v = row.get(key)
    return json.loads(v) if isinstance(v, str) and v else None


def _check_reactions(g: Group, mission: Mission, fault_rows: list[dict[str, Any]], seed: int,
                     formation_end_s: float | None = None) -> None:
    """Record whether each fault's expected reactions followed it in time. `formation_end_s`: when the
    formation flight ended (the `cruise_end` record), after which the swarm's own reactions are not due."""
    for i, f in enumerate(mission.spec.faults):
        rep = fault_rows[i] if i < len(fault_rows) else None
        start_s = None if rep is None else rep.get("start_s")
        for r in expected(f, mission.swarm.link_timeout_s):
            if (r.formation_only and formation_end_s is not None and start_s is not None
                    and float(start_s) + r.limit_s > formation_end_s):
                continue
            key = f"#{i} {r.what}"
            ok = False
            if rep is not None and rep.get("started"):
                ks = set(rep.get("vehicles") or [])
                ok = any(e["kind"] == r.kind and e["message"].startswith(r.prefix) and e["after_s"] <= r.limit_s
                         and (not ks or e["vehicle"] in ks) for e in rep.get("followed", []))
            g.reactions[key].append(ok)
            if not ok:
                g.late_seeds[key].append(seed)
        if rep is not None:
            for k, outcome in (rep.get("outcome") or {}).items():
                g.outcomes[f"{f.kind} v{k} {outcome}"] += 1


def _fault_label(mission: Mission, fault_rows: list[dict[str, Any]], pair: tuple[int, int], t_s: float) -> str:
    best: tuple[float, str] | None = None
    for i, f in enumerate(mission.spec.faults):
        rep = fault_rows[i] if i < len(fault_rows) else {}
        start = rep.get("start_s")
        if start is None or start > t_s:
            continue
        ks = f.vehicles(mission.n_vehicles) if f.kind != "wind_gust" else ()
        label = f"{i} {f.kind} ({', '.join(map(str, ks)) or 'all'})"
        if set(ks) & set(pair):
            return label
        if best is None or start > best[0]:
            best = (start, label)
    return "none" if best is None else f"{best[1]}, the newest before it"


def _read(log_path: str) -> tuple[Any, dict[str, Any], Any, Any]:
    """(log, scores, series, airborne (T, V)) of one run's log, read once."""
    from fieldbci.scoring.trial import score_data, truth_on_master_ticks
    from fieldbci.telemetry import read_log

    data = read_log(log_path)
    scores, series = score_data(data, with_series=True)
    _, _, _, airborne = truth_on_master_ticks(data)
    return data, scores, series, airborne


def _violations(series: Any, airborne: Any, min_sep_m: float) -> list[tuple[tuple[int, int], float, float, float]]:
    """(pair, start t_s, closest m, duration s) of every episode of a pair below min_sep_m."""
    t = series.t_ns / 1e9
    pos = series.pos_ned_m
    n_v = pos.shape[1]
    out = []
    for i in range(n_v):
        for j in range(i + 1, n_v):
            d = np.linalg.norm(pos[:, i] - pos[:, j], axis=1)
            below = (d < min_sep_m) & (airborne[:, i] | airborne[:, j]) & np.isfinite(d)
            if not below.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate([[0], below.astype(np.int8), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                out.append(((i, j), float(t[a]), float(d[a:b].min()), float(t[b - 1] - t[a])))
    return sorted(out, key=lambda x: x[1])


def _run(g: Group, row: dict[str, Any]) -> None:
    g.runs += 1
    seed = int(row["seed"])
    log_path = row.get("log_path") or ""
    if row.get("status") == "failed" or not log_path or not Path(log_path).is_file():
        g.failed_runs.append(f"seed {seed}: {row.get('status')}: {row.get('error') or 'no log'}")
        return
    data, scores, series, airborne = _read(log_path)
    mission: Mission = data.mission
    phases = [m.get("phase") for m in data.topic("/mission").messages]
    if data.closed_cleanly:
        g.logs_complete += 1
    if phases and phases[-1] == "landed":  # the trial's closing record: it ran to its end
        g.flown += 1
    fault_rows: list[dict[str, Any]] = scores.get("faults") or []
    per_vehicle: list[dict[str, Any]] = scores.get("per_vehicle") or []
    ends = [t / 1e9 for t, m in zip(data.topic("/mission").t_ns, data.topic("/mission").messages, strict=True)
            if m.get("phase") == "cruise_end"]
    _check_reactions(g, mission, fault_rows, seed, ends[0] if ends else None)
    hit = {k for f in mission.spec.faults if f.kind != "wind_gust" for k in f.vehicles(mission.n_vehicles)}
    master_hit = 0 in hit
    left = {int(r["vehicle"]) for r in per_vehicle if r.get("failed") and int(r["vehicle"]) > 0}
    # Without its master the formation has no slots to keep: the followers hold, return and
    # land, and only one that left the trial (did not land) counts as lost.
    slot_lost = set() if master_hit else {i + 1 for i in followers_lost_in_flight(series)} - left
    for pair, t_s, closest, dur in _violations(series, airborne, mission.swarm.min_separation_m):
        g.violations.append(Violation(g.mission, seed, pair, round(t_s, 2), round(closest, 2), round(dur, 2),
                                      _fault_label(mission, fault_rows, pair, t_s)))
    lost = left | slot_lost
    g.lost += len(lost)
    for k in sorted(lost):
        why = "left the trial" if k in left else f"slot error > {LOST_ERROR_M:g} m for {LOST_DURATION_S:g} s"
        if k in hit:
            g.expected_lost += 1
        else:
            g.unexpected.append(f"seed {seed}: follower {k} ({why})")


def _plan_cells(out_dir: str | os.PathLike[str]) -> tuple[set[str], int] | None:
    """(cell ids, runs per cell) of the directory's current plan, None without a plan.json: a row
    outside it is a run of a cell since edited out, or beyond the runs it was last run with."""
    p = Path(out_dir) / "plan.json"
    if not p.is_file():
        return None
    raw = json.loads(p.read_text())
    return {c["cell_id"] for c in raw.get("cells", [])}, int(raw.get("runs_per_cell", 0))


def fault_table(out_dir: str | os.PathLike[str]) -> list[Group]:
    """Every (fault kind, mission) group of a campaign directory, in the campaign's order."""
    table = read_results(out_dir)
    if table.num_rows == 0:
        raise FieldbciError(f"{out_dir}: no results yet")
    if "vary.faults" not in table.column_names:
        raise FieldbciError(f"{out_dir}: not a fault campaign (its grid does not vary `faults`)")
    groups: dict[tuple[str, str], Group] = {}
    plan = _plan_cells(out_dir)
    rows = [r for r in table.to_pylist()
            if plan is None or (r["cell_id"] in plan[0] and int(r["run_index"]) < plan[1])]
    rows.sort(key=lambda r: (str(r["mission"]), str(r.get("vary.faults")), int(r["seed"])))
    for row in rows:
        kind, script = _faults_of(row)
        key = (kind, str(row["mission"]))
        g = groups.setdefault(key, Group(kind, str(row["mission"]), script))
        _run(g, row)
    return list(groups.values())


def _mission_name(label: str) -> str:
    return Path(label).stem


def markdown(groups: list[Group]) -> str:
    """The table (one row per fault kind and mission), then every violation and unexpected loss."""
    lines = [
        "| fault | mission | runs | flown | logs complete | followers lost (expected) | unexpected lost | "
        "separation violations | failsafe within limit |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for g in groups:
        react = "; ".join(f"{k} {sum(v)}/{len(v)}" for k, v in g.reactions.items()) or "none due"
        lines.append(f"| {g.kind} | {_mission_name(g.mission)} | {g.runs} | {g.flown} | {g.logs_complete} | "
                     f"{g.lost} ({g.expected_lost}) | {len(g.unexpected)} | {len(g.violations)} | {react} |")
    viol = [v for g in groups for v in g.violations]
    lines += ["", f"Separation violations: {len(viol)}."]
    if viol:
        lines += ["", "| mission | seed | pair | t (s) | closest (m) | for (s) | fault |", "|---|---:|---|---:|---:|---:|---|"]
        lines += [f"| {_mission_name(v.mission)} | {v.seed} | {v.pair[0]}-{v.pair[1]} | {v.t_s:.2f} | {v.closest_m:.2f} | "
                  f"{v.duration_s:.2f} | {v.fault} |" for v in viol]
    unexpected = [(g, u) for g in groups for u in g.unexpected]
    lines += ["", f"Unexpected lost followers: {len(unexpected)}."]
    lines += [f"- {g.kind} on {_mission_name(g.mission)}, {u}" for g, u in unexpected]
    missing = [(g, f) for g in groups for f in g.failed_runs]
    if missing:
        lines += ["", f"Runs without a scored log: {len(missing)}."]
        lines += [f"- {g.kind} on {_mission_name(g.mission)}, {f}" for g, f in missing]
    late = [(g, k, v.count(False)) for g in groups for k, v in g.reactions.items() if not all(v)]
    if late:
        lines += ["", "Reactions missing or late:"]
        lines += [f"- {g.kind} on {_mission_name(g.mission)}: {k}: {n} of {len(g.reactions[k])} runs "
                  f"(seeds {', '.join(map(str, g.late_seeds[k]))})" for g, k, n in late]
    return "\n".join(lines) + "\n"


def as_json(groups: list[Group]) -> list[dict[str, Any]]:
    return [{
        "kind": g.kind, "mission": g.mission, "runs": g.runs, "flown": g.flown, "logs_complete": g.logs_complete,
        "followers_lost": g.lost, "expected_lost": g.expected_lost, "unexpected_lost": g.unexpected,
        "separation_violations": [v.__dict__ for v in g.violations],
        "reactions": {k: {"ok": sum(v), "runs": len(v), "missing_or_late_seeds": g.late_seeds.get(k, [])}
                      for k, v in g.reactions.items()},
        "outcomes": dict(g.outcomes), "runs_without_log": g.failed_runs, "script": json.loads(g.script),
    } for g in groups]
