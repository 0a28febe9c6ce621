"""The headless in-process trial: the whole swarm on JSBSim, as fast as the CPU allows.

Sequence (sim time, one clock):
1. takeoff: every vehicle climbs straight up from its ground position to its own
   transit layer (ordered like the final slot altitudes; see mission/assembly.py);
2. assemble: each flies level, on its layer, above its slot at the spiral start, then
   all move onto their slots (the master onto the spiral start, facing along it) and wait
   until the formation has settled within `settle_tolerance_m`;
3. cruise: the master flies `MasterGuidance` at the control rate, hovering with the
   settle rule; it broadcasts its state and command at `radio.broadcast_hz` through the
   radio model; the followers fly their policy;
4. land: each climbs or descends to its layer, flies back above its ground position and
   lands there (return-to-launch), so no vehicle ever descends onto another.

Takeoff, assembly and landing fly `fieldbci.mission.assembly.assembly_plan`, the plan the
SITL controllers fly: horizontal moves happen in layers at least `min_separation_m` apart
in altitude, and vertical moves keep the order of vehicles sharing a column.

Followers: "expert" (privileged: the master's true state and command), "hover" (ignores
the master and holds where it was when the cruise began: the deliberately bad follower),
or any object with `reset(n_followers)` and `act(views) -> (N, 3)` given `FollowerView`s
built from the follower's noisy GPS/velocity and the broadcasts its link delivered.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.rates import CONTROL_DT_NS, PHYSICS_DT_NS
from fieldbci.core.records import FollowerView, MasterBroadcast
from fieldbci.core.seeds import run_seeds
from fieldbci.core.units import S_PER_NS, ns_to_s, period_ns, s_to_ns
from fieldbci.dynamics.controller import Mode
from fieldbci.dynamics.parallel import ParallelJSBSimSwarm
from fieldbci.dynamics.sensors import NavErrorModel
from fieldbci.dynamics.state import SwarmState
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.errors import FieldbciError
from fieldbci.headless.collision import HeadlessGuard
from fieldbci.headless.faults import HeadlessFaults
from fieldbci.headless.result import HeadlessResult, MetricsRecorder
from fieldbci.headless.settle import GpsSettleJudge
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.formation import expert_follower_velocity
from fieldbci.mission.guard import guard_for_mission
from fieldbci.mission.guidance import MasterGuidance, Phase, plan_fields
from fieldbci.mission.loader import Mission
from fieldbci.radio.broadcast import BroadcastLinks, log_packets
from fieldbci.radio.compute import compute_cycles

log = logging.getLogger(__name__)

TRUTH_EVERY_STEPS = 8  # 50 Hz truth samples at 400 Hz physics
TAKEOFF_TIMEOUT_S = 40.0
TRANSIT_TIMEOUT_S = 60.0
LAND_TIMEOUT_S = 90.0


class FollowerPolicyLike(Protocol):
    def reset(self, n_followers: int) -> None: ...
    def act(self, views: Sequence[FollowerView]) -> NDArray[np.float64]: ...


class _SimTimeUp(Exception):
    """`max_sim_s` reached: the trial stops where it is."""


def _policy_kind(policy: object) -> str:
    if isinstance(policy, str):
        if policy not in ("expert", "hover", "expert-telemetry"):
            raise ValueError(f"follower_policy must be 'expert', 'hover' or a policy object, got {policy!r}")
        return policy
    algo = getattr(policy, "algo", None)
    if algo in ("expert", "expert-telemetry") and not hasattr(policy, "act"):
        return str(algo)
    if not (hasattr(policy, "reset") and hasattr(policy, "act")):
        raise TypeError("follower_policy needs reset(n_followers) and act(views) methods")
    return "learned"


def _yaw_rate(rpy: NDArray[np.float64], rates: NDArray[np.float64]) -> float:
    """Euler yaw rate psi' = (q sin(phi) + r cos(phi)) / cos(theta) of one vehicle (rad/s)."""
    phi, theta = float(rpy[0]), float(rpy[1])
    return (float(rates[1]) * math.sin(phi) + float(rates[2]) * math.cos(phi)) / max(math.cos(theta), 0.1)


