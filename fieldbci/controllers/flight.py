"""Stages every vehicle flies the same way: preflight, arm, takeoff, layered assembly, land.

Each function is one PX4-style step through MAVSDK, bounded by a timeout, logging what it
did on /events and /uav{k}/setpoint. Sim-time limits are turned into wall-clock bounds with
the clock's speed factor (plus a margin: MAVSDK and the network run on the wall clock).
In lockstep the sim-time limits are judged in sim time and the wall bounds only guard
against a hang (the world may run far slower than asked on a busy machine, never faster).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable

from mavsdk.plugins.telemetry import FlightMode

from fieldbci.controllers.fleet import Fleet
from fieldbci.controllers.vehicle import TelemetrySnapshot, VehicleLink
from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.core.units import s_to_ns
from fieldbci.mission.assembly import AssemblyPlan

log = logging.getLogger(__name__)

ARRIVE_TOL_M = 0.6  # a position stage is reached when telemetry is this close (GPS noise ~0.3 m)
WALL_MARGIN_S = 5.0
# Lockstep: wall bounds assume the world keeps at least this speed (they only catch a hang).
LOCKSTEP_GUARD_SPEED = 0.2


class VehicleFailure(Exception):
    """The vehicle left the trial: `kind` is the /events kind (vehicle_lost, failsafe, ...)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message


def wall_bound_s(fleet: Fleet, sim_s: float) -> float:
    """Wall-clock bound for something that takes at most `sim_s` of sim time."""
    if fleet.lockstep is not None:
        return sim_s / LOCKSTEP_GUARD_SPEED + WALL_MARGIN_S
    return sim_s / max(fleet.clock.speed, 1e-3) + WALL_MARGIN_S


def link_silent(fleet: Fleet, link: VehicleLink) -> bool:
    """No position telemetry for `link_loss_s` of wall time; in lockstep: its telemetry is
    stale (the world went on and the vehicle's telemetry did not follow, see controllers.lockstep)."""
    lock = fleet.lockstep
    return lock.is_stale(link.k) if lock is not None else link.tel.age_s() > fleet.timeouts.link_loss_s


def link_lost(fleet: Fleet, link: VehicleLink) -> bool:
    """Silent, or MAVSDK says disconnected (3 s of wall time without a heartbeat). In lockstep
    only silence counts: a busy machine can delay wall-time heartbeats while the world, and
    the vehicle's telemetry with it, is simply slower."""
    return link_silent(fleet, link) or (fleet.lockstep is None and not link.tel.connected)


def check_link(fleet: Fleet, link: VehicleLink, *, offboard: bool) -> None:
    """Raise VehicleFailure if the world wrecked the vehicle, it went silent, or it left
    offboard on its own.

    Silent: no position for `link_loss_s` of wall time; in lockstep, its telemetry stale
    (the world went on and the vehicle's did not follow within the lockstep's wall bound).
    """
    tel = link.tel
    wreck = fleet.wrecks.get(link.k)
    if wreck is not None:  # what the headless runner records for the same crash
        raise VehicleFailure("crashed", wreck)
    if link_lost(fleet, link):
        lock = fleet.lockstep
        how = (f"telemetry stale: none for {lock.stale_wall_s:g} s (wall) while the world went on"
               if lock is not None and lock.is_stale(link.k) else f"no telemetry for {tel.age_s():.1f} s (wall)")
        raise VehicleFailure("vehicle_lost", f"{how}, connected={tel.connected}")
    if offboard and tel.flight_mode != FlightMode.OFFBOARD:
        raise VehicleFailure("failsafe", f"vehicle left offboard: flight mode {tel.flight_mode}")


async def wait_tel(fleet: Fleet, link: VehicleLink, predicate: Callable[[TelemetrySnapshot], bool], what: str,
                   *, wall_s: float, sim_s: float) -> None:
    """Wait until `predicate` holds on the vehicle's telemetry: within `wall_s` of wall time,
    or in lockstep within `sim_s` of sim time (checked each control step), then TimeoutError.
    In lockstep a vehicle whose telemetry went stale raises VehicleFailure at once: its
    telemetry will not change, and the world would run the whole `sim_s` for nothing."""
    lock = fleet.lockstep
    if lock is None:
        await link.wait_for(predicate, wall_s, what)
        return
    deadline_ns = fleet.now_ns() + s_to_ns(sim_s)
    try:
        async with asyncio.timeout(wall_bound_s(fleet, sim_s)):
            while not predicate(link.tel):
                if lock.is_stale(link.k):
                    raise VehicleFailure("vehicle_lost", f"telemetry stale while waiting for {what}")
                now = fleet.now_ns()
                if now >= deadline_ns:
                    raise TimeoutError
                await lock.wait_until(now + CONTROL_DT_NS)
    except TimeoutError:
        raise TimeoutError(f"vehicle {link.k}: {what} not within {sim_s:g} s (sim)") from None


