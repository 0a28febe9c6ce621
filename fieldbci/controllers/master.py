"""The master's mission controller: assemble, fly the spiral offboard, hover, broadcast.

After the layered assembly (flight.assemble) it holds the spiral's start point until the
formation has settled, then flies `MasterGuidance` at CONTROL_HZ of sim time with offboard
velocity setpoints. It judges "settled" from the followers' telemetry only
(averaged raw GPS fixes: a GCS filters the GPS noise before trusting a distance).
A second task broadcasts the master's state and commanded action on the radio at
`radio.broadcast_hz`.
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from fieldbci.controllers.fleet import Fleet
from fieldbci.controllers.flight import assemble, check_link, wall_bound_s
from fieldbci.controllers.vehicle import VehicleLink
from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.core.records import MasterBroadcast
from fieldbci.core.units import ns_to_s, period_ns, s_to_ns
from fieldbci.mission.assembly import AssemblyPlan
from fieldbci.mission.guidance import MasterGuidance, Phase, plan_fields
from fieldbci.radio.compute import compute_cycles

log = logging.getLogger(__name__)



class SettleMonitor:
    """Whether every live follower is within settle tolerance of its slot, from telemetry.

    Distances come from `Fleet.follower_slot_errors_m` (averaged raw GPS fixes), so a
    single noisy fix neither settles nor unsettles the formation.
    """

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.tol_m = fleet.mission.path.settle_tolerance_m
        self.last_errors_m: dict[int, float] = {}

    def update(self, dt_s: float = 0.0) -> bool:
        ks, err = self.fleet.follower_slot_errors_m()
        self.last_errors_m = {k: float(e) for k, e in zip(ks, err, strict=True)}
        live = self.fleet.live_followers()
        # A follower without telemetry is not settled; a failed one no longer counts.
        return set(live) <= set(ks) and all(self.last_errors_m[k] <= self.tol_m for k in live)


class MasterController:
    """Flies vehicle 0. `run()` returns when the spiral is done (landing is the trial's)."""

    def __init__(self, fleet: Fleet, plan: AssemblyPlan) -> None:
        self.fleet = fleet
        self.link: VehicleLink = fleet.links[0]
        self.plan = plan
        self.settle = SettleMonitor(fleet)
        self.cycles = float(compute_cycles(fleet.mission.compute.sample_bits,
                                           fleet.mission.compute.workload_cycles_per_bit))

    async def run(self) -> None:
        fleet = self.fleet
        async with asyncio.TaskGroup() as tg:
            tasks: list[asyncio.Task[None]] = []

            def start_broadcasting() -> None:
                # From the descent to the slots on, as the headless runner's master: the followers
                # then hear it for the seconds of the approach and the settle, and start the cruise
                # with its state fresh. Started after the slot barrier instead, the first broadcast
                # went out with the cruise (the settle is over by then), and a follower on a poor
                # link flew its first seconds of cruise blind (spiral_8 family seed 63873, mission
                # 001: vehicle 5 heard none of 123 broadcasts, flew off and hit the geofence).
                task = tg.create_task(self._broadcast_loop())
                if fleet.lockstep is not None:  # before the world can move: it acts on sim time too
                    fleet.lockstep.join(task)
                tasks.append(task)

            await assemble(fleet, self.link, self.plan, on_transit_done=start_broadcasting)
            await self._hold_until_settled()
            await self._cruise()
            for task in tasks:
                task.cancel()

    async def _hold_until_settled(self) -> None:
        fleet, link = self.fleet, self.link
        start = self.plan.slot(0)
        ticker = fleet.ticker(CONTROL_DT_NS)
        timeout_s = fleet.timeouts.assemble_sim_s
        t_end = fleet.now_ns() + s_to_ns(timeout_s)
        async with asyncio.timeout(wall_bound_s(fleet, timeout_s)):
            while True:
                t = await ticker.tick()
                check_link(fleet, link, offboard=True)
                await link.set_position_ned(start, self.plan.yaw0_rad)
                fleet.log.setpoint(t, 0, (0.0, 0.0, 0.0), yaw_rad=self.plan.yaw0_rad, pos_ned_m=start,
                                   mode="position")
                fleet.log.telemetry(t, 0, link.tel.as_fields())
                if self.settle.update(ns_to_s(CONTROL_DT_NS)):
                    return
                if t >= t_end:
                    fleet.log.event(t, None, "warning", f"formation not settled at the start after {timeout_s:g} s",
                                    "warning")
                    return

    async def _cruise(self) -> None:
        fleet, link = self.fleet, self.link
        guidance = MasterGuidance(fleet.mission, 1)
        ticker = fleet.ticker(CONTROL_DT_NS)
        t0 = fleet.now_ns()
        fleet.log.mission(t0, "cruise_start")
        fleet.master_cmd.cruising = True
        fleet.cruise_started.set()
        prev_t = t0
        hover_settled_logged = False
        # Guidance needs at most: the path at cruise speed, every hover with its settle
        # timeout, and slack for the speed ramps.
        path = fleet.mission.path
        budget_s = (fleet.mission.spiral.length_m / path.cruise_speed_mps * 2.0 + 30.0
                    + sum(h.hover_s + path.settle_timeout_s for h in path.hover_points))
        async with asyncio.timeout(wall_bound_s(fleet, budget_s)):
            while True:
                t = await ticker.tick()
                if fleet.lockstep is not None and t - t0 > s_to_ns(budget_s):
                    raise TimeoutError(f"cruise not done within its budget of {budget_s:.0f} s (sim)")
                # Guidance advances by the sim time that really passed: a late tick (busy
                # loop) must not slow the carrot down.
                dt_s = ns_to_s(t - prev_t)
                prev_t = t
                check_link(fleet, link, offboard=True)
                pos = link.tel.pos_ned_m
                assert pos is not None
                settled = self.settle.update(dt_s)
                out = guidance.step(ns_to_s(t), dt_s, np.array([pos]), np.array([settled]))
                vel = tuple(float(v) for v in out.vel_cmd_ned_mps[0])
                vel = fleet.keep_clear_velocity(0, pos, vel)  # type: ignore[arg-type]  # zones of vehicles out
                yaw = float(out.yaw_cmd_rad[0])
                yaw_rate = float(out.yaw_rate_cmd_radps[0])
                cmd = fleet.master_cmd
                cmd.t_ns, cmd.vel_cmd_ned_mps, cmd.yaw_cmd_rad = t, vel, yaw  # type: ignore[assignment]
                cmd.yaw_rate_cmd_radps, cmd.phase, cmd.hover_index = yaw_rate, int(out.phase[0]), int(out.hover_index[0])
                cmd.path_s_m, cmd.path_speed_mps, _, cmd.hover_elapsed_s = plan_fields(guidance)
                await link.set_velocity_ned(vel, yaw)  # type: ignore[arg-type]
                fleet.log.setpoint(t, 0, vel, yaw_rad=yaw, mode="velocity", yaw_rate_radps=yaw_rate)
                fleet.log.policy(t, 0, vel, obs_age_s=0.0, belief_norm=0.0, compute_cycles=self.cycles)
                fleet.log.telemetry(t, 0, link.tel.as_fields())
                hi = int(out.hover_index[0])
                if out.hover_started[0]:
                    hover_settled_logged = False
                    fleet.log.mission(t, "hover_start", hover_index=hi)
                if out.phase[0] == Phase.HOVER and settled and not hover_settled_logged:
                    hover_settled_logged = True
                    fleet.log.mission(t, "hover_settled", hover_index=hi)
                if out.hover_ended[0]:
                    fleet.log.mission(t, "hover_end", hover_index=hi - 1)
                fleet.progress.stage = "cruise"
                fleet.progress.phase = Phase(int(out.phase[0])).name.lower()
                fleet.progress.hover_index = hi
                if out.finished[0]:
                    break
        fleet.log.mission(fleet.now_ns(), "cruise_end")
        fleet.master_cmd.cruising = False
        fleet.finish_collision_prevention()
        fleet.cruise_done.set()

    async def _broadcast_loop(self) -> None:
        """Put the master's state and command on the radio at broadcast_hz (sim time)."""
        fleet, tel = self.fleet, self.link.tel
        broadcast_ns = period_ns(fleet.mission.radio.broadcast_hz)
        ticker = fleet.ticker(broadcast_ns)
        while True:
            t = await ticker.tick()
            if tel.pos_ned_m is None:
                continue
            cmd = fleet.master_cmd
            msg = MasterBroadcast(
                t_sent_ns=t,
                pos_ned_m=tel.pos_ned_m,
                vel_ned_mps=tel.vel_ned_mps,
                yaw_rad=tel.yaw_rad if not math.isnan(tel.yaw_rad) else 0.0,
                vel_cmd_ned_mps=cmd.vel_cmd_ned_mps,
                phase=cmd.phase,
                # Outside the cruise there is no plan point: followers guess in a straight line.
                path_s_m=cmd.path_s_m if cmd.cruising else math.nan,
                path_speed_mps=cmd.path_speed_mps,
                hover_index=cmd.hover_index if cmd.cruising else -1,
                hover_elapsed_s=cmd.hover_elapsed_s if cmd.cruising else 0.0,
            )
            fleet.radio.broadcast(t, msg)
