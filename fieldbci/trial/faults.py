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
from fieldbci.core.units import s_to_ns
from fieldbci.faults.outcome import AIRBORNE_M, OutcomeWatch
from fieldbci.faults.schedule import FaultSchedule, FaultTransition
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.loader import Mission

WAIT_DOWN_S = 120.0  # sim time the trial waits at its end for faulted vehicles coming down on their own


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
        self.ground_down_m = assembly_plan(mission).ground_ned_m[:, 2]
        self.watch = OutcomeWatch(self.ground_down_m)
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
                fleet.down.add(k)  # on the ground: its keep-clear zone ends (faults.keepclear)
                if kind == "crashed" and k not in fleet.failures:  # a wreck leaves the formation
                    fleet.fail(k, kind, message)
                else:
                    fleet.log.event(t_ns, k, kind, message, "error" if kind == "crashed" else "info")

    def wrecked(self, fleet: Any, flight_log: Any | None, k: int, message: str) -> None:
        """The world wrecked vehicle k (the shim's `crashed` event, from the vehicles' thread). A
        faulted vehicle's crash is judged from truth (`poll`), as the headless runner judges it.
        Any other was flown into the ground (its policy, a lost link): the world's record, and
        its controller fails it at its next step (`check_link`), as the headless runner takes a
        wreck out of the formation."""
        if k in self.watch.watched:
            return
        if flight_log is not None:
            flight_log.event(self.truth.now_ns(), k, "vehicle:crashed", message, "info")
        fleet.wrecks.setdefault(k, message)
        fleet.down.add(k)  # on the ground: no keep-clear zone for the others (faults.keepclear)

    async def bring_down(self, fleet: Any, link: Any, plan: Any) -> bool:
        """The trial's landing of one vehicle: home and land, except a vehicle landing on its own
        failsafe (it lands where it is) and a wreck (nothing to land: it stays, not landed)."""
        if self.watch.outcome.get(link.k) == "crashed" or link.k in fleet.wrecks:
            fleet.pass_stage("rtl_layer", link.k)
            fleet.pass_stage("rtl_transit", link.k)
            fleet.log.event(fleet.now_ns(), link.k, "warning", "crashed: not landed", "warning")
            return False
        if landing(link):
            fleet.pass_stage("rtl_layer", link.k)
            fleet.pass_stage("rtl_transit", link.k)
            return bool(await land(fleet, link))
        return bool(await return_and_land(fleet, link, plan))

    async def after_landing(self, fleet: Any, landed: dict[int, bool]) -> dict[int, bool]:
        """The trial could not land some faulted vehicles (their link is cut), but their autopilots
        fly on (NAV_DLL_ACT: RTL by default): wait up to WAIT_DOWN_S of sim time for them to come
        down, as a field crew would, rather than end the trial with them in the air. Returns
        `landed` with those now on the ground (and writes a new closing `landed` record)."""
        def aloft() -> list[int]:
            st = self.truth.state
            if st is None:
                return []
            return [k for k, ok in landed.items() if not ok and k in self.watch.watched
                    and k not in self.watch.outcome and self.ground_down_m[k] - st.pos_ned_m[k][2] > AIRBORNE_M]

        waiting = aloft()
        if not waiting:
            return landed
        fleet.log.event(fleet.now_ns(), None, "waiting", f"faulted vehicles {waiting} still in the air on their "
                        f"own failsafe: waiting up to {WAIT_DOWN_S:g} s for them", "warning")
        ticker = fleet.ticker(CONTROL_DT_NS)
        deadline = fleet.now_ns() + s_to_ns(WAIT_DOWN_S)
        t = fleet.now_ns()
        while t < deadline and any(k not in self.watch.outcome for k in waiting):
            t = await ticker.tick()
        out = dict(landed)
        for k in waiting:
            out[k] = self.watch.outcome.get(k) == "touchdown"
        fleet.log.mission(fleet.now_ns(), "landed", detail=f"landed: {sorted(k for k, v in out.items() if v)}")
        return out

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
