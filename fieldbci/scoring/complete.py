"""Was a flight log a whole run? A log that ends early is never scored as a good one.

A run is complete when the file was closed (not truncated), the mission reached its end
(last hover point or cruise_end), nothing aborted it, no vehicle failed (the ground
station's error records on /events: lost, failsafe, controller or landing failure; a dead
vehicle process) and every vehicle that took off is on the ground at the end (where the
log says so). Each reason found is kept, in the order it happened, so `score` can say why.

The flown part of the mission ends at the mission's end, or earlier at the first of: an
abort, the vehicles' process dying, the ground station calling `land`, the last truth
sample. SIGINT (abort, then landing flown and logged) and SIGKILL (log stops) of the same
trial then give the same window, not one that includes the flight home.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from fieldbci.scoring.metrics import NS, MissionTimes
from fieldbci.telemetry.reader import FlightLogData, TopicData

# /events kinds that end the mission for everyone.
ENDING_KINDS = ("abort", "vehicle_process_died")
# /events kinds the ground station writes when a vehicle leaves the trial (`Fleet.fail`,
# landing); at severity "error" each makes the run incomplete.
FAILURE_SEVERITIES = ("error", "critical")
NOT_FAILURES = ("trial_end",)  # a summary record: its causes have their own records
_LANDED_RE = re.compile(r"landed:\s*\[([0-9,\s]*)\]")


@dataclass
class Completeness:
    complete: bool
    reasons: list[dict[str, object]] = field(default_factory=list)  # kind, message, t_s (None: no time)
    cutoff_ns: int | None = None  # where the flown part of the mission ends (None: at the log's end)
    whole_window: bool = False  # the mission's window exists from cruise_start to its end
    failed: set[int] = field(default_factory=set)  # vehicles that left the trial (error records)

    def texts(self) -> list[str]:
        return [str(r["message"]) for r in self.reasons]


def completeness(data: FlightLogData, times: MissionTimes, t_last_ns: int) -> Completeness:
    """The reasons `data` is not a whole run (none: complete) and where its flown part ends."""
    reasons: list[tuple[int, dict[str, object]]] = []
    ending: list[int] = []
    ev = data.topic("/events")
    failed: set[int] = set()
    order = np.argsort(ev.t_ns, kind="stable") if len(ev) else np.zeros(0, dtype=np.int64)
    messages = ev.messages if len(ev) else []
    for i in order:
        t = int(ev.t_ns[i])
        m = messages[i]
        kind, text, k = str(m.get("kind", "")), str(m.get("message", "")), m.get("vehicle")
        if kind in ENDING_KINDS:
            ending.append(t)
            what = "aborted" if kind == "abort" else "vehicle process died"
            label = text if text.startswith(what) else f"{what}: {text}"
            if any(str(r["message"]) in label for _, r in reasons):
                continue  # the trial aborting because of a reason already listed
            reasons.append((t, {"kind": kind, "message": label, "t_s": round(t / NS, 3)}))
        elif str(m.get("severity", "")) in FAILURE_SEVERITIES and kind not in NOT_FAILURES:
            if k is not None and int(k) in failed:
                continue  # one reason per vehicle: its first failure
            if k is not None:
                failed.add(int(k))
            if any(r["kind"] == "vehicle_process_died" for _, r in reasons) and kind == "vehicle_lost":
                continue  # every vehicle lost with the process: said once already
            who = f"vehicle {k}" if k is not None else "trial"
            reasons.append((t, {"kind": "vehicle_failed" if k is not None else kind,
                                "message": f"{who} {kind}: {text}", "t_s": round(t / NS, 3)}))
    mission = data.topic("/mission")
    land_t = [int(t) for t, ph in zip(mission.t_ns, mission.column("phase"), strict=True)
              if str(ph) == "land"] if len(mission) else []
    not_landed = _not_landed(data, mission)
    if not_landed:
        reasons.append((land_t[0] if land_t else t_last_ns,
                        {"kind": "not_landed", "message": f"vehicles {not_landed} not landed at the end",
                         "t_s": None}))
    cut = [t for t in (*ending, *land_t[:1], t_last_ns) if times.cruise_start_ns is None or t >= times.cruise_start_ns]
    cutoff = times.end_ns if times.end_ns is not None else (min(cut) if cut else None)
    if times.end_ns is not None and ending and min(ending) < times.end_ns:
        cutoff = min(ending)  # aborted inside the mission's window: what followed was not flown as planned
    if times.end_ns is None:
        at = cutoff if cutoff is not None else t_last_ns
        reasons.append((t_last_ns, {
            "kind": "mission_not_finished",
            "message": ("mission not finished: no cruise_start on /mission" if times.cruise_start_ns is None
                        else f"mission not finished: flown until {at / NS:.1f} s sim, "
                             "before the end of the last hover point"),
            "t_s": None}))
    if data.truncated:
        reasons.append((t_last_ns + 1, {"kind": "truncated",
                                        "message": f"log file truncated ({data.truncation_reason})",
                                        "t_s": None}))
    reasons.sort(key=lambda x: x[0])
    whole = times.cruise_start_ns is not None and times.end_ns is not None and cutoff == times.end_ns
    if any(r["kind"] == "vehicle_process_died" for _, r in reasons):
        failed = set(range(data.n_vehicles))
    return Completeness(complete=not reasons, reasons=[r for _, r in reasons], cutoff_ns=cutoff,
                        whole_window=whole, failed=failed)


def _not_landed(data: FlightLogData, mission: TopicData) -> list[int]:
    """Vehicles the ground station's closing `landed` record leaves out ([] without one)."""
    if not len(mission):
        return []
    last = [m for m in mission.messages if m.get("phase") == "landed"]
    if not last:
        return []
    found = _LANDED_RE.search(str(last[-1].get("detail", "")))
    if found is None:
        return []
    down = {int(x) for x in found.group(1).replace(",", " ").split()}
    return [k for k in range(data.n_vehicles) if k not in down]
