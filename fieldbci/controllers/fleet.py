"""What the ground station knows and shares between the vehicles' controllers.

All controllers run in one event loop (one ground station). They share: each vehicle's
telemetry (through its `VehicleLink`), which vehicles have failed, the master's latest
command, the stage barriers of takeoff and assembly, and the trial's log. Nothing here is
ground truth: the master judges the formation from the followers' telemetry, as a GCS would.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from mavsdk.plugins.telemetry import FlightMode
from numpy.typing import NDArray

from fieldbci.controllers.clock import SimClock, Ticker
from fieldbci.controllers.lockstep import Lockstep
from fieldbci.controllers.vehicle import VehicleLink
from fieldbci.core.records import MasterBroadcast
from fieldbci.core.units import s_to_ns
from fieldbci.faults.keepclear import (
    Zone,
    keep_clear_position,
    keep_clear_velocity,
    make_zone,
    neighbour_clear_m,
    neighbour_limit,
    zone_radius_m,
)
from fieldbci.mission.formation import slot_errors_m
from fieldbci.mission.guard import guard_for_mission
from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)


class TrialLog(Protocol):
    """The part of `fieldbci.telemetry.FlightLog` the controllers write."""

    def telemetry(self, t_ns: int, k: int, fields: dict[str, Any]) -> None: ...
    def setpoint(self, t_ns: int, k: int, vel_ned_mps: Any, yaw_rad: float | None = None,
                 pos_ned_m: Any = None, mode: str = "velocity", yaw_rate_radps: float | None = None) -> None: ...
    def policy(self, t_ns: int, k: int, action_ned_mps: Any, *, obs_age_s: float | None,
               belief_norm: float, compute_cycles: float) -> None: ...
    def mission(self, t_ns: int, phase: str, *, hover_index: int | None = None, detail: str = "") -> None: ...
    def event(self, t_ns: int, k: int | None, kind: str, message: str, severity: str = "info") -> None: ...


class NullLog:
    """A TrialLog that keeps nothing (trials flown without a log file)."""

    def telemetry(self, t_ns: int, k: int, fields: dict[str, Any]) -> None:
        pass

    def setpoint(self, t_ns: int, k: int, vel_ned_mps: Any, yaw_rad: float | None = None,
                 pos_ned_m: Any = None, mode: str = "velocity", yaw_rate_radps: float | None = None) -> None:
        pass

    def policy(self, t_ns: int, k: int, action_ned_mps: Any, *, obs_age_s: float | None,
               belief_norm: float, compute_cycles: float) -> None:
        pass

    def mission(self, t_ns: int, phase: str, *, hover_index: int | None = None, detail: str = "") -> None:
        pass

    def event(self, t_ns: int, k: int | None, kind: str, message: str, severity: str = "info") -> None:
        pass


class RadioChannel(Protocol):
    """The master-to-follower radio of the world (lives in the trial, not in the controllers)."""

    def broadcast(self, t_ns: int, message: MasterBroadcast) -> None: ...
    def newest(self, follower_index: int, t_ns: int) -> MasterBroadcast | None: ...


class TruthSource(Protocol):
    """The world's ground truth; only the privileged expert may read it."""

    def true_positions_ned_m(self) -> NDArray[np.float64] | None: ...
    def true_yaw_rad(self, k: int) -> float: ...


@dataclass
class MasterCommand:
    """The master's newest commanded action, for the privileged expert and the progress line."""

    t_ns: int = 0
    vel_cmd_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_cmd_rad: float = 0.0
    yaw_rate_cmd_radps: float = 0.0
    phase: int = 0  # fieldbci.mission.guidance.Phase
    hover_index: int = 0
    cruising: bool = False
    # The guidance's carrot along the plan (fieldbci.mission.predict), NaN outside the cruise.
    path_s_m: float = math.nan
    path_speed_mps: float = 0.0
    hover_elapsed_s: float = 0.0


@dataclass
class FleetProgress:
    """Where the trial is, for the live progress line."""

    stage: str = "preflight"  # preflight, takeoff, assemble, cruise, land, done
    phase: str = "-"  # guidance phase during the cruise: cruise, hover, done
    hover_index: int = 0  # the current or next hover point


