"""The swarm keeping clear of vehicles on their own failsafe, in the headless runner: the SITL
controllers' rules (`fieldbci.faults.keepclear`) on what the ground station would know.

What the ground station knows of a vehicle taken out of the formation is its telemetry: its
own position estimate (the `NavErrorModel` the shim serves) and its flight mode, while its
link carries them; frozen at the cut for a cut link or a dead autopilot (as a SITL vehicle's
telemetry stops). Its zone ends at its `touchdown` or `crashed` record (the same truth judge
on both sides). A follower sees its fix type drop the control step the fault starts (SITL: at
the next GPS_RAW_INT, up to 0.2 s later).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import MasterBroadcast
from fieldbci.faults.keepclear import (
    Departure,
    Zone,
    keep_clear_position,
    keep_clear_velocity,
    make_zone,
    mission_escape_offsets_frd_m,
    neighbour_clear_m,
    neighbour_limit,
    zone_radius_m,
)
from fieldbci.headless.autopilot import ApMode


class HeadlessKeepClear:
    """`faults` is the trial's `HeadlessFaults` (its `trial`, `out`, `ap`, `dead`, `watch`)."""

    def __init__(self, faults: Any) -> None:
        self.faults = faults
        m = faults.trial.mission
        self.radius_m = zone_radius_m(m.swarm.min_separation_m)
        self.clear_m = neighbour_clear_m(m.swarm.min_separation_m)
        self.est_ned_m: NDArray[np.float64] | None = None  # every vehicle's estimate this step
        self.est_vel_ned_mps: NDArray[np.float64] | None = None
        self.departures = [Departure(e) for e in mission_escape_offsets_frd_m(m)] if faults else []
        self.silent_at: dict[int, NDArray[np.float64]] = {}  # last known estimate of a silent vehicle
        self._logged: set[tuple[int, int]] = set()
        self.zones: list[Zone] = []

    def went_silent(self, k: int) -> None:
        """Vehicle k's telemetry stops (its link cut, its autopilot dead): its last estimate stays."""
        t = self.faults.trial
        self.silent_at[k] = t.nav.position(t.state.pos_ned_m[k:k + 1])[0].copy()

    def talks_again(self, k: int) -> None:
        self.silent_at.pop(k, None)

    def update(self, est_ned_m: NDArray[np.float64] | None = None) -> None:
        """The zones of this control step (before any command); `est_ned_m` is every vehicle's
        position estimate this step, when the caller has it already."""
        f = self.faults
        if not f.out:
            self.zones = []
            return
        t = f.trial
        est = t.nav.position(t.state.pos_ned_m) if est_ned_m is None else est_ned_m
        self.est_ned_m = est
        self.est_vel_ned_mps = t.nav.velocity(t.state.vel_ned_mps)
        zones = []
        for k in sorted(f.out):
            if k in f.watch.outcome:  # on the ground: nothing left to keep clear of
                continue
            silent = k in self.silent_at
            pos = self.silent_at[k] if silent else est[k]
            landing = not silent and f.ap.v[k].mode is ApMode.AUTO_LAND
            zones.append(make_zone(k, pos, landing, self.radius_m))
        self.zones = zones

    def departing(self, i: int) -> bool:
        return bool(self.departures) and self.departures[i].active

    def check_fix(self, i: int) -> None:
        """Follower i's controller looks at its fix type (rule 1 of `faults.keepclear`)."""
        if not self.departures or i + 1 in self.faults.out:
            return
        dep = self.departures[i]
        ev = dep.step(not bool(self.faults.trial.nav.gps_lost[i + 1]))
        if ev is not None:
            self.faults.trial.event(i + 1, ev, dep.message(ev), "warning" if ev == "leave_formation" else "info")

    def escape(self, i: int, newest: MasterBroadcast | None, age_s: float, pos_ned_m: NDArray[np.float64]
               ) -> NDArray[np.float64]:
        return self.departures[i].velocity(newest, age_s, pos_ned_m)

    def velocity(self, k: int, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64]
                 ) -> NDArray[np.float64]:
        if not self.zones:
            return vel_ned_mps
        out, acted = keep_clear_velocity(pos_ned_m, vel_ned_mps, [z for z in self.zones if z.k != k],
                                         *self._others(k), clear_m=self.clear_m)
        self._log(k, acted)
        return out

    def neighbours(self, k: int, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                   est_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Vehicle k's command with its closing speed on every vehicle still in the formation
        limited (`faults.keepclear.neighbour_limit`), from this step's estimates `est_ned_m`."""
        t = self.faults.trial
        keep = [j for j in range(len(est_ned_m)) if j != k and j not in self.faults.out]
        vel = t.nav.velocity(t.state.vel_ned_mps)
        return neighbour_limit(pos_ned_m, vel_ned_mps, est_ned_m[keep], vel[keep], self.clear_m)

    def position(self, k: int, target_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.zones:
            return target_ned_m
        out, acted = keep_clear_position(target_ned_m, [z for z in self.zones if z.k != k])
        self._log(k, acted)
        return out

    def _others(self, k: int) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """The estimates (positions, velocities) of the vehicles other than k still in the
        formation (what the ground station's telemetry says of them)."""
        if self.est_ned_m is None or self.est_vel_ned_mps is None:
            return None, None
        keep = [j for j in range(len(self.est_ned_m)) if j != k and j not in self.faults.out]
        return self.est_ned_m[keep], self.est_vel_ned_mps[keep]

    def _log(self, k: int, acted: list[int]) -> None:
        for zk in acted:
            if (k, zk) not in self._logged:
                self._logged.add((k, zk))
                z = next(z for z in self.zones if z.k == zk)
                self.faults.trial.event(k, "keep_clear", f"command pushed out of the keep-clear zone of {z.describe()}",
                                        "warning")
