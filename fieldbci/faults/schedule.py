"""When each scripted fault starts and ends: one schedule for the headless runner and SITL.

The schedule is pure bookkeeping on sim time. Its owner tells it the two anchors a fault can
start from, the master's takeoff command (`takeoff`, the /mission `takeoff` record: `at_s`
counts from there) and the master's start of hover point N (`hover_started`, its
`hover_start` record: `at_hover: N`), and asks at each control step what became due
(`due(t_ns)`): the starts and ends, in time order (ties: a fault's end before a later start,
then the script's order). Applying a transition is the owner's job (the headless world or
the SITL vehicles), and so is the /events record; `event_record` gives its text, the same
on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

from fieldbci.core.units import s_to_ns
from fieldbci.mission.faults import Fault


@dataclass(frozen=True)
class FaultTransition:
    """Fault `index` (its place in `faults:`) starts (`start`) or ends, on `vehicles`."""

    index: int
    fault: Fault
    start: bool
    vehicles: tuple[int, ...]
    t_ns: int  # when the schedule meant it to happen (the owner applies it at its next step)

    @property
    def kind(self) -> str:
        return str(self.fault.kind)

    @property
    def event_kind(self) -> str:
        return "fault_start" if self.start else "fault_end"

    def event_records(self) -> list[tuple[int | None, str, str]]:
        """(vehicle, kind, message) of each /events record: one per vehicle hit, or one for
        the whole swarm (wind)."""
        what = f"fault {self.index}: {self.fault.describe()}" if self.start else f"fault {self.index}: {self.kind} ended"
        if self.kind == "wind_gust":
            return [(None, self.event_kind, what)]
        return [(k, self.event_kind, what) for k in self.vehicles]


class FaultSchedule:
    """The faults of one trial of a mission with `n_vehicles` vehicles."""

    def __init__(self, faults: tuple[Fault, ...], n_vehicles: int) -> None:
        self.faults = faults
        self.n_vehicles = n_vehicles
        self._start_ns: list[int | None] = [None] * len(faults)
        self._started = [False] * len(faults)
        self._ended = [False] * len(faults)
        self.takeoff_ns: int | None = None

    def __bool__(self) -> bool:
        return bool(self.faults)

    def takeoff(self, t_ns: int) -> None:
        """The master's takeoff command: `at_s` faults are timed from here (first call counts)."""
        if self.takeoff_ns is not None:
            return
        self.takeoff_ns = int(t_ns)
        for i, f in enumerate(self.faults):
            if f.at_s is not None:
                self._start_ns[i] = self.takeoff_ns + s_to_ns(f.at_s)

    def hover_started(self, hover_index: int, t_ns: int) -> None:
        """The master started hover point `hover_index`: `at_hover` faults on it start now."""
        for i, f in enumerate(self.faults):
            if f.at_hover == hover_index and self._start_ns[i] is None:
                self._start_ns[i] = int(t_ns)

    def end_ns(self, i: int) -> int | None:
        start, dur = self._start_ns[i], self.faults[i].duration_s
        return None if start is None or dur is None else start + s_to_ns(dur)

    def due(self, t_ns: int) -> list[FaultTransition]:
        """Every start and end at or before `t_ns` not yet handed out, in time order."""
        out: list[tuple[int, int, int, FaultTransition]] = []
        for i, f in enumerate(self.faults):
            start = self._start_ns[i]
            if start is None:
                continue
            vehicles = f.vehicles(self.n_vehicles)
            if not self._started[i] and start <= t_ns:
                self._started[i] = True
                out.append((start, 1, i, FaultTransition(i, f, True, vehicles, start)))
            end = self.end_ns(i)
            if self._started[i] and not self._ended[i] and end is not None and end <= t_ns:
                self._ended[i] = True
                out.append((end, 0, i, FaultTransition(i, f, False, vehicles, end)))
        out.sort(key=lambda x: (x[0], x[1], x[2]))
        return [x[3] for x in out]

    def active(self, i: int) -> bool:
        return self._started[i] and not self._ended[i]

    def pending(self) -> list[int]:
        """Faults that never started (their anchor never came: a hover the trial never reached)."""
        return [i for i in range(len(self.faults)) if not self._started[i]]
