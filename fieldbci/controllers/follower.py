"""A follower's mission controller: assemble, then fly its policy at CONTROL_HZ offboard.

Each control step it builds a `FollowerView` from its own MAVSDK telemetry (position and
velocity with the vehicle's GPS noise) and the newest broadcast the radio delivered, never
from ground truth, steps its policy and sends an offboard velocity setpoint. If the policy
fails, or the vehicle goes silent or fails safe, the controller raises `VehicleFailure`;
the trial records it and the others fly on. Every command is kept out of the keep-clear zones
of vehicles out of the formation, and on a GPS fix loss the follower flies out of the
formation before PX4's position failsafe lands it (`fieldbci.faults.keepclear`).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np

from fieldbci.controllers.clock import Ticker
from fieldbci.controllers.fleet import Fleet
from fieldbci.controllers.flight import VehicleFailure, assemble, check_link, wall_bound_s
from fieldbci.controllers.policies import ExpertPolicy, FollowerPolicy, expert_velocity
from fieldbci.controllers.vehicle import VehicleLink
from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.core.records import FollowerView
from fieldbci.core.units import ns_to_s
from fieldbci.faults.fallback import SlotHoldFallback
from fieldbci.faults.keepclear import Departure, mission_escape_offsets_frd_m
from fieldbci.mission.assembly import AssemblyPlan
from fieldbci.mission.predict import FlightPlan
from fieldbci.radio.compute import compute_cycles

log = logging.getLogger(__name__)

MAX_ACTION_MPS = 15.0
FIX_3D = 3  # mavsdk FixType.FIX_3D: PX4's EKF is aided by GPS from a 3D fix up


def fix_ok(fix_type: int) -> bool:
    """A usable GPS fix (a vehicle that has not reported one yet counts as fine)."""
    return fix_type < 0 or fix_type >= FIX_3D


class FollowerController:
    """Flies vehicle k = follower_index + 1 with `policy` (a per-follower copy, or the expert)."""

    def __init__(self, fleet: Fleet, plan: AssemblyPlan, k: int, policy: FollowerPolicy | ExpertPolicy) -> None:
        if not 1 <= k < fleet.n_vehicles:
            raise ValueError(f"follower vehicle index {k} out of range")
        self.fleet = fleet
        self.plan = plan
        self.k = k
        self.link: VehicleLink = fleet.links[k]
        self.policy = policy
        # A policy whose observation uses the flight plan gets this trial's mission.
        bind = getattr(policy, "bind_mission", None)
        if callable(bind):
            bind(fleet.mission)
        self.offset_frd_m = fleet.offsets_frd_m[k - 1]
        self.prev_action: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.cruise_start_ns: int | None = None  # set at the policy's first step
        self.latency_s: list[float] = []
        self.cycles = float(compute_cycles(fleet.mission.compute.sample_bits,
                                           fleet.mission.compute.workload_cycles_per_bit))
        # swarm.link_timeout_s: fly to the flight plan's slot without broadcasts (not for the expert,
        # which reads the master's truth or telemetry, never the radio).
        timeout_s = fleet.mission.swarm.link_timeout_s
        self.fallback = (SlotHoldFallback(timeout_s, self.offset_frd_m, FlightPlan.from_mission(fleet.mission))
                         if timeout_s is not None and not isinstance(policy, ExpertPolicy) else None)
        # A GPS fix loss: fly to the escape slot before PX4's position failsafe lands it.
        self.departure = Departure(mission_escape_offsets_frd_m(fleet.mission)[k - 1])

    async def run(self) -> None:
        fleet = self.fleet
        await assemble(fleet, self.link, self.plan)
        ticker, t = await self._hold_slot_until_cruise()
        await self._fly_policy(ticker, t)

    async def _hold_slot_until_cruise(self) -> tuple[Ticker, int]:
        """Hold the slot each control step until the master starts the cruise; returns the
        ticker and the step at which the cruise was seen started (the policy's first step).

        The flags the master sets are read right after each tick, before this step's first
        await: in lockstep every run then sees them at the same sim time.
        """
        fleet, link = self.fleet, self.link
        slot = self.plan.slot(self.k)
        ticker = fleet.ticker(CONTROL_DT_NS)
        async with asyncio.timeout(wall_bound_s(fleet, fleet.timeouts.assemble_sim_s + 10.0)):
            while True:
                t = await ticker.tick()
                if fleet.cruise_started.is_set():
                    return ticker, t
                check_link(fleet, link, offboard=True)
                await link.set_position_ned(slot, self.plan.yaw0_rad)
                fleet.log.setpoint(t, self.k, (0.0, 0.0, 0.0), yaw_rad=self.plan.yaw0_rad, pos_ned_m=slot,
                                   mode="position")
                fleet.log.telemetry(t, self.k, link.tel.as_fields())

    def _view(self, t_ns: int) -> FollowerView:
        tel = self.link.tel
        assert tel.pos_ned_m is not None
        b = self.fleet.radio.newest(self.k - 1, t_ns)
        age = math.inf if b is None else ns_to_s(t_ns - b.t_sent_ns)
        return FollowerView(
            t_ns=t_ns,
            follower_index=self.k - 1,
            pos_ned_m=tel.pos_ned_m,
            vel_ned_mps=tel.vel_ned_mps,
            yaw_rad=tel.yaw_rad,
            slot_offset_frd_m=(float(self.offset_frd_m[0]), float(self.offset_frd_m[1]), float(self.offset_frd_m[2])),
            last_broadcast=b,
            broadcast_age_s=age,
            prev_action_ned_mps=self.prev_action,
            cruise_start_ns=self.cruise_start_ns,
        )

    def _act(self, view: FollowerView) -> tuple[np.ndarray, float, float]:
        """(action (3,), yaw setpoint, belief norm) from the policy."""
        if isinstance(self.policy, ExpertPolicy):
            return self._act_expert(self.policy, view)
        t0 = time.perf_counter()
        try:
            out = np.asarray(self.policy.act([view]), dtype=np.float64)
        except Exception as exc:  # any policy bug takes this follower out, not the trial
            raise VehicleFailure("policy_failed", f"policy raised {type(exc).__name__}: {exc}") from exc
        self.latency_s.append(time.perf_counter() - t0)
        if out.shape != (1, 3) or not np.all(np.isfinite(out)):
            raise VehicleFailure("policy_failed", f"policy returned {out.shape} / non-finite action")
        yaw = view.last_broadcast.yaw_rad if view.last_broadcast is not None else view.yaw_rad
        # A recurrent LearnedPolicy keeps the norm of each follower's belief (one here).
        norms = np.asarray(getattr(self.policy, "last_belief_norm", 0.0), dtype=np.float64).ravel()
        belief = float(norms[0]) if norms.size else 0.0
        return out[0], yaw, belief

    def _act_expert(self, expert: ExpertPolicy, view: FollowerView) -> tuple[np.ndarray, float, float]:
        fleet = self.fleet
        cmd = fleet.master_cmd
        truth = fleet.truth
        if expert.source == "truth" and truth is not None and (pos := truth.true_positions_ned_m()) is not None:
            m_pos = (float(pos[0, 0]), float(pos[0, 1]), float(pos[0, 2]))
            own = (float(pos[self.k, 0]), float(pos[self.k, 1]), float(pos[self.k, 2]))
            m_yaw = truth.true_yaw_rad(0)
        else:
            m = fleet.links[0].tel
            if m.pos_ned_m is None:
                return np.zeros(3), view.yaw_rad, 0.0
            m_pos, own, m_yaw = m.pos_ned_m, view.pos_ned_m, m.yaw_rad
        v = expert_velocity(m_pos, m_yaw, cmd.yaw_rate_cmd_radps, cmd.vel_cmd_ned_mps, own, self.offset_frd_m)
        return v, m_yaw, 0.0

    async def _hold_without_link(self, view: FollowerView, t: int) -> bool:
        """The link fallback's step; True when it flies this step (toward the plan's slot)."""
        assert self.fallback is not None and view.pos_ned_m is not None
        go_ns = view.cruise_start_ns
        since_go_s = None if go_ns is None or t < go_ns else ns_to_s(t - go_ns)
        # The others' velocities only where the fallback flies (its departure cue in a hover).
        others = (self.fleet.other_followers_velocities(self.k) if view.broadcast_age_s > self.fallback.timeout_s
                  else None)
        step = self.fallback.step(view.broadcast_age_s, view.last_broadcast, np.asarray(view.pos_ned_m), since_go_s,
                                  others)
        if step.event is not None:
            self.fleet.log.event(t, self.k, step.event, step.message, "warning" if step.event == "link_timeout" else "info")
        if step.vel_ned_mps is None:
            return False
        v = step.vel_ned_mps
        vel = self.fleet.keep_clear_velocity(self.k, view.pos_ned_m, (float(v[0]), float(v[1]), float(v[2])))
        vel = self.fleet.keep_clear_neighbours(self.k, view.pos_ned_m, vel)  # and clear of the others
        vel = self.fleet.collision_prevention(self.k, t, view.pos_ned_m, vel)
        await self.link.call("fallback setpoint", self.link.set_velocity_ned(vel, view.yaw_rad),
                             self.fleet.timeouts.command_s)
        self.fleet.log.setpoint(t, self.k, vel, yaw_rad=view.yaw_rad, mode="velocity")
        self.fleet.log.telemetry(t, self.k, self.link.tel.as_fields())
        return True

    async def _fly_policy(self, ticker: Ticker, t: int) -> None:
        """The policy each control step from step `t` until the master's cruise is done."""
        fleet, link = self.fleet, self.link
        self.cruise_start_ns = t  # the go, as every view tells the policy
        while not fleet.cruise_done.is_set():
            check_link(fleet, link, offboard=True)
            if await self._depart(t):
                t = await ticker.tick()
                continue
            view = self._view(t)
            # The policy steps even while the link fallback flies, as headless: its belief keeps
            # up with the observations, and it rejoins with its own previous action.
            action, yaw, belief = self._act(view)
            speed = float(np.linalg.norm(action))
            if speed > MAX_ACTION_MPS:
                action = action * (MAX_ACTION_MPS / speed)
            own = (float(action[0]), float(action[1]), float(action[2]))
            if self.fallback is not None and await self._hold_without_link(view, t):
                self.prev_action = own
                t = await ticker.tick()
                continue
            assert view.pos_ned_m is not None
            vel = fleet.keep_clear_velocity(self.k, view.pos_ned_m, own)
            vel = fleet.collision_prevention(self.k, t, view.pos_ned_m, vel)
            await link.call("velocity setpoint", link.set_velocity_ned(vel, yaw), fleet.timeouts.command_s)
            self.prev_action = own  # the policy's own action, not the keep-clear push (`FollowerView`)
            age = view.broadcast_age_s if math.isfinite(view.broadcast_age_s) else None  # none yet
            fleet.log.setpoint(t, self.k, vel, yaw_rad=yaw, mode="velocity")
            fleet.log.policy(t, self.k, vel, obs_age_s=age, belief_norm=belief, compute_cycles=self.cycles)
            fleet.log.telemetry(t, self.k, link.tel.as_fields())
            t = await ticker.tick()

    async def _depart(self, t: int) -> bool:
        """Rule 1 of `faults.keepclear`: on a GPS fix loss, fly to the escape slot (the expert law on
        the newest broadcast) until PX4's failsafe takes the vehicle; True when it did this step."""
        fleet, link = self.fleet, self.link
        ev = self.departure.step(fix_ok(link.tel.gps_fix_type))
        if ev is not None:
            fleet.leave(self.k, ev, self.departure.message(ev))
        if not self.departure.active or link.tel.pos_ned_m is None:
            return False
        b = fleet.radio.newest(self.k - 1, t)
        age = math.inf if b is None else ns_to_s(t - b.t_sent_ns)
        v = self.departure.velocity(b, age, np.array(link.tel.pos_ned_m))
        vel = fleet.keep_clear_velocity(self.k, link.tel.pos_ned_m, (float(v[0]), float(v[1]), float(v[2])))
        yaw = link.tel.yaw_rad
        await link.call("escape setpoint", link.set_velocity_ned(vel, yaw), fleet.timeouts.command_s)
        fleet.log.setpoint(t, self.k, vel, yaw_rad=yaw, mode="velocity")
        fleet.log.telemetry(t, self.k, link.tel.as_fields())
        return True