def _t3(v: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


class _Trial:
    def __init__(self, mission: Mission, policy: Any, seed: int, flog: Any, max_sim_s: float | None,
                 workers: int = 1) -> None:
        self.mission = mission
        self.kind = _policy_kind(policy)
        self.policy = policy
        self.policy_name = self.kind if self.kind != "learned" else str(getattr(policy, "algo", type(policy).__name__))
        self.seed = seed
        self.flog = flog
        self.max_sim_ns = None if max_sim_s is None else s_to_ns(max_sim_s)
        seeds = run_seeds(seed)  # the same streams as the SITL stack's for this seed
        radio_seed, sensor_seed, world, fix_seed = seeds.radio, seeds.sensor, seeds.world, seeds.fix
        self.swarm: JSBSimSwarm | ParallelJSBSimSwarm = (
            JSBSimSwarm(mission, seed=world) if workers <= 1 else ParallelJSBSimSwarm(mission, seed=world, workers=workers)
        )
        self.ctl = self.swarm.controller
        self.n = mission.n_vehicles
        self.nf = mission.n_followers
        self.offsets = mission.slot_offsets_frd_m()
        self.sensor_rng = np.random.default_rng(sensor_seed)
        sens = mission.sensors
        # Every vehicle's own estimate (position error drifting like an EKF's, velocity noise):
        # the same model the shim serves through MAVSDK and the POMDP trains on.
        self.nav = NavErrorModel((self.n,), gps_noise_m=sens.gps_noise_m, vel_noise_mps=sens.vel_noise_mps,
                                 tau_s=sens.pos_error_tau_s, rng=self.sensor_rng)
        # The master judges "settled" from averaged raw GPS fixes, as in SITL.
        self.fixes = GpsSettleJudge(self.n, sens.gps_noise_m, np.random.default_rng(fix_seed))
        self.channel = BroadcastLinks(self.nf, mission.radio, radio_seed)
        self.cycles = float(compute_cycles(mission.compute.sample_bits, mission.compute.workload_cycles_per_bit))
        self.metrics = MetricsRecorder(mission)
        self.state = self.swarm.state()
        if mission.spec.faults and workers > 1:
            raise FieldbciError("faults: the headless runner flies scripted faults with workers=1 only")
        self.faults = HeadlessFaults(self, seed)  # the mission's `faults:` (headless/faults.py)
        cp = guard_for_mission(mission)  # every follower's command, as SITL's controllers
        self.guard = None if cp is None else HeadlessGuard(self, cp)
        self.phase = -1  # guidance phase during cruise; -1 outside it
        self.cruise_start_ns: int | None = None  # the followers' go (FollowerView.cruise_start_ns)
        self._steps = 0

    # --- stepping ------------------------------------------------------------------------
    def advance_control_period(self) -> None:
        """One 50 ms control period of physics, sampling truth at 50 Hz."""
        end = self._steps + CONTROL_DT_NS // PHYSICS_DT_NS
        self.faults.poll(self.swarm.t_ns)
        self.nav.step(ns_to_s(CONTROL_DT_NS))
        self.faults.step(ns_to_s(CONTROL_DT_NS))
        while self._steps < end:
            # Step to the next 50 Hz truth sample or the end of the period, whichever first:
            # as few step() calls as possible (each is a round trip for a parallel swarm).
            n = min((self._steps // TRUTH_EVERY_STEPS + 1) * TRUTH_EVERY_STEPS, end) - self._steps
            self.swarm.step(n)
            self._steps += n
            if self._steps % TRUTH_EVERY_STEPS == 0:
                self.state = self.swarm.state()
                self.metrics.sample(self.state, self.phase)
                if self.flog is not None:
                    for k in range(self.n):
                        self.flog.truth(self.state.t_ns, k, self.state)
        if self._steps % TRUTH_EVERY_STEPS:
            self.state = self.swarm.state()
        if self.max_sim_ns is not None and self.swarm.t_ns >= self.max_sim_ns:
            raise _SimTimeUp

    def hold_until(self, targets: NDArray[np.float64], yaw: NDArray[np.float64] | None,
                   done: Callable[[SwarmState], bool], timeout_s: float, what: str,
                   broadcast: bool = False) -> bool:
        """Command position setpoints (n, 3) each control step until `done` or the timeout;
        with `broadcast` the master is on the radio meanwhile (the hold before the cruise)."""
        t_end = self.swarm.t_ns + s_to_ns(timeout_s)
        bcast_period_ns = period_ns(self.mission.radio.broadcast_hz)
        next_bcast_ns = self.swarm.t_ns
        while True:
            if broadcast:
                # As SITL's master, whose broadcast loop starts once it has assembled: the
                # followers hold their slots with the master's state (at rest, no plan point yet)
                # fresh when the cruise begins, instead of starting it blind.
                self.channel.deliver(self.swarm.t_ns)
                if self.swarm.t_ns >= next_bcast_ns:
                    self.broadcast(self.state, np.zeros(3), self.swarm.t_ns, None, phase=int(Phase.CRUISE))
                    next_bcast_ns += bcast_period_ns
            for k in range(self.n):
                if k in self.faults.out:  # flying its own failsafe
                    continue
                y = None if yaw is None else float(yaw[k])
                self.ctl.set_position(k, targets[k], yaw_rad=y)
                if self.flog is not None:
                    self.flog.setpoint(self.swarm.t_ns, k, None, yaw_rad=y, pos_ned_m=targets[k], mode="position")
            self.advance_control_period()
            if done(self._without_out(self.state, targets)):
                return True
            if self.swarm.t_ns >= t_end:
                log.warning("%s: %s not done after %.0f s; going on", self.mission.name, what, timeout_s)
                self.event(None, "timeout", f"{what} not done after {timeout_s:.0f} s", "warning")
                return False

    def _without_out(self, s: SwarmState, targets: NDArray[np.float64]) -> SwarmState:
        """`s` with the vehicles taken out of the formation shown at their targets, at rest: the
        stage predicates then wait for the others only."""
        if not self.faults.out:
            return s
        rows = sorted(self.faults.out)
        pos, vel = s.pos_ned_m.copy(), s.vel_ned_mps.copy()
        pos[rows], vel[rows] = targets[rows], 0.0
        return dataclasses.replace(s, pos_ned_m=pos, vel_ned_mps=vel)

    def event(self, k: int | None, kind: str, message: str, severity: str = "info") -> None:
        if self.flog is not None:
            self.flog.event(self.swarm.t_ns, k, kind, message, severity)

    def phase_log(self, phase: str, hover_index: int | None = None, detail: str = "") -> None:
        self.metrics.mark(phase, self.swarm.t_ns)
        self.faults.phase(phase, hover_index, self.swarm.t_ns)
        if self.flog is not None:
            self.flog.mission(self.swarm.t_ns, phase, hover_index=hover_index, detail=detail)

    # --- the trial -----------------------------------------------------------------------
    def run(self) -> bool:
        m = self.mission
        plan = assembly_plan(m)  # the same plan the SITL controllers fly
        slots0 = plan.slot_ned_m

        self.phase_log("takeoff")
        for k in range(self.n):
            self.ctl.arm(k)
            self.event(k, "arm", "armed")
        up = plan.takeoff_points_ned_m
        self.hold_until(up, None, lambda s: bool(np.all(np.abs(s.pos_ned_m[:, 2] - up[:, 2]) < 0.5)),
                        TAKEOFF_TIMEOUT_S, "takeoff")

        self.phase_log("assemble")
        yaws = np.full(self.n, plan.yaw0_rad)
        above = plan.transit_points_ned_m
        self.hold_until(above, yaws, lambda s: bool(np.all(np.linalg.norm(s.pos_ned_m[:, :2] - above[:, :2], axis=1) < 0.5)),
                        TRANSIT_TIMEOUT_S, "transit to the formation")
        tol = m.path.settle_tolerance_m

        def settled(s: SwarmState) -> bool:
            err = np.linalg.norm(s.pos_ned_m - slots0, axis=1)
            # The mission's own settle rule, and nobody still moving.
            return bool(err.max() <= tol and np.linalg.norm(s.vel_ned_mps, axis=1).max() < 0.5)

        self.hold_until(slots0, yaws, settled, m.path.settle_timeout_s + 30.0, "assembly", broadcast=True)

        finished = self.cruise()
        if self.guard is not None:
            self.guard.finish(self.swarm.t_ns)

        self.phase_log("land")
        cur = self.state.pos_ned_m
        lift = np.column_stack([cur[:, 0], cur[:, 1], plan.layer_down_m])
        self.hold_until(lift, None, lambda s: bool(np.all(np.abs(s.pos_ned_m[:, 2] - lift[:, 2]) < 0.5)),
                        TAKEOFF_TIMEOUT_S, "climb to the return layers")
        home = plan.takeoff_points_ned_m
        self.hold_until(home, None, lambda s: bool(np.all(np.linalg.norm(s.pos_ned_m[:, :2] - home[:, :2], axis=1) < 0.5)),
                        TRANSIT_TIMEOUT_S, "return to launch")
        for k in range(self.n):
            if not self.faults.flies_itself(k):  # a vehicle on its own return or landing keeps at it
                self.ctl.land(k)
        t_end = self.swarm.t_ns + s_to_ns(LAND_TIMEOUT_S)
        while not all((self.ctl.mode(k) == Mode.IDLE and not self.faults.outcome_pending(k)) or self.faults.down(k)
                      for k in range(self.n)):
            if self.flog is not None:
                for k in range(self.n):
                    self.flog.setpoint(self.swarm.t_ns, k, None, mode="land")
            self.advance_control_period()
            if self.swarm.t_ns >= t_end:
                self.event(None, "timeout", "landing not done", "warning")
                return False
        for k in range(self.n):
            self.ctl.disarm(k)
            self.event(k, "disarm", "landed and disarmed")
        self.phase_log("landed")
        return finished

    def cruise(self) -> bool:
        m = self.mission
        guidance = MasterGuidance(m, 1)
        if self.kind == "learned":
            bind = getattr(self.policy, "bind_mission", None)
            if callable(bind):
                bind(m)
            self.policy.reset(self.nf)
        tol = m.path.settle_tolerance_m
        bcast_period_ns = period_ns(m.radio.broadcast_hz)
        next_bcast_ns = self.swarm.t_ns
        t0_ns = self.swarm.t_ns
        self.cruise_start_ns = t0_ns
        hold_pos = self.state.pos_ned_m[1:].copy()
        prev_action = np.zeros((self.nf, 3))
        settled_logged = -1
        dt_s = ns_to_s(CONTROL_DT_NS)
        self.phase = int(Phase.CRUISE)
        self.phase_log("cruise_start")
        while True:
            if 0 in self.faults.out:  # as SITL's abort: no mission without the master; the others come home
                self.phase = -1
                self.event(None, "abort", "master lost: the followers hold, then return and land", "warning")
                return False
            s = self.state
            t_ns = self.swarm.t_ns
            mpos, myaw = s.pos_ned_m[0], float(s.rpy_rad[0, 2])
            # What the master knows, as in SITL: its own estimate steers the guidance, and
            # the followers' averaged GPS fixes say whether the formation has settled.
            m_est = self.nav.position(s.pos_ned_m[0:1])[0]
            self.fixes.sample(t_ns, s.pos_ned_m)
            errs = self.fixes.slot_errors_m(myaw, self.offsets)
            keep = self.faults.keep  # keep-clear zones of the vehicles out of the formation (faults.keepclear)
            est = self.nav.position(s.pos_ned_m) if self.faults else None  # what each vehicle believes
            keep.update(est)
            # As SITL: live followers only (a follower leaving on a fix loss no longer counts).
            live = [i for i in range(self.nf) if i + 1 not in self.faults.out and not keep.departing(i)]
            is_settled = bool(errs[live].max() <= tol) if live else True
            # The guidance clock as a product, not ns_to_s: the quotient moves every headless
            # flight in the 4th decimal (core.units.S_PER_NS).
            out = guidance.step((t_ns - t0_ns) * S_PER_NS, dt_s, m_est[None], np.array([is_settled]))
            vel_cmd, yaw_cmd = out.vel_cmd_ned_mps[0], float(out.yaw_cmd_rad[0])
            self.metrics.track(mpos, out.ref_pos_ned_m[0])
            hi = int(out.hover_index[0])
            if out.hover_ended[0]:
                self.phase_log("hover_end", hover_index=hi - 1)
            if out.hover_started[0]:
                self.phase_log("hover_start", hover_index=hi)
            if out.phase[0] == Phase.HOVER and is_settled and settled_logged != hi:
                settled_logged = hi
                self.phase_log("hover_settled", hover_index=hi)
            if out.finished[0]:
                self.phase = -1
                self.phase_log("cruise_end")
                return True
            self.phase = int(out.phase[0])

            # Master: guidance command (kept clear of the zones), then its broadcast (state now +
            # the command it flies).
            vel_cmd = keep.velocity(0, m_est, vel_cmd)
            self.ctl.set_velocity(0, vel_cmd, yaw_cmd)
            if self.flog is not None:
                self.flog.setpoint(t_ns, 0, vel_cmd, yaw_rad=yaw_cmd, mode="velocity",
                                   yaw_rate_radps=float(out.yaw_rate_cmd_radps[0]))
                self.flog.policy(t_ns, 0, vel_cmd, obs_age_s=0.0, belief_norm=None, compute_cycles=self.cycles)
            self.channel.deliver(t_ns)
            if t_ns >= next_bcast_ns:
                self.broadcast(s, vel_cmd, t_ns, guidance)
                next_bcast_ns += bcast_period_ns

            # Followers.
            actions, yaws = self.follower_actions(s, vel_cmd, yaw_cmd, prev_action, hold_pos)
            # The policy's next previous action is its own, whatever the keep-clear rules, the
            # escape or the link fallback fly instead (`FollowerView.prev_action_ned_mps`).
            own_actions = actions
            holds: dict[int, NDArray[np.float64]] = {}
            fb_est = est
            if self.kind == "learned" and self.faults.fallbacks:
                fb_est = est if est is not None else self.nav.position(s.pos_ned_m)
                holds = self.faults.link_fallback(t_ns, self.channel.latest, fb_est)
            for i in range(self.nf):
                keep.check_fix(i)  # each follower's controller looks at its fix type
            if keep.zones or holds or self.guard is not None or any(keep.departing(i) for i in range(self.nf)):
                actions = actions.copy()  # the commands flown differ from the policy's
            guard = self.guard if self.kind != "hover" else None
            if guard is not None:  # what the ground station knows of every vehicle
                guard.see(est if est is not None else self.nav.position(s.pos_ned_m), self.nav.velocity(s.vel_ned_mps))
            for i in range(self.nf):
                k = i + 1
                if k in self.faults.out:
                    continue
                if est is not None and keep.departing(i):  # GPS fix lost: fly out before PX4 lands it
                    latest = self.channel.latest[i]
                    age_s = math.inf if latest is None else (t_ns - latest.t_sent_ns) * S_PER_NS
                    v = actions[i] = keep.velocity(k, est[k], keep.escape(i, latest, age_s, est[k]))
                    self.ctl.set_velocity(k, v, float(s.rpy_rad[k, 2]))
                    if self.flog is not None:
                        self.flog.setpoint(t_ns, k, v, yaw_rad=float(s.rpy_rad[k, 2]), mode="velocity")
                    continue
                if i in holds:  # no broadcast for swarm.link_timeout_s: fly to the plan's slot
                    actions[i] = holds[i]
                if est is not None:
                    if self.kind == "hover":
                        hold_pos[i] = keep.position(k, hold_pos[i])
                    else:
                        actions[i] = keep.velocity(k, est[k], actions[i])
                if i in holds:  # and clear of the others, zone or none
                    assert fb_est is not None
                    actions[i] = keep.neighbours(k, fb_est[k], actions[i], fb_est)
                    if guard is not None:
                        actions[i] = guard.limit(k, t_ns, actions[i])
                    self.ctl.set_velocity(k, actions[i], float(s.rpy_rad[k, 2]))
                    if self.flog is not None:
                        self.flog.setpoint(t_ns, k, actions[i], yaw_rad=float(s.rpy_rad[k, 2]), mode="velocity")
                    continue
                if guard is not None:
                    actions[i] = guard.limit(k, t_ns, actions[i])
                if self.kind == "hover":
                    self.ctl.set_position(k, hold_pos[i])
                else:
                    self.ctl.set_velocity(k, actions[i], yaws[i])
                if self.flog is not None:
                    if self.kind == "hover":
                        self.flog.setpoint(t_ns, k, None, pos_ned_m=hold_pos[i], mode="position")
                    else:
                        self.flog.setpoint(t_ns, k, actions[i], yaw_rad=yaws[i], mode="velocity")
                    latest = self.channel.latest[i]
                    age = None if latest is None else (t_ns - latest.t_sent_ns) * S_PER_NS
                    self.flog.policy(t_ns, k, actions[i], obs_age_s=age,
                                     belief_norm=self._belief_norm(i), compute_cycles=self.cycles)
            prev_action = own_actions
            self.advance_control_period()

    def _belief_norm(self, i: int) -> float | None:
        fn = getattr(self.policy, "belief_norm", None)
        if callable(fn):
            try:
                return float(fn(i))
            except (TypeError, ValueError, IndexError):
                return None
        return None

    def broadcast(self, s: SwarmState, vel_cmd: NDArray[np.float64], t_ns: int,
                  guidance: MasterGuidance | None = None, phase: int | None = None) -> None:
        # The master broadcasts what it believes of itself (its estimate), as in SITL.
        path_s_m, path_speed_mps, hover_index, hover_elapsed_s = plan_fields(guidance)
        msg = MasterBroadcast(
            t_sent_ns=t_ns, pos_ned_m=_t3(self.nav.position(s.pos_ned_m[0:1])[0]),
            vel_ned_mps=_t3(self.nav.velocity(s.vel_ned_mps[0:1])[0]),
            yaw_rad=float(s.rpy_rad[0, 2]), vel_cmd_ned_mps=_t3(vel_cmd), phase=int(self.phase if phase is None else phase),
            path_s_m=path_s_m, path_speed_mps=path_speed_mps, hover_index=hover_index,
            hover_elapsed_s=hover_elapsed_s,
        )
        dist = np.linalg.norm(s.pos_ned_m[1:] - s.pos_ned_m[0], axis=1)
        pk = self.channel.send(msg, dist)
        if self.flog is not None:
            log_packets(self.flog, t_ns, pk)

    def follower_actions(self, s: SwarmState, vel_cmd: NDArray[np.float64], yaw_cmd: float,
                         prev_action: NDArray[np.float64], hold_pos: NDArray[np.float64]
                         ) -> tuple[NDArray[np.float64], list[float | None]]:
        nf = self.nf
        if self.kind == "hover":
            return np.zeros((nf, 3)), [None] * nf
        if self.kind in ("expert", "expert-telemetry"):
            mpos, fpos = s.pos_ned_m[0], s.pos_ned_m[1:]
            if self.kind == "expert-telemetry":
                est = self.nav.position(s.pos_ned_m)
                mpos, fpos = est[0], est[1:]
            w = _yaw_rate(s.rpy_rad[0], s.rates_frd_radps[0])
            act = expert_follower_velocity(mpos[None], np.array([float(s.rpy_rad[0, 2])]), np.array([w]),
                                           vel_cmd[None], fpos[None], self.offsets)[0]
            return act, [yaw_cmd] * nf
        gps = self.nav.position(s.pos_ned_m)[1:]
        vel = self.nav.velocity(s.vel_ned_mps)[1:]
        views = []
        yaws: list[float | None] = []
        for i in range(nf):
            latest = self.channel.latest[i]
            age = math.inf if latest is None else (s.t_ns - latest.t_sent_ns) * S_PER_NS
            views.append(FollowerView(
                t_ns=s.t_ns, follower_index=i, pos_ned_m=_t3(gps[i]), vel_ned_mps=_t3(vel[i]),
                yaw_rad=float(s.rpy_rad[i + 1, 2]), slot_offset_frd_m=_t3(self.offsets[i]),
                last_broadcast=latest, broadcast_age_s=age, prev_action_ned_mps=_t3(prev_action[i]),
                cruise_start_ns=self.cruise_start_ns,
            ))
            yaws.append(None if latest is None else latest.yaw_rad)
        act = np.asarray(self.policy.act(views), dtype=np.float64)
        if act.shape != (nf, 3) or not np.all(np.isfinite(act)):
            raise ValueError(f"follower policy returned {act.shape} (finite: {np.isfinite(act).all()}), "
                             f"expected ({nf}, 3) finite velocities")
        return act, yaws


def run_headless(mission: Mission, *, follower_policy: str | FollowerPolicyLike = "expert", seed: int = 0,
                 log: Any = None, max_sim_s: float | None = None, workers: int = 1) -> HeadlessResult:
    """Fly one whole trial of `mission` on JSBSim in this process; see the module docstring.

    `log`: a `fieldbci.telemetry.FlightLog` (or None); the caller closes it.
    `max_sim_s`: stop the trial at this sim time (the result says it did not complete).
    `workers`: > 1 splits the JSBSim vehicles over that many worker processes (the same
    flight, bit for bit; faster only with a free core per worker). CPU time then counts
    this process only.
    """
    trial = _Trial(mission, follower_policy, seed, log, max_sim_s, workers)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        completed = trial.run()
    except _SimTimeUp:
        trial.event(None, "timeout", f"max_sim_s={max_sim_s} reached", "warning")
        completed = False
    finally:
        if isinstance(trial.swarm, ParallelJSBSimSwarm):
            trial.swarm.close()
    return trial.metrics.result(
        policy=trial.policy_name, seed=seed, completed=completed, sim_s=ns_to_s(trial.swarm.t_ns),
        wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, channel=trial.channel,
    )