@dataclass(frozen=True)
class Failure:
    k: int
    t_ns: int
    kind: str  # "vehicle_lost", "failsafe", "policy_failed", "command_failed"
    message: str


@dataclass(frozen=True)
class ControllerTimeouts:
    """Bounds (wall seconds unless named sim) on every wait of a controller.

    In lockstep the sim bounds are judged in sim time, `health_s` and `link_loss_s` too
    (the latter as "telemetry stale", see `controllers.lockstep`); the wall bounds of
    MAVSDK requests (`connect_s`, `command_s`) stay wall time.
    """

    connect_s: float = 10.0
    health_s: float = 15.0
    command_s: float = 5.0
    takeoff_sim_s: float = 40.0
    stage_sim_s: float = 60.0  # transit or vertical move into the slot
    assemble_sim_s: float = 60.0  # master: the formation settles at the start point
    land_sim_s: float = 90.0
    link_loss_s: float = 2.0  # no position telemetry for this long (wall) = vehicle lost


class Fleet:
    """Shared ground-station state for one trial."""

    def __init__(self, mission: Mission, links: Sequence[VehicleLink], clock: SimClock,
                 flight_log: TrialLog, radio: RadioChannel,
                 timeouts: ControllerTimeouts | None = None, truth: TruthSource | None = None) -> None:
        self.mission = mission
        self.links = list(links)
        self.clock = clock
        self.log = flight_log
        self.radio = radio
        self.timeouts = timeouts or ControllerTimeouts()
        self.truth = truth
        self.offsets_frd_m = mission.slot_offsets_frd_m()
        self.failures: dict[int, Failure] = {}
        # Followers flying out of the formation on a GPS fix loss (faults.keepclear), and vehicles
        # out of it that are on the ground (their `touchdown` / `crashed` record): no zone left.
        self.departed: set[int] = set()
        self.down: set[int] = set()
        # Vehicle -> message, for a vehicle the world wrecked without a fault of its own (written
        # from the vehicles' thread; `check_link` turns it into a `crashed` failure).
        self.wrecks: dict[int, str] = {}
        self.zone_radius_m = zone_radius_m(mission.swarm.min_separation_m)
        self.neighbour_clear_m = neighbour_clear_m(mission.swarm.min_separation_m)
        self._keep_clear_logged: set[tuple[int, int]] = set()
        self.guard = guard_for_mission(mission)
        self.master_cmd = MasterCommand()
        self.cruise_started = asyncio.Event()
        self.cruise_done = asyncio.Event()
        self._stage_done: dict[str, set[int]] = {}
        self._stage_changed = asyncio.Event()
        self.progress = FleetProgress()
        self._tickers: list[Ticker] = []

    def ticker(self, period_ns: int) -> Ticker:
        """A sim-time ticker whose missed ticks count in `missed_ticks`."""
        t = Ticker(self.clock, period_ns)
        self._tickers.append(t)
        return t

    @property
    def missed_ticks(self) -> int:
        """Control steps skipped because a controller ran late (the loop could not keep up)."""
        return sum(t.missed for t in self._tickers)

    @property
    def n_vehicles(self) -> int:
        return len(self.links)

    def now_ns(self) -> int:
        return self.clock.now_ns()

    def alive(self, k: int) -> bool:
        return k not in self.failures

    def live_followers(self) -> list[int]:
        """Followers in the formation: alive and not leaving it."""
        return [k for k in range(1, self.n_vehicles) if self.alive(k) and k not in self.departed]

    def leave(self, k: int, event: str, message: str) -> None:
        """Follower k leaves the formation on a fix loss (`leave_formation`) or rejoins it."""
        if event == "leave_formation":
            self.departed.add(k)
        else:
            self.departed.discard(k)
        self.log.event(self.now_ns(), k, event, message, "warning" if event == "leave_formation" else "info")

    def keep_clear_zones(self, k: int) -> list[Zone]:
        """The keep-clear zones vehicle k must stay out of: one per vehicle out of the formation and
        not yet on the ground, about its last telemetry (faults.keepclear)."""
        zones = []
        for j in sorted(self.failures):
            if j == k or j in self.down or (pos := self.links[j].tel.pos_ned_m) is None:
                continue
            zones.append(make_zone(j, pos, self.links[j].tel.flight_mode == FlightMode.LAND, self.zone_radius_m))
        return zones

    def _other_indices(self, k: int) -> list[int]:
        """The vehicles other than k still in the formation that have telemetry."""
        return [j for j, link in enumerate(self.links)
                if j != k and j not in self.failures and link.tel.pos_ned_m is not None]

    def _others(self, k: int) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """The last telemetry (positions, velocities) of the vehicles other than k still in the
        formation."""
        tels = [self.links[j].tel for j in self._other_indices(k)]
        if not tels:
            return None, None
        return (np.asarray([t.pos_ned_m for t in tels], dtype=np.float64),
                np.asarray([t.vel_ned_mps for t in tels], dtype=np.float64))

    def other_followers_velocities(self, k: int) -> NDArray[np.float64] | None:
        """The last telemetry velocities of the followers other than k still in the formation (the
        link fallback's departure cue: `faults.fallback`); None when none has telemetry."""
        vels = [link.tel.vel_ned_mps for j, link in enumerate(self.links)
                if j not in (0, k) and j not in self.failures and link.tel.pos_ned_m is not None]
        return np.asarray(vels, dtype=np.float64) if vels else None

    def keep_clear_velocity(self, k: int, pos_ned_m: Any, vel: tuple[float, float, float]
                            ) -> tuple[float, float, float]:
        """Vehicle k's velocity command pushed out of the zones (unchanged without any)."""
        zones = self.keep_clear_zones(k) if self.failures else []
        if not zones:
            return vel
        out, acted = keep_clear_velocity(np.asarray(pos_ned_m, dtype=np.float64), np.asarray(vel), zones,
                                         *self._others(k), clear_m=self.neighbour_clear_m)
        self._log_keep_clear(k, acted, zones)
        return (float(out[0]), float(out[1]), float(out[2]))

    def keep_clear_neighbours(self, k: int, pos_ned_m: Any, vel: tuple[float, float, float]
                              ) -> tuple[float, float, float]:
        """Vehicle k's command with its closing speed on every vehicle still in the formation
        limited, zone or none (the link fallback's catch-up: `faults.keepclear.neighbour_limit`)."""
        out = neighbour_limit(np.asarray(pos_ned_m, dtype=np.float64), np.asarray(vel, dtype=np.float64),
                              *self._others(k), clear_m=self.neighbour_clear_m)
        return (float(out[0]), float(out[1]), float(out[2]))

    def collision_prevention(self, k: int, t_ns: int, pos_ned_m: Any, vel: tuple[float, float, float]
                             ) -> tuple[float, float, float]:
        """Follower k's command under `swarm.collision_prevention_m` (`core.collision`; unchanged
        without it), against the last telemetry of every other vehicle still in the formation."""
        if self.guard is None:
            return vel
        idx = self._other_indices(k)
        pos = np.asarray([self.links[j].tel.pos_ned_m for j in idx], dtype=np.float64).reshape(-1, 3)
        vels = np.asarray([self.links[j].tel.vel_ned_mps for j in idx], dtype=np.float64).reshape(-1, 3)
        own = np.asarray(self.links[k].tel.vel_ned_mps, dtype=np.float64)
        out, events = self.guard.limit(k, t_ns, np.asarray(pos_ned_m, dtype=np.float64),
                                       np.asarray(vel, dtype=np.float64), idx, pos, vels, own_vel_ned_mps=own)
        for e in events:
            self.log.event(t_ns, e.k, e.kind, e.message, e.severity)
        return (float(out[0]), float(out[1]), float(out[2]))

    def finish_collision_prevention(self) -> None:
        """The end events of the guard's open episodes (the cruise is over)."""
        if self.guard is not None:
            t = self.now_ns()
            for e in self.guard.finish(t):
                self.log.event(t, e.k, e.kind, e.message, e.severity)

    def keep_clear_position(self, k: int, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        zones = self.keep_clear_zones(k) if self.failures else []
        if not zones:
            return pos
        out, acted = keep_clear_position(np.asarray(pos, dtype=np.float64), zones)
        self._log_keep_clear(k, acted, zones)
        return (float(out[0]), float(out[1]), float(out[2]))

    def _log_keep_clear(self, k: int, acted: list[int], zones: list[Zone]) -> None:
        for zk in acted:
            if (k, zk) not in self._keep_clear_logged:
                self._keep_clear_logged.add((k, zk))
                z = next(z for z in zones if z.k == zk)
                self.log.event(self.now_ns(), k, "keep_clear",
                               f"command pushed out of the keep-clear zone of {z.describe()}", "warning")

    def fail(self, k: int, kind: str, message: str) -> None:
        """Record that vehicle k is out of the formation; the others go on."""
        if k in self.failures:
            return
        t = self.now_ns()
        self.failures[k] = Failure(k, t, kind, message)
        self.log.event(t, k, kind, message, severity="error")
        log.warning("vehicle %d out of the trial: %s: %s", k, kind, message)
        self._stage_changed_set()

    @property
    def lockstep(self) -> Lockstep | None:
        """The lockstep clock, if the trial flies in lockstep."""
        return self.clock if isinstance(self.clock, Lockstep) else None

    def _stage_changed_set(self) -> None:
        lock = self.lockstep
        if lock is not None:  # the waiters act on this change before the world moves on
            lock.hold_event_waiters()
        self._stage_changed.set()

    def pass_stage(self, name: str, k: int) -> None:
        """Mark vehicle k as through stage `name` without waiting for the others."""
        self._stage_done.setdefault(name, set()).add(k)
        self._stage_changed_set()

    async def stage(self, name: str, k: int, timeout_s: float, *, sim_s: float | None = None) -> bool:
        """Barrier: vehicle k reached stage `name`; wait until every live vehicle has.

        Returns False if the wait ran out (`timeout_s` wall; in lockstep `sim_s` of sim time,
        `timeout_s` then only guards against a hang), True otherwise. A vehicle that
        fails while others wait is dropped from the barrier, so it can never block them.
        """
        self._stage_done.setdefault(name, set()).add(k)
        self._stage_changed_set()
        lock = self.lockstep
        deadline_ns = None if lock is None or sim_s is None else self.now_ns() + s_to_ns(sim_s)
        try:
            async with asyncio.timeout(timeout_s):
                while not self._stage_complete(name):
                    self._stage_changed.clear()
                    if lock is None:
                        await self._stage_changed.wait()
                    elif not await lock.wait_event(self._stage_changed, deadline_ns):
                        raise TimeoutError
        except TimeoutError:
            missing = [j for j in range(self.n_vehicles)
                       if self.alive(j) and j not in self._stage_done.get(name, set())]
            if k == 0:
                self.log.event(self.now_ns(), None, "stage_timeout",
                               f"stage {name}: vehicles {missing} not there after "
                               f"{timeout_s if deadline_ns is None else sim_s:g} s",
                               severity="warning")
            return False
        return True

    def _stage_complete(self, name: str) -> bool:
        done = self._stage_done.get(name, set())
        return all(j in done for j in range(self.n_vehicles) if self.alive(j))

    def follower_slot_errors_m(self) -> tuple[list[int], NDArray[np.float64]]:
        """Live followers with telemetry and their distance to their slot, from telemetry only.

        Positions are the averaged raw GPS fixes where every vehicle has them (see
        `TelemetrySnapshot.gps_avg_ned_m`), the autopilots' estimates otherwise.
        """
        master = self.links[0].tel
        ks = [k for k in self.live_followers() if self.links[k].tel.pos_ned_m is not None]
        if master.pos_ned_m is None or not ks:
            return [], np.zeros(0)
        avg = [self.links[k].tel.gps_avg_ned_m() for k in [0, *ks]]
        if all(a is not None for a in avg):
            mp = np.array(avg[0])
            pos = np.array(avg[1:])
        else:
            mp = np.array(master.pos_ned_m)
            pos = np.array([self.links[k].tel.pos_ned_m for k in ks])
        off = self.offsets_frd_m[[k - 1 for k in ks]]
        return ks, slot_errors_m(mp[None], np.array([master.yaw_rad]), pos[None], off)[0]
