"""`Trial`: one field trial of a mission through the full SITL stack, as an async context.

    async with Trial(mission, policy="expert", speed=5.0, log_path="flightlogs/t.mcap") as trial:
        result = await trial.run()

Entering starts the shim vehicles (in-process, on their own thread, with the trial's truth
recorder as their per-step hook), opens the MCAP log and connects one MAVSDK link per
vehicle. `run()` flies every controller in one `asyncio.TaskGroup`, lands whoever is still
flying (also after `abort()`, e.g. on Ctrl-C), closes the log and scores it. Leaving stops
the links and the vehicles whatever happened.

With `lockstep=True` (the default) the world runs only as far as the controllers have kept
up (`fieldbci.controllers.lockstep`): `speed` is then an upper bound (`math.inf`: as fast as
the machine allows), and the same seed flies the same trial on an idle or a busy machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fieldbci.controllers.clock import wall_s
from fieldbci.controllers.fleet import ControllerTimeouts, Fleet, NullLog, TrialLog
from fieldbci.controllers.flight import link_lost
from fieldbci.controllers.follower import FollowerController
from fieldbci.controllers.lockstep import Lockstep
from fieldbci.controllers.master import MasterController
from fieldbci.controllers.policies import (
    ExpertPolicy,
    copy_for_follower,
    policy_algo,
    policy_sha256,
)
from fieldbci.controllers.vehicle import PortTakenError, VehicleLink
from fieldbci.core.rates import MAX_SPEED, MIN_SPEED
from fieldbci.core.units import ns_to_s
from fieldbci.errors import FieldbciError
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.loader import Mission, load_mission
from fieldbci.shim.transport import free_udp_ports
from fieldbci.telemetry.live import live_stream
from fieldbci.trial.failures import describe_exception, vehicle_failure_in
from fieldbci.trial.faults import TrialFaults, landing, start_faults
from fieldbci.trial.policy_resolve import PolicyLike, check_policy_fits, resolve_policy
from fieldbci.trial.result import TrialProgress, TrialResult
from fieldbci.trial.vehicles import SitlVehicles, SitlVehiclesProcess, Vehicles, describe_exit
from fieldbci.trial.world import RadioWorld, TruthRecorder

log = logging.getLogger(__name__)

__all__ = ["PolicyLike", "Trial", "default_log_path", "resolve_policy"]

LOCKSTEP_WARMUP_NS = 1_000_000_000  # sim time the world runs in lockstep before the controllers start
PORT_TRIES = 5  # listening ports tried per vehicle when base port 0 finds one taken


def default_log_path(mission: Mission, directory: str | os.PathLike[str] = "flightlogs") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(directory) / f"fly-{mission.name}-{stamp}.mcap"


class Trial:
    """A field trial of `mission` flown by `policy` followers at `speed` x real time."""

    def __init__(
        self,
        mission: Mission | str | os.PathLike[str],
        *,
        policy: PolicyLike = "expert",
        speed: float = 5.0,
        seed: int = 0,
        log_path: str | os.PathLike[str] | None = None,
        base_port: int = 14540,
        bind: str = "127.0.0.1",
        timeouts: ControllerTimeouts | None = None,
        progress: Callable[[TrialProgress], None] | None = None,
        progress_period_s: float = 0.5,
        score: bool = True,
        allow_other_mission: bool = False,
        vehicles: str = "process",
        notify: Callable[[str], None] | None = None,
        lockstep: bool = True,
        live: str | tuple[str, int] | None = None,
    ) -> None:
        self.mission = mission if isinstance(mission, Mission) else load_mission(Path(mission))
        if speed == math.inf and not lockstep:
            raise FieldbciError("speed: 'max' needs lockstep (without it the world would outrun its controllers)")
        if not (MIN_SPEED <= speed <= MAX_SPEED or speed == math.inf):
            raise FieldbciError(f"speed: must be within {MIN_SPEED:g}..{MAX_SPEED:g} x real time or max, got {speed:g}")
        if base_port != 0 and base_port < 1024:
            raise FieldbciError(f"base port: {base_port} is below 1024 (ports below 1024 need root); "
                                "use 1024..65535 or 0 for free ports chosen at start")
        if base_port > 65535 - self.mission.n_vehicles:
            raise FieldbciError(f"base port: {base_port} leaves no room for {self.mission.n_vehicles} UDP ports")
        if vehicles not in ("process", "thread"):
            raise FieldbciError(f"vehicles: 'process' or 'thread', got {vehicles!r}")
        self.vehicles_mode = vehicles
        self.policy = resolve_policy(policy)
        check_policy_fits(self.policy, self.mission, allow_other_mission)
        if not isinstance(self.policy, ExpertPolicy):  # a policy object of the API's user too
            from fieldbci.learning.policy import single_thread_inference

            single_thread_inference()  # one thread per policy step: the cores are for the physics
        self.speed = float(speed)
        self.seed = int(seed)
        self.log_path = None if log_path is None else Path(log_path)
        self.live = live_stream(live, self.log_path)  # "HOST:PORT": the log's topics to Foxglove (`live.url`)
        self.base_port = base_port
        self.bind = bind
        self.timeouts = timeouts or ControllerTimeouts()
        self._progress_cb = progress
        self._progress_period_s = progress_period_s
        self._score = score
        self._flight_log: Any | None = None
        self._vehicles: Vehicles | None = None
        self._links: list[VehicleLink] = []
        self.truth = TruthRecorder(self.mission.n_vehicles, None, self.speed)
        self.lockstep: Lockstep | None = None
        if lockstep:
            self.lockstep = Lockstep(self.mission.n_vehicles, self.speed, self._grant,
                                     lambda: [link.setpoint_changes for link in self._links])
        self.fleet: Fleet | None = None
        self._abort_reason = ""
        self._abort: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._followers: list[FollowerController] = []
        self._t_wall0 = 0.0
        self._cpu0 = 0.0
        self._closed = False
        # Where the trial tells its operator what went wrong as it happens (the CLI prints).
        self._notify = notify or (lambda message: log.warning("%s", message))
        self._vehicles_dead = ""  # why the vehicles' process is gone, once it is

    # ---- lifecycle ---------------------------------------------------------------------
    async def __aenter__(self) -> Trial:
        self._loop = asyncio.get_running_loop()
        self._abort = asyncio.Event()
        try:
            await self._open()
        except BaseException:
            await self._close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._close()

    async def _open(self) -> None:
        m = self.mission
        if self.live is not None:  # bound first: a taken port leaves no log file behind
            self.live.start()
        if self.log_path is not None:
            from fieldbci.telemetry import FlightLog

            self._flight_log = FlightLog.create(
                self.log_path, mission=m, seed=self.seed, speed=self.speed, source="fly",
                policy_algo=policy_algo(self.policy), policy_sha256=policy_sha256(self.policy),
                metadata={"base_port": str(self.base_port), "lockstep": str(self.lockstep is not None).lower()},
            )
            if self.live is not None:
                self._flight_log.tee(self.live)
        self.truth.log = self._flight_log
        if self.vehicles_mode == "process":
            self._vehicles = SitlVehiclesProcess(
                m, speed=self.speed, base_port=self.base_port, bind=self.bind, seed=self.seed,
                on_step=self._on_step, on_event=self._on_shim_event, on_exit=self._on_vehicles_exit,
                lockstep=self.lockstep is not None)
        else:
            self._vehicles = SitlVehicles(m, speed=self.speed, base_port=self.base_port, bind=self.bind,
                                          seed=self.seed, on_step=self._on_step, on_event=self._on_shim_event,
                                          lockstep=self.lockstep is not None)
        await asyncio.to_thread(self._vehicles.start)
        self._links = [VehicleLink(k, url, m.home) for k, url in enumerate(self._vehicles.urls())]
        if self.lockstep is not None:
            for link in self._links:
                link.on_marker = self.lockstep.on_marker
        try:
            async with asyncio.TaskGroup() as tg:
                for link in self._links:
                    tg.create_task(self._connect(link))
        except* (ConnectionError, TimeoutError) as group:
            raise FieldbciError("cannot connect to the vehicles",
                                details=[str(e) for e in group.exceptions]) from None
        radio = RadioWorld(m, self.truth, self._flight_log, self.seed)
        self.faults = TrialFaults(m, self._vehicles, radio, self.truth)  # the mission's `faults:`
        flight_log: TrialLog = self.faults.tap(self._flight_log if self._flight_log is not None else NullLog())
        clock = self.lockstep if self.lockstep is not None else self.truth
        self.fleet = Fleet(m, self._links, clock, flight_log, radio, self.timeouts, truth=self.truth)
        for link in self._links:
            link.on_mode_change(self._on_mode_change)

    async def _connect(self, link: VehicleLink) -> None:
        """Connect, then ask for the controllers' telemetry set (before the lockstep world
        starts: every run streams on the same grid of sim time).

        With base port 0 the listening ports were free when the vehicles started, but a port
        is free only until someone binds it: another trial beside this one may have taken it
        meanwhile. Then the link listens on a fresh free port and vehicle k is told to send there."""
        for attempt in range(1, PORT_TRIES + 1):
            try:
                await link.connect(self.timeouts.connect_s)
                break
            except PortTakenError:
                if self.base_port != 0 or attempt == PORT_TRIES or self._vehicles is None:
                    raise
                host = link.url.removeprefix("udpin://").rpartition(":")[0]
                port = free_udp_ports(host, 1)[0]
                log.info("vehicle %d: %s was taken; listening on port %d instead", link.k, link.url, port)
                self._vehicles.set_gcs_port(link.k, port)
                link.url = f"udpin://{host}:{port}"
        await link.request_telemetry_rates(self.timeouts.command_s)

    async def _close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._close_links()
        if self._vehicles is not None:
            await asyncio.to_thread(self._vehicles.stop)
        if self._flight_log is not None:
            self._flight_log.close()
        if self.live is not None:
            self.live.stop()

    def _close_links(self) -> None:
        for link in self._links:
            with contextlib.suppress(Exception):
                link.close()

    # ---- hooks -------------------------------------------------------------------------
    def _on_step(self, state: Any) -> None:
        """The world's tick (its thread, or the vehicles' reader thread): truth, then the clock."""
        self.truth.on_step(state)
        if self.lockstep is not None:
            self.lockstep.on_world(int(state.t_ns))

    def _grant(self, t_ns: int, setpoints: list[int]) -> None:
        if self._vehicles is not None:
            self._vehicles.grant(t_ns, setpoints)

    def _on_shim_event(self, k: int, kind: str, message: str) -> None:
        if kind == "crashed" and self.fleet is not None:  # the world wrecked it (`TrialFaults.wrecked`)
            return self.faults.wrecked(self.fleet, self._flight_log, k, message)
        if self._flight_log is not None:
            self._flight_log.event(self.truth.now_ns(), k, f"vehicle:{kind}", message,
                                   "warning" if "failsafe" in kind else "info")

    def _on_vehicles_exit(self, returncode: int) -> None:
        """The vehicles' process ended on its own (reader thread): hand over to the loop."""
        if self._loop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed in between
                self._loop.call_soon_threadsafe(self._vehicles_died, returncode)

    def _vehicles_died(self, returncode: int) -> None:
        """Every vehicle is gone with its process: none can land, none answers any more.
        Say so now, record it, and end the trial instead of waiting out each timeout."""
        if self._vehicles_dead or self._closed:
            return
        self._vehicles_dead = f"vehicle process died: {describe_exit(returncode)}"
        self._notify(self._vehicles_dead)
        if self.fleet is not None:
            self.fleet.log.event(self.fleet.now_ns(), None, "vehicle_process_died", self._vehicles_dead, "error")
            for k in range(self.mission.n_vehicles):
                self.fleet.fail(k, "vehicle_lost", self._vehicles_dead)
        self.abort(self._vehicles_dead)

    def _on_mode_change(self, k: int, mode: int) -> None:
        if self.fleet is not None:
            self.fleet.log.event(self.fleet.now_ns(), k, "mode_change", f"flight mode {mode}")

    def abort(self, reason: str = "aborted by the operator") -> None:
        """Land everyone and end the trial (safe to call from a signal handler or another thread)."""
        if self._loop is None or self._abort is None:
            return
        self._abort_reason = self._abort_reason or reason
        try:
            on_loop = asyncio.get_running_loop() is self._loop
        except RuntimeError:
            on_loop = False
        if on_loop:
            self._stop_flight()
        else:
            self._loop.call_soon_threadsafe(self._stop_flight)

    def _stop_flight(self) -> None:
        """On the loop: wake `run()` to stop the controllers. In lockstep it is made busy first,
        so the world stays where the abort came (a controller that failed is busy when it
        calls this): every run of a seed then lands from the same sim time."""
        assert self._abort is not None
        if self.lockstep is not None:
            self.lockstep.hold_event_waiters()
        self._abort.set()

    def silence(self, k: int) -> None:
        """Make vehicle k stop answering MAVLink (fault injection for tests)."""
        assert self._vehicles is not None
        self._vehicles.silence(k)

    # ---- the flight --------------------------------------------------------------------
    async def run(self) -> TrialResult:
        fleet = self.fleet
        assert fleet is not None and self._abort is not None, "use `async with Trial(...) as trial`"
        self._t_wall0, self._cpu0 = wall_s(), time.process_time()
        loop_cpu0 = time.thread_time()
        t_sim0 = self.truth.now_ns()
        aborted = False
        lock = self.lockstep
        async with asyncio.TaskGroup() as tg:
            for link in self._links:
                link.start_streams()
            if lock is not None:
                lock.start()
                lock.join()
                # Every stream has sent once (the first tick sends all): the vehicles look the
                # same to MAVSDK in every run before any controller acts.
                try:
                    async with asyncio.timeout(self.timeouts.connect_s + self.timeouts.health_s):
                        await lock.wait_until(self.truth.now_ns() + LOCKSTEP_WARMUP_NS)
                except TimeoutError:
                    raise FieldbciError("lockstep: the vehicles' clock did not start (no telemetry of their "
                                        f"first {ns_to_s(LOCKSTEP_WARMUP_NS):g} s)") from None
            progress = tg.create_task(self._progress_loop())
            flight = tg.create_task(self._fly(fleet))
            faults = start_faults(tg, self.faults, fleet, lock)
            # The flight's end wakes this task as an abort does (the flag `flight.done()` tells them apart).
            flight.add_done_callback(lambda _task: self._stop_flight())
            while not self._abort.is_set():
                if lock is None:
                    await self._abort.wait()
                else:  # not bounding the world; woken (busy) by whoever sets the event
                    await lock.wait_event(self._abort, None)
            if not flight.done():
                aborted = True
                fleet.log.event(fleet.now_ns(), None, "abort", self._abort_reason or "aborted", "warning")
                flight.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await flight
            fleet.progress.stage = "land"
            landed = await self.faults.after_landing(fleet, await self._land_all(fleet))
            fleet.progress.stage = "done"
            for task in (progress, faults):
                task.cancel()
        if lock is not None:
            await lock.stop()
        fleet.log.event(fleet.now_ns(), None, "trial_end", self._end_reason(fleet, landed),
                        "info" if fleet.cruise_done.is_set() and not self._abort_reason else "error")
        for link in self._links:
            link.stop_streams()
        sim_s = ns_to_s(self.truth.now_ns() - t_sim0)
        wall = wall_s() - self._t_wall0
        cpu = time.process_time() - self._cpu0
        loop_cpu = time.thread_time() - loop_cpu0
        # Links first: MAVSDK keeps sending heartbeats and would log every refused datagram.
        self._close_links()
        if self._vehicles is not None:
            await asyncio.to_thread(self._vehicles.stop)
        score = None
        if self._flight_log is not None and self.log_path is not None:
            self._flight_log.close()
            if self._score:
                from fieldbci.scoring import score_log

                score = await asyncio.to_thread(score_log, self.log_path)
        latency = [x for f in self._followers for x in f.latency_s]
        return TrialResult(
            completed=fleet.cruise_done.is_set(), aborted=aborted or bool(self._abort_reason),
            abort_reason=self._abort_reason, failures=sorted(fleet.failures.values(), key=lambda f: f.k),
            landed=landed, sim_s=sim_s, wall_s=wall, cpu_s=cpu, log_path=self.log_path, score=score,
            policy_latency_s=latency, radio_delivery_ratio=getattr(fleet.radio, "delivery_ratio", float("nan")),
            vehicles_cpu_s=self._vehicles.cpu_s if self._vehicles is not None else 0.0,
            clock_slips=self._vehicles.clock_slips if self._vehicles is not None else 0,
            missed_ticks=fleet.missed_ticks, vehicles_died=self._vehicles_dead,
            late_setpoints=self._vehicles.late_setpoints if self._vehicles is not None else 0,
            cpu_parts_s={
                "event_loop": loop_cpu,
                "flight_log_writer": self._flight_log.writer_cpu_s if self._flight_log is not None else 0.0,
                "vehicles_physics": self._vehicles.physics_cpu_s if self._vehicles is not None else 0.0,
            },
        )

    def _end_reason(self, fleet: Fleet, landed: dict[int, bool]) -> str:
        """Why the trial ended, as the last /events record says it (read by `score`)."""
        if self._vehicles_dead:
            head = self._vehicles_dead
        elif self._abort_reason:
            head = f"aborted: {self._abort_reason}"
        elif fleet.cruise_done.is_set():
            head = "mission completed"
        else:
            head = "mission not completed"
        down = sorted(k for k, ok in landed.items() if not ok)
        return head + (f"; not landed: {down}" if down else "")

    async def _fly(self, fleet: Fleet) -> None:
        plan = assembly_plan(self.mission)
        master = MasterController(fleet, plan)
        self._followers = []
        for k in range(1, self.mission.n_vehicles):
            pol = self.policy if isinstance(self.policy, ExpertPolicy) else copy_for_follower(self.policy)
            self._followers.append(FollowerController(fleet, plan, k, pol))
        lock = self.lockstep
        async with _released(lock), asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(self._guard(fleet, 0, master.run()))]
            for f in self._followers:
                tasks.append(tg.create_task(self._guard(fleet, f.k, f.run())))
            if lock is not None:  # in the order of the vehicles: the master acts first at each time
                for task in tasks:
                    lock.join(task)

    async def _guard(self, fleet: Fleet, k: int, flight: Any) -> None:
        """Run one vehicle's controller; a failure takes that vehicle out, never the trial
        (except the master's: without it there is no mission, so everyone lands)."""
        try:
            await flight
            return
        except Exception as exc:  # MAVSDK errors, timeouts, bugs: report, keep the others flying
            vf = vehicle_failure_in(exc)
            if vf is not None:
                fleet.fail(k, vf.kind, vf.message)
            else:
                fleet.fail(k, "controller_failed", describe_exception(exc))
        if k == 0:
            self.abort(f"master failed: {fleet.failures[0].message}")
            return
        link = self._links[k]
        if not link_lost(fleet, link) and link.action is not None and not landing(link):
            # Hold where it is (PX4 HOLD) until the trial lands everyone; a vehicle landing on its own failsafe lands.
            with contextlib.suppress(Exception):
                await link.call("hold", link.action.hold(), self.timeouts.command_s)
                fleet.log.event(fleet.now_ns(), k, "hold", "holding position after failure", "warning")

    async def _land_all(self, fleet: Fleet) -> dict[int, bool]:
        fleet.log.mission(fleet.now_ns(), "land")
        results: dict[int, bool] = {}
        plan = assembly_plan(self.mission)

        async def one(link: VehicleLink) -> None:
            if self._vehicles_dead:  # nothing left to command: its autopilot died with the process
                fleet.fail(link.k, "vehicle_lost", self._vehicles_dead)
                results[link.k] = False
                return
            lost = link_lost(fleet, link)
            if lost:
                fleet.fail(link.k, "vehicle_lost", "no telemetry at landing time")
                results[link.k] = False
                return
            try:
                results[link.k] = await self.faults.bring_down(fleet, link, plan)
            except Exception as exc:
                fleet.log.event(fleet.now_ns(), link.k, "land_failed", describe_exception(exc), "error")
                results[link.k] = False

        lock = self.lockstep
        async with _released(lock), asyncio.TaskGroup() as tg:
            for link in self._links:
                task = tg.create_task(one(link))
                if lock is not None:
                    lock.join(task)
        fleet.log.mission(fleet.now_ns(), "landed", detail=f"landed: {sorted(k for k, v in results.items() if v)}")
        return dict(sorted(results.items()))

    async def _progress_loop(self) -> None:
        if self._progress_cb is None:
            return
        fleet = self.fleet
        assert fleet is not None
        t0 = self.truth.now_ns()
        while True:
            await asyncio.sleep(self._progress_period_s)
            self._progress_cb(self.progress_sample(t0))

    def progress_sample(self, t0_ns: int = 0) -> TrialProgress:
        fleet = self.fleet
        assert fleet is not None
        p = fleet.progress
        sim_s = ns_to_s(self.truth.now_ns() - t0_ns)
        wall = wall_s() - self._t_wall0
        return TrialProgress(
            stage=p.stage, phase=p.phase, hover_index=p.hover_index,
            n_hover=len(self.mission.path.hover_points), sim_s=sim_s, wall_s=wall, speed_asked=self.speed,
            speed_actual=sim_s / wall if wall > 0 else 0.0, failed=tuple(sorted(fleet.failures)),
        )


@contextlib.asynccontextmanager
async def _released(lock: Lockstep | None) -> AsyncIterator[None]:
    """The current task does not bound the world while it awaits the tasks it started."""
    if lock is None:
        yield
        return
    async with lock.released():
        yield
