"""The mission's scripted faults in a SITL trial: when (the schedule), what (vehicles / radio), and
what came of them (/events).

`TrialFaults.tap(log)` wraps the trial's log so the master's /mission `takeoff` and
`hover_start` records anchor the schedule at their exact sim time. `run(fleet)` is a
lockstep participant like the controllers: at each control step, with the world held, it
applies what became due: `radio_blackout` in the trial's radio, every other kind through
the vehicles (`shim.faults`), sent before the grant that lets the world past it, so the
same seed gives the same trial. Each transition is a `fault_start` / `fault_end` record,
and a faulted vehicle's `touchdown` or `crashed` is recorded from ground truth
(`fieldbci.faults.outcome`); PX4's reactions (failsafes, mode changes) come from the
vehicles themselves, the controllers' (a follower taken out) from the fleet.
"""

from __future__ import annotations

from typing import Any

from mavsdk.plugins.telemetry import FlightMode

from fieldbci.controllers.flight import land, return_and_land
from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.faults.outcome import OutcomeWatch
from fieldbci.faults.schedule import FaultSchedule, FaultTransition
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.loader import Mission


class _ScheduleTap:
    """The trial log, with the master's takeoff and hover starts also told to the schedule."""

    def __init__(self, log: Any, schedule: FaultSchedule) -> None:
        self._log = log
        self._schedule = schedule

    def mission(self, t_ns: int, phase: str, *, hover_index: int | None = None, detail: str = "") -> None:
        if phase == "takeoff":
            self._schedule.takeoff(t_ns)
        elif phase == "hover_start" and hover_index is not None:
            self._schedule.hover_started(hover_index, t_ns)
        self._log.mission(t_ns, phase, hover_index=hover_index, detail=detail)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._log, name)


class TrialFaults:
    """Faults of one SITL trial: `vehicles` has `fault(index, start)`, `radio` a `links.blackout`."""

    def __init__(self, mission: Mission, vehicles: Any, radio: Any, truth: Any) -> None:
        self.mission = mission
        self.schedule = FaultSchedule(mission.spec.faults, mission.n_vehicles)
        self.watch = OutcomeWatch(assembly_plan(mission).ground_ned_m[:, 2])
        self.vehicles = vehicles
        self.radio = radio
        self.truth = truth

    def __bool__(self) -> bool:
        return bool(self.schedule)

    def tap(self, log: Any) -> Any:
        return _ScheduleTap(log, self.schedule) if self.schedule else log

    async def run(self, fleet: Any) -> None:
        """Every control step until cancelled (the trial's end); nothing without faults."""
        if not self.schedule:
            return
        ticker = fleet.ticker(CONTROL_DT_NS)
        while True:
            t = await ticker.tick()
            self.poll(fleet, t)

    def poll(self, fleet: Any, t_ns: int) -> None:
        for tr in self.schedule.due(t_ns):
            self._apply(tr)
            for k, kind, message in tr.event_records():
                fleet.log.event(t_ns, k, kind, message, "warning")
        state = self.truth.state
        if state is not None and self.watch.watched:
            for k, kind, message in self.watch.sample(state.pos_ned_m, state.vel_ned_mps, state.rpy_rad,
                                                      state.on_ground):
                if kind == "crashed" and k not in fleet.failures:  # a wreck leaves the formation
                    fleet.fail(k, kind, message)
                else:
                    fleet.log.event(t_ns, k, kind, message, "error" if kind == "crashed" else "info")

    async def bring_down(self, fleet: Any, link: Any, plan: Any) -> bool:
        """The trial's landing of one vehicle: home and land, except a vehicle landing on its own
        failsafe (it lands where it is) and a wreck (nothing to land: it stays, not landed)."""
        if self.watch.outcome.get(link.k) == "crashed":
            fleet.pass_stage("rtl_layer", link.k)
            fleet.pass_stage("rtl_transit", link.k)
            fleet.log.event(fleet.now_ns(), link.k, "warning", "crashed: not landed", "warning")
            return False
        if landing(link):
            fleet.pass_stage("rtl_layer", link.k)
            fleet.pass_stage("rtl_transit", link.k)
            return bool(await land(fleet, link))
        return bool(await return_and_land(fleet, link, plan))

    def _apply(self, tr: FaultTransition) -> None:
        if tr.kind == "radio_blackout":
            for k in tr.vehicles:
                self.radio.links.blackout[k - 1] = tr.start
        else:
            self.vehicles.fault(tr.index, tr.start)
        if tr.start and tr.kind != "wind_gust":
            for k in tr.vehicles:
                self.watch.watch(k)


def start_faults(tg: Any, faults: TrialFaults, fleet: Any, lock: Any) -> Any:
    """The fault driver as a task of `tg`, a lockstep participant when there is a lockstep
    (without faults it ends at once). Cancel it once the swarm has landed."""
    task = tg.create_task(faults.run(fleet))
    if lock is not None:
        lock.join(task)
    return task


def landing(link: Any) -> bool:
    """The vehicle is landing on its own (a PX4 failsafe chose LAND): let it, as PX4 users do,
    rather than command it back into the formation or home on a position it may not have."""
    return bool(link.tel.flight_mode == FlightMode.LAND)