async def preflight_and_takeoff(fleet: Fleet, link: VehicleLink, plan: AssemblyPlan) -> None:
    """Wait for health, arm, take off to the vehicle's layer; returns once there (or raises)."""
    k, to = link.k, fleet.timeouts
    assert link.action is not None
    await wait_tel(fleet, link, lambda t: t.health_all_ok and t.pos_ned_m is not None,
                   "health ok (gyro, accel, mag, position, home)", wall_s=to.health_s, sim_s=to.health_s)
    alt_m = plan.takeoff_alt_m(k)
    await link.call("set takeoff altitude", link.action.set_takeoff_altitude(alt_m), to.command_s)
    await link.call("arm", link.action.arm(), to.command_s)
    fleet.log.event(fleet.now_ns(), k, "arm", "armed")
    await link.call("takeoff", link.action.takeoff(), to.command_s)
    if k == 0:
        fleet.log.mission(fleet.now_ns(), "takeoff")
        fleet.progress.stage = "takeoff"
    fleet.log.event(fleet.now_ns(), k, "takeoff", f"takeoff to {alt_m:.1f} m")
    target_down = float(plan.layer_down_m[k])
    await wait_tel(
        fleet, link, lambda t: t.pos_ned_m is not None and abs(t.pos_ned_m[2] - target_down) < ARRIVE_TOL_M,
        f"takeoff to {alt_m:.1f} m", wall_s=wall_bound_s(fleet, to.takeoff_sim_s), sim_s=to.takeoff_sim_s,
    )


async def start_offboard(fleet: Fleet, link: VehicleLink, pos_ned_m: tuple[float, float, float],
                         yaw_rad: float) -> None:
    """PX4 rule: a setpoint first, then OFFBOARD; returns when the heartbeat shows it."""
    assert link.offboard is not None
    await link.call("offboard setpoint", link.set_position_ned(pos_ned_m, yaw_rad), fleet.timeouts.command_s)
    await link.call("offboard start", link.start_offboard(), fleet.timeouts.command_s)
    # Wall time, the world held: the mode shows in the heartbeat the vehicle sends at once.
    await link.wait_for(lambda t: t.flight_mode == FlightMode.OFFBOARD, fleet.timeouts.command_s, "OFFBOARD mode")
    fleet.log.event(fleet.now_ns(), link.k, "mode", "offboard")


async def fly_to(fleet: Fleet, link: VehicleLink, pos_ned_m: tuple[float, float, float],
                 yaw_rad: float, timeout_sim_s: float) -> bool:
    """Offboard position setpoint each control step until within ARRIVE_TOL_M; False on timeout."""
    ticker = fleet.ticker(CONTROL_DT_NS)
    deadline_ns = fleet.now_ns() + s_to_ns(timeout_sim_s)
    async with asyncio.timeout(wall_bound_s(fleet, timeout_sim_s)):
        while True:
            t = await ticker.tick()
            check_link(fleet, link, offboard=True)
            await link.set_position_ned(pos_ned_m, yaw_rad)
            fleet.log.setpoint(t, link.k, (0.0, 0.0, 0.0), yaw_rad=yaw_rad, pos_ned_m=pos_ned_m, mode="position")
            fleet.log.telemetry(t, link.k, link.tel.as_fields())
            p = link.tel.pos_ned_m
            if p is not None and math.dist(p, pos_ned_m) < ARRIVE_TOL_M:
                return True
            if t >= deadline_ns:
                return False


