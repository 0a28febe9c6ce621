"""The mission's scripted faults in the headless runner: the SITL trial's schedule and outcomes,
and the PX4 reactions the shim has, on the in-process world.

The same `FaultSchedule` (anchored on the runner's `takeoff` and `hover_start` records), the
same navigation fault model (`faults.nav`, on the runner's `NavErrorModel`, drawn from the
same seed), the same radio channel blackout, the same JSBSim wind and motor thrust, and the
same touchdown / crash judge as SITL (`faults.outcome`). Where SITL's reaction comes from the
shim's failsafes, this module makes the same decision on the same rule and writes the same
/events records (`vehicle:failsafe`, `vehicle:mode`, then the follower taken out of the
formation as the SITL controller does: `failsafe`); a vehicle taken out flies its failsafe
(land) and is no longer commanded by the runner.

`gcs_link_loss` and `battery_drop` fly on `headless.autopilot`: the cut link (the ground
station reports the vehicle lost; PX4 holds after COM_OF_LOSS_T and returns after
COM_DL_LOSS_T) and the battery thresholds (BAT_LOW_THR: RTL, BAT_CRIT_THR: land), with the
shim's records, so the event sequence is SITL's.

`keep` (`headless.keepclear`) is the swarm's own care around them, as the SITL controllers
take it: a follower that loses its fix leaves the formation before PX4 lands it, and every
commanded vehicle keeps out of the keep-clear zones of the vehicles taken out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.core.units import ns_to_s
from fieldbci.dynamics.controller import Mode
from fieldbci.faults.fallback import SlotHoldFallback
from fieldbci.faults.nav import GpsFaults, position_invalid
from fieldbci.faults.outcome import OutcomeWatch
from fieldbci.faults.schedule import FaultSchedule, FaultTransition
from fieldbci.headless.autopilot import MAVSDK_NAME, ApMode, HeadlessAutopilot
from fieldbci.headless.keepclear import HeadlessKeepClear
from fieldbci.mission.loader import Mission
from fieldbci.mission.predict import FlightPlan


class HeadlessFaults:
    """Faults of one headless trial; `trial` is the runner's `_Trial` (swarm, ctl, nav, channel)."""

    def __init__(self, trial: Any, seed: int) -> None:
        m: Mission = trial.mission
        self.trial = trial
        self.schedule = FaultSchedule(m.spec.faults, m.n_vehicles)
        self.watch = OutcomeWatch(trial.swarm.ground_offsets_ned_m[:, 2])
        self.gps = GpsFaults(trial.nav, seed)
        self.out: set[int] = set()  # taken out of the formation: flying their own failsafe
        self._wrecks_reported: set[int] = set()
        self._wind: dict[int, tuple[float, float, float]] = {}
        self._position_failsafe: set[int] = set()
        timeout_s = m.swarm.link_timeout_s
        offsets = m.slot_offsets_frd_m()
        self.ap = HeadlessAutopilot(trial.ctl, trial.swarm.ground_offsets_ned_m, m.geofence.max_alt_m,
                                    lambda k, kind, msg, sev: trial.event(k, kind, msg, sev))
        self.dead: set[int] = set()  # vehicle_crash: a dead autopilot has no failsafe either
        plan = FlightPlan.from_mission(m)
        self.fallbacks = [] if timeout_s is None else [SlotHoldFallback(timeout_s, offsets[i], plan)
                                                       for i in range(m.n_followers)]
        self.keep = HeadlessKeepClear(self)  # leaving on a fix loss, keep-clear zones (faults.keepclear)

    def __bool__(self) -> bool:
        return bool(self.schedule)

    def phase(self, phase: str, hover_index: int | None, t_ns: int) -> None:
        if phase == "takeoff":
            self.schedule.takeoff(t_ns)
        elif phase == "hover_start" and hover_index is not None:
            self.schedule.hover_started(hover_index, t_ns)

    def step(self, dt_s: float) -> None:
        self.gps.step(dt_s)

    def poll(self, t_ns: int) -> None:
        """At each control period, before its physics: due transitions, PX4's reactions, outcomes."""
        self._new_wrecks()
        if not self.schedule:
            return
        due = self.schedule.due(t_ns)
        for tr in due:  # the faults first (SITL's fault driver writes them all), then what they cause
            for k, kind, message in tr.event_records():
                self.trial.event(k, kind, message, "warning")
        for tr in due:
            self._apply(tr)
        for lost in np.flatnonzero(self.trial.nav.gps_lost):
            self._position_check(int(lost))
        st = self.trial.state
        ctl = self.trial.ctl
        armed = np.array([ctl.mode(k) != Mode.DISARMED and k not in self.dead for k in range(len(st.on_ground))])
        for k, mode in self.ap.step(t_ns, ns_to_s(CONTROL_DT_NS), st.pos_ned_m, st.on_ground, st.propulsion_power_w,
                                    armed):
            # The follower controller sees its vehicle leave offboard (unless its link is cut:
            # then it already reported it lost) and takes it out of the formation.
            self.take_out(k, "failsafe", f"vehicle left offboard: flight mode {MAVSDK_NAME[mode]}")
        for k, kind, message in self.watch.sample(st.pos_ned_m, st.vel_ned_mps, st.rpy_rad, st.on_ground):
            if kind == "crashed":  # a wreck leaves the formation, as `Fleet.fail` in SITL
                self.out.discard(k)
                self.take_out(k, kind, message)
            else:
                self.trial.event(k, kind, message, "info")

    def _new_wrecks(self) -> None:
        """A vehicle the world wrecked without a fault of its own (flown into the ground: its
        policy's commands or a lost link) is a crash too: reported once, and out of the formation
        as a faulted one's crash is (`poll`). Faulted vehicles are judged by `watch`."""
        wrecked = getattr(self.trial.swarm, "wrecked", None)  # a parallel swarm's workers keep their own
        if wrecked is None or not wrecked.any():
            return
        for k in (int(i) for i in np.flatnonzero(wrecked)):
            if k in self.watch.watched or k in self._wrecks_reported:
                continue
            self._wrecks_reported.add(k)
            self.watch.outcome[k] = "crashed"
            self.take_out(k, "crashed", f"flown into the ground at {self.trial.swarm.wreck_speed_mps[k]:.1f} m/s")

    def link_fallback(self, t_ns: int, latest: list[Any], est_ned_m: NDArray[np.float64]) -> dict[int, Any]:
        """Follower index -> the fallback's velocity command for those without broadcasts for
        swarm.link_timeout_s (the SITL follower controller's rule, `faults.fallback`), from each
        vehicle's estimate of its position `est_ned_m` (V, 3), logging each change."""
        holds: dict[int, Any] = {}
        go_ns = self.trial.cruise_start_ns
        since_go_s = None if go_ns is None or t_ns < go_ns else ns_to_s(t_ns - go_ns)
        vel_est: NDArray[np.float64] | None = None
        for i, fb in enumerate(self.fallbacks):
            if i + 1 in self.out:  # out of the formation: its controller stopped (as SITL's does)
                continue
            b = latest[i]
            age = float("inf") if b is None else ns_to_s(t_ns - b.t_sent_ns)
            others_vel = None
            if age > fb.timeout_s:  # the fallback flies: it needs the others' velocities
                # What the ground station's telemetry says of the other followers (the departure
                # cue in a hover; never the master's, which would be the radio it lost).
                if vel_est is None:
                    vel_est = self.trial.nav.velocity(self.trial.state.vel_ned_mps)
                others = [j for j in range(1, len(self.fallbacks) + 1) if j != i + 1 and j not in self.out]
                others_vel = vel_est[others]
            step = fb.step(age, b, est_ned_m[i + 1], since_go_s, others_vel)
            if step.event is not None:
                self.trial.event(i + 1, step.event, step.message, "warning" if step.event == "link_timeout" else "info")
            if step.vel_ned_mps is not None:
                holds[i] = step.vel_ned_mps
        return holds

    def flies_itself(self, k: int) -> bool:
        """Vehicle k flies its own failsafe (hold, return, land) and the trial cannot command it: its
        link is cut, or it returns or lands on its own. A hold with the link back can be landed."""
        if not self.ap.own_failsafe(k):
            return False
        return self.ap.link_cut(k) or not self.ap.holding(k)

    def down(self, k: int) -> bool:
        """Vehicle k, out of the formation, is on the ground or a wreck: nothing left to land."""
        return k in self.out and (bool(self.trial.state.on_ground[k]) or bool(self.trial.swarm.wrecked[k])) \
            and not self.outcome_pending(k)

    def outcome_pending(self, k: int) -> bool:
        """A faulted vehicle that was in the air and whose touchdown or crash is not recorded yet
        (SITL's trial waits for it the same way: `TrialFaults.after_landing`)."""
        w = self.watch
        return k in w.watched and k not in w.outcome and bool(w.airborne(k))

    def take_out(self, k: int, kind: str, message: str) -> None:
        """Vehicle k leaves the formation (as `Fleet.fail` records it in SITL)."""
        if k in self.out:
            return
        self.out.add(k)
        self.trial.event(k, kind, message, "error")

    def _position_check(self, k: int) -> None:
        """The shim's `failsafe._position`: land once the estimate is invalid."""
        if k in self._position_failsafe or not position_invalid(self.trial.nav, k):
            return
        if self.trial.state.on_ground[k]:
            return
        self._position_failsafe.add(k)
        lost_s = float(self.trial.nav.lost_s[k])
        self.trial.event(k, "vehicle:failsafe", f"position estimate invalid: no GPS fix for {lost_s:.1f} s "
                         "(EKF2_NOAID_TOUT + COM_POS_FS_DELAY) -> AUTO_LAND", "warning")
        self.trial.event(k, "vehicle:mode", "OFFBOARD -> AUTO_LAND (failsafe position estimate invalid)")
        self.trial.ctl.land(k)
        self.ap.force_mode(k, ApMode.AUTO_LAND)
        self.take_out(k, "failsafe", "vehicle left offboard: flight mode LAND")

    def _apply(self, tr: FaultTransition) -> None:
        f, swarm = tr.fault, self.trial.swarm
        if f.kind == "wind_gust":
            if tr.start:
                self._wind[tr.index] = f.vector_ned_mps
            else:
                self._wind.pop(tr.index, None)
            total = np.zeros(3)
            for vec in self._wind.values():
                total += np.asarray(vec, dtype=np.float64)
            swarm.set_extra_wind(total)
            return
        for k in tr.vehicles:
            if tr.start:
                self.watch.watch(k)
            if f.kind == "radio_blackout":
                self.trial.channel.blackout[k - 1] = tr.start
            elif f.kind == "gps_loss":
                if tr.start:
                    self.gps.lose(k, tr.index)
                else:
                    self.gps.regain(k)
            elif f.kind == "gps_glitch":
                self.gps.glitch(k, f.offset_ned_m if tr.start else None)
            elif f.kind == "motor_failure":
                swarm.set_motor_thrust_fraction(k, f.motor, f.thrust_fraction if tr.start else 1.0)
            elif f.kind == "gcs_link_loss":
                if tr.start:
                    self.ap.cut_link(k, self.trial.swarm.t_ns)
                    self.keep.went_silent(k)
                    # SITL: the controller's telemetry stops and it reports the vehicle lost.
                    self.take_out(k, "vehicle_lost", "no telemetry: MAVLink link cut (gcs_link_loss)")
                else:
                    self.ap.restore_link(k)
                    self.keep.talks_again(k)
            elif f.kind == "battery_drop" and tr.start:
                self.ap.drop_battery(k, f.remaining)
            elif f.kind == "vehicle_crash" and tr.start:
                self.dead.add(k)
                self.keep.went_silent(k)
                for motor in range(1, 5):
                    swarm.set_motor_thrust_fraction(k, motor, 0.0)
                # SITL: the vehicle stops answering and its controller reports it lost.
                self.take_out(k, "vehicle_lost", "vehicle stopped answering (vehicle_crash)")
