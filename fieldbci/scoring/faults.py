"""What followed each scripted fault, from the log alone (`score --json`: `faults`).

The trial (headless or SITL) writes a `fault_start` / `fault_end` record per faulted vehicle
("fault I: ..."), the vehicles their failsafes (`vehicle:failsafe`, `vehicle:mode`), the
ground station a follower taken out (`failsafe`, `vehicle_lost`), the fault driver what
became of the vehicle (`touchdown`, `crashed`). `fault_report` lists, per fault, those
records on its vehicles from its start on, and the closest any other vehicle came to a
faulted one while both were in the air. `fault_event_sequence` is the comparable part of the
log: what the headless runner and SITL must agree on for the same script.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.mission.loader import Mission
from fieldbci.telemetry.reader import FlightLogData

NS = 1e9
# The records both sides write for a fault and PX4's / the swarm's reaction to it.
SEQUENCE_KINDS = ("fault_start", "fault_end", "vehicle:failsafe", "failsafe", "vehicle_lost", "touchdown",
                  "crashed", "link_timeout", "link_regained", "leave_formation", "rejoin_formation")
REACTION_KINDS = ("vehicle:failsafe", "vehicle:mode", "failsafe", "vehicle_lost", "touchdown", "crashed", "hold",
                  "link_timeout", "link_regained", "leave_formation", "rejoin_formation")
_INDEX_RE = re.compile(r"^fault (\d+):")


def _events(data: FlightLogData) -> list[tuple[int, int | None, str, str]]:
    ev = data.topic("/events")
    if not len(ev):
        return []
    order = np.argsort(ev.t_ns, kind="stable")
    msgs = ev.messages
    out = []
    for i in order:
        m = msgs[int(i)]
        k = m.get("vehicle")
        out.append((int(ev.t_ns[int(i)]), None if k is None else int(k), str(m.get("kind", "")),
                    str(m.get("message", ""))))
    return out


def fault_event_sequence(data: FlightLogData) -> list[tuple[float, int | None, str]]:
    """(t_s, vehicle, kind) of the fault records and the reactions on faulted vehicles, in time
    order, from the first fault_start on."""
    events = _events(data)
    faulted = {k for _, k, kind, _ in events if kind == "fault_start"}
    t0 = next((t for t, _, kind, _ in events if kind == "fault_start"), None)
    if t0 is None:
        return []
    return [(round(t / NS, 3), k, kind) for t, k, kind, _ in events
            if t >= t0 and kind in SEQUENCE_KINDS and (k in faulted or kind.startswith("fault_"))]


def faulted_vehicles(mission: Mission) -> dict[int, list[int]]:
    """Vehicle -> indices of the faults that hit it (wind: none, it blows on everyone)."""
    out: dict[int, list[int]] = {}
    for i, f in enumerate(mission.spec.faults):
        if f.kind == "wind_gust":
            continue
        for k in f.vehicles(mission.n_vehicles):
            out.setdefault(k, []).append(i)
    return out


def fault_report(data: FlightLogData, mission: Mission, t_ns: NDArray[np.int64], pos_ned_m: NDArray[np.float64],
                 airborne: NDArray[np.bool_], failed: set[int]) -> list[dict[str, Any]]:
    """Per fault of the mission: when, on whom, what followed (see the module docstring)."""
    events = _events(data)
    n_v = mission.n_vehicles
    hit = faulted_vehicles(mission)
    out: list[dict[str, Any]] = []
    for i, f in enumerate(mission.spec.faults):
        ks = list(f.vehicles(n_v))
        mine = [(t, k, kind) for t, k, kind, msg in events if kind.startswith("fault_")
                and (m := _INDEX_RE.match(msg)) is not None and int(m.group(1)) == i]
        start = next((t for t, _, kind in mine if kind == "fault_start"), None)
        end = next((t for t, _, kind in mine if kind == "fault_end"), None)
        row: dict[str, Any] = {"index": i, "kind": f.kind, "vehicles": ks if f.kind != "wind_gust" else [],
                               "started": start is not None, "start_s": None if start is None else round(start / NS, 3),
                               "end_s": None if end is None else round(end / NS, 3), "followed": [],
                               "failsafe_after_s": None, "outcome": {}}
        if start is not None:
            for t, k, kind, msg in events:
                if t < start or kind not in REACTION_KINDS or (f.kind != "wind_gust" and k not in ks):
                    continue
                row["followed"].append({"t_s": round(t / NS, 3), "after_s": round((t - start) / NS, 3),
                                        "vehicle": k, "kind": kind, "message": msg})
                if kind == "vehicle:failsafe" and row["failsafe_after_s"] is None:
                    row["failsafe_after_s"] = round((t - start) / NS, 3)
                if kind in ("touchdown", "crashed") and k is not None:
                    row["outcome"].setdefault(str(k), kind)
            row["closest_m"] = _closest(t_ns, pos_ned_m, airborne, start, ks if f.kind != "wind_gust" else [])
        # Vehicles that left the trial though no fault hit them: what the campaign counts as unexpected.
        row["unexpected_failures"] = sorted(k for k in failed if k not in hit)
        out.append(row)
    return out


def _closest(t_ns: NDArray[np.int64], pos: NDArray[np.float64], airborne: NDArray[np.bool_], start_ns: int,
             ks: list[int]) -> float | None:
    """Closest approach (m) of any other vehicle to a faulted one from the fault on, both airborne
    (for a swarm-wide fault: of any pair)."""
    sel = t_ns >= start_ns
    if not sel.any():
        return None
    p, air = pos[sel], airborne[sel]
    n_v = p.shape[1]
    best = np.inf
    for a in (ks or range(n_v)):
        for b in range(n_v):
            if b == a or (not ks and b < a):
                continue
            both = air[:, a] & air[:, b]
            if both.any():
                d = np.linalg.norm(p[both, a] - p[both, b], axis=1)
                d = d[np.isfinite(d)]
                if d.size:
                    best = min(best, float(d.min()))
    return round(best, 3) if np.isfinite(best) else None