async def assemble(fleet: Fleet, link: VehicleLink, plan: AssemblyPlan,
                   on_transit_done: Callable[[], None] | None = None) -> None:
    """Takeoff, then the layered assembly with a barrier between stages (see assembly.py);
    `on_transit_done()` is called once every vehicle is over its slot, before the descent to it."""
    k, to = link.k, fleet.timeouts
    await preflight_and_takeoff(fleet, link, plan)
    await fleet.stage("airborne", k, wall_bound_s(fleet, to.takeoff_sim_s), sim_s=to.takeoff_sim_s)
    yaw0 = plan.yaw0_rad
    await start_offboard(fleet, link, plan.transit_ned_m(k), yaw0)
    if k == 0:
        fleet.log.mission(fleet.now_ns(), "assemble", detail="layered transit to the formation slots")
        fleet.progress.stage = "assemble"
    if not await fly_to(fleet, link, plan.transit_ned_m(k), yaw0, to.stage_sim_s):
        fleet.log.event(fleet.now_ns(), k, "warning", "transit layer not reached in time", "warning")
    await fleet.stage("transit", k, wall_bound_s(fleet, to.stage_sim_s), sim_s=to.stage_sim_s)
    if on_transit_done is not None:
        on_transit_done()
    if not await fly_to(fleet, link, plan.slot(k), yaw0, to.stage_sim_s):
        fleet.log.event(fleet.now_ns(), k, "warning", "slot not reached in time", "warning")
    await fleet.stage("slot", k, wall_bound_s(fleet, to.stage_sim_s), sim_s=to.stage_sim_s)


async def land(fleet: Fleet, link: VehicleLink) -> bool:
    """Land where it is and wait until on the ground (PX4 disarms by itself); True when landed."""
    assert link.action is not None
    k, to = link.k, fleet.timeouts
    if link.tel.on_ground():
        return True
    if link_lost(fleet, link):
        # Gone silent on the way home: no answer will come, and waiting for one (command_s of
        # wall time, with a lockstep world held) would only stall the vehicles still landing.
        fleet.fail(k, "vehicle_lost", "telemetry lost before landing")
        return False
    await link.call("land", link.action.land(), to.command_s)
    fleet.log.event(fleet.now_ns(), k, "land", "landing")
    try:
        await wait_tel(fleet, link, lambda t: t.on_ground(), "landed", wall_s=wall_bound_s(fleet, to.land_sim_s),
                       sim_s=to.land_sim_s)
    except TimeoutError as exc:
        fleet.log.event(fleet.now_ns(), k, "warning", str(exc), "warning")
        return False
    except VehicleFailure as exc:
        fleet.fail(k, exc.kind, exc.message)
        return False
    fleet.log.event(fleet.now_ns(), k, "landed", "on the ground")
    return True


async def return_and_land(fleet: Fleet, link: VehicleLink, plan: AssemblyPlan) -> bool:
    """The assembly in reverse: up or down to the vehicle's layer where it is, level flight
    in the layer to above its launch spot, then land there (the launch row is known clear).

    Vehicles already on the ground pass the barriers at once. If offboard cannot be
    (re)started, the vehicle lands where it is.
    """
    k, to = link.k, fleet.timeouts
    if link.tel.on_ground():
        fleet.pass_stage("rtl_layer", k)
        fleet.pass_stage("rtl_transit", k)
        return True
    layer = float(plan.layer_down_m[k])
    ground = plan.ground_ned_m[k]
    yaw = link.tel.yaw_rad
    try:
        p = link.tel.pos_ned_m
        assert p is not None
        above_here = (p[0], p[1], layer)
        if link.tel.flight_mode != FlightMode.OFFBOARD:
            await start_offboard(fleet, link, above_here, yaw)
        await fly_to(fleet, link, above_here, yaw, to.stage_sim_s)
        await fleet.stage("rtl_layer", k, wall_bound_s(fleet, to.stage_sim_s), sim_s=to.stage_sim_s)
        await fly_to(fleet, link, (float(ground[0]), float(ground[1]), layer), yaw, to.stage_sim_s)
        await fleet.stage("rtl_transit", k, wall_bound_s(fleet, to.stage_sim_s), sim_s=to.stage_sim_s)
    except Exception as exc:  # offboard refused or lost: landing in place is still safe
        fleet.pass_stage("rtl_layer", k)
        fleet.pass_stage("rtl_transit", k)
        fleet.log.event(fleet.now_ns(), k, "warning", f"return to the launch row failed ({exc}); landing here",
                        "warning")
    return await land(fleet, link)
