"""One vehicle as a ground station sees it: a MAVSDK connection, its plugins, its telemetry.

`VehicleLink` owns one `mavsdk.Mavsdk` instance with one `udpin://` connection (one instance
per vehicle: discovery, heartbeats and offboard streams stay independent, and a vehicle that
stops answering takes nothing else down). It holds MAVSDK's synchronous `System` and the
synchronous `Telemetry` and `Offboard` plugins (public API) and the asyncio `ActionAsync`
for commands. Telemetry arrives as MAVSDK callbacks on its own thread; `start_streams()`
keeps the newest value of each in a `TelemetrySnapshot`, which the controllers read at their
control rate (what a GCS would show). Blocking offboard calls run on a worker thread of this
vehicle's own, so they neither stall the event loop nor queue behind other vehicles.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk, System
from mavsdk import logging as mavsdk_logging
from mavsdk.asyncio import System as AsyncSystem
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry, TelemetryError

from fieldbci.controllers.clock import wall_s
from fieldbci.core.frames import Geodetic, geodetic_to_ned
from fieldbci.core.rates import GPS_AVG_FIXES  # raw fixes the GCS averages (1 s at the shim's 5 Hz)

log = logging.getLogger(__name__)

WAIT_POLL_S = 0.01


_mavsdk_log = logging.getLogger("mavsdk")
_LEVELS = {0: logging.DEBUG, 1: logging.DEBUG, 2: logging.WARNING, 3: logging.ERROR}
_logs_routed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's C++ log lines to Python logging (logger "mavsdk") instead of stdout.

    Its "info" lines (one per discovered system and component) go to debug: a trial of nine
    vehicles would otherwise open with forty lines of noise. A line repeated back to back
    (MAVSDK logs "Sending message failed" once per datagram a dead vehicle refuses) is shown
    once, then once more with its count when another line comes or `MAVSDK_REPEAT_S` passed.
    """
    global _logs_routed
    if _logs_routed:
        return
    repeat = _Repeats()

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        lvl = _LEVELS.get(int(level), logging.INFO)
        for out_lvl, text in repeat.lines(lvl, message, wall_s()):
            _mavsdk_log.log(out_lvl, "%s", text)
        return True  # suppress MAVSDK's own printing

    mavsdk_logging.log_subscribe(handler)
    _logs_routed = True


MAVSDK_REPEAT_S = 10.0


class _Repeats:
    """Collapse a MAVSDK log line repeated back to back into one line and a count."""

    def __init__(self) -> None:
        self._lock = threading.Lock()  # MAVSDK logs from several of its threads
        self.last: tuple[int, str] | None = None
        self.count = 0  # repeats of `last` not yet reported
        self.since_s = 0.0

    def lines(self, level: int, message: str, now_s: float) -> list[tuple[int, str]]:
        with self._lock:
            return self._lines(level, message, now_s)

    def _lines(self, level: int, message: str, now_s: float) -> list[tuple[int, str]]:
        out: list[tuple[int, str]] = []
        if self.last == (level, message):
            self.count += 1
            if now_s - self.since_s < MAVSDK_REPEAT_S:
                return out
        if self.count and self.last is not None:
            out.append((self.last[0], f"{self.last[1]} (repeated {self.count} times)"))
            self.count = 0
        if self.last != (level, message):
            out.append((level, message))
            self.last = (level, message)
        self.since_s = now_s
        return out


@dataclass
class TelemetrySnapshot:
    """Newest telemetry of one vehicle, NED about home (m, m/s, rad); `*_wall_s` are monotonic."""

    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    attitude_t_us: int = 0  # vehicle's time_boot of the last ATTITUDE (sim time in the shim)
    armed: bool = False
    flight_mode: int = 0  # mavsdk.plugins.telemetry.FlightMode (an IntEnum) as its number
    in_air: bool = False
    saw_in_air: bool = False  # in_air was reported True at least once
    landed_state: int = 0
    health_all_ok: bool = False
    gps_fix_type: int = -1  # mavsdk FixType of GPS_RAW_INT (3: 3D fix); -1 before the first
    connected: bool = False
    position_wall_s: float = -math.inf
    n_position: int = 0
    mode_changes: tuple[tuple[float, int], ...] = ()
    # Replaced whole on each fix (never mutated in place): written by MAVSDK's thread, read
    # by the controllers'.
    gps_fixes_ned_m: tuple[tuple[float, float, float], ...] = ()

    def gps_avg_ned_m(self) -> tuple[float, float, float] | None:
        """Mean of the last raw GPS fixes (NED about home), None before the first.

        The autopilot's position estimate carries a slowly varying error; raw fixes carry
        fresh noise each, so their average is what a GCS trusts for a distance check.
        """
        fixes = self.gps_fixes_ned_m
        if not fixes:
            return None
        n = len(fixes)
        return (sum(p[0] for p in fixes) / n, sum(p[1] for p in fixes) / n, sum(p[2] for p in fixes) / n)

    def on_ground(self) -> bool:
        """Landed, as a GCS can tell: disarmed (PX4 disarms a couple of seconds after
        touchdown), or the autopilot's in_air went from True to False."""
        return not self.armed or (self.saw_in_air and not self.in_air)

    def age_s(self) -> float:
        """Wall seconds since the last position update (inf before the first)."""
        return wall_s() - self.position_wall_s

    def as_fields(self) -> dict[str, Any]:
        """The snapshot as a flat dict for the /uav{k}/telemetry topic."""
        pos = self.pos_ned_m or (math.nan, math.nan, math.nan)
        return {
            "pos_ned_m": list(pos),
            "vel_ned_mps": list(self.vel_ned_mps),
            "yaw_rad": self.yaw_rad,
            "armed": self.armed,
            "flight_mode": self.flight_mode,
            "in_air": self.in_air,
            "landed_state": self.landed_state,
            "health_all_ok": self.health_all_ok,
            "connected": self.connected,
        }


class PortTakenError(ConnectionError):
    """MAVSDK could not bind the link's listening port: another socket has it."""


class VehicleLink:
    """MAVSDK link to vehicle `k` at `url` (e.g. ``udpin://127.0.0.1:14540``)."""

    def __init__(self, k: int, url: str, home: Geodetic | None = None) -> None:
        self.k = k
        self.url = url
        self.home = home
        self.tel = TelemetrySnapshot()
        self._mavsdk: Mavsdk | None = None
        self.system: System | None = None
        self.action: ActionAsync | None = None
        self.offboard: Offboard | None = None
        self.telemetry: Telemetry | None = None
        self._mode_listeners: list[Callable[[int, int], None]] = []
        self._subscriptions: list[tuple[Callable[[Any], None], Any]] = []
        self._setpoints = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"uav{k}-setpoints")
        # Lockstep: told (k, t_ns) on MAVSDK's thread when an ATTITUDE of sim time t came in.
        self.on_marker: Callable[[int, int], None] | None = None
        # Setpoints sent whose commanded part changed (float32 on the wire, as the shim counts
        # them in `shim.offboard.setpoint_key`): a lockstep world waits until it has them all.
        self.setpoint_changes = 0
        self._setpoint_key: tuple[object, ...] | None = None
        self._offboard_pending = 0  # calls on the worker thread not finished yet

    async def connect(self, timeout_s: float) -> None:
        """Open the connection and wait for the vehicle's autopilot heartbeat."""
        route_mavsdk_logs()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = sdk = Mavsdk(cfg)
        loop = asyncio.get_running_loop()
        result = await loop.run_in_executor(None, sdk.add_any_connection, self.url)
        if result == ConnectionResult.BIND_ERROR:
            sdk.destroy()
            self._mavsdk = None
            raise PortTakenError(f"vehicle {self.k}: cannot listen on {self.url}: {result.name} (port in use?)")
        if result != ConnectionResult.SUCCESS:
            raise ConnectionError(f"vehicle {self.k}: cannot listen on {self.url}: {result.name} (port in use?)")
        system = await self._first_autopilot(sdk, timeout_s)
        if system is None:
            raise TimeoutError(f"vehicle {self.k}: no autopilot heartbeat on {self.url} within {timeout_s:g} s")
        self.system = system
        self.action = ActionAsync(AsyncSystem(system))
        self.offboard = Offboard(system)
        self.telemetry = Telemetry(system)
        self.tel.connected = True

    @staticmethod
    async def _first_autopilot(sdk: Mavsdk, timeout_s: float) -> System | None:
        """MAVSDK's first autopilot within `timeout_s`, awaited without holding a thread (cancellable)."""
        loop = asyncio.get_running_loop()
        found: asyncio.Future[System | None] = loop.create_future()

        def deliver(system: System | None) -> None:
            if not found.done():
                found.set_result(system)

        def on_result(system: System | None) -> None:  # on MAVSDK's callback thread
            loop.call_soon_threadsafe(deliver, system)

        handle = sdk.first_autopilot_async(timeout_s, on_result)
        try:
            return await found
        finally:
            sdk.cancel_first_autopilot(handle)  # releases the handle; stops the wait if cancelled

    async def request_telemetry_rates(self, timeout_s: float) -> None:
        """Ask the vehicle for the telemetry these controllers read, at the rates they read it.

        The vehicle streams PX4's defaults to any ground station; the field-trial controllers
        read neither ATTITUDE_QUATERNION (10 Hz: off) nor GLOBAL_POSITION_INT (20 Hz: 1 Hz,
        which keeps MAVSDK's global position alive for an operator), so at --speed 10 those
        would be 2,700 messages a wall second for nine vehicles to build, send and parse for
        nothing. Requested with SET_MESSAGE_INTERVAL through MAVSDK's own `set_rate_*`, as
        any client would (MAVSDK's -1 means off; for the position it sends "default" instead).
        """
        tel = self.telemetry
        assert tel is not None, "connect() first"
        for what, fn, rate_hz in (("attitude quaternion rate", tel.set_rate_attitude_quaternion, -1.0),
                                  ("global position rate", tel.set_rate_position, 1.0)):
            try:
                async with asyncio.timeout(timeout_s):
                    await self._offboard_call(fn, rate_hz)
            except TimeoutError:
                raise TimeoutError(f"vehicle {self.k}: {what} not answered within {timeout_s:g} s") from None
            except TelemetryError as exc:  # a vehicle that refuses streams as before: slower, not wrong
                log.warning("vehicle %d: %s refused (%s): it streams its defaults", self.k, what, exc)

    def on_mode_change(self, callback: Callable[[int, int], None]) -> None:
        """`callback(k, flight_mode)` on every flight-mode change the telemetry reports."""
        self._mode_listeners.append(callback)

    def start_streams(self) -> None:
        """Subscribe to every telemetry stream the controllers read.

        The callbacks run on MAVSDK's own thread and only write the snapshot (assignments of
        whole values, atomic under the interpreter lock). Going through the asyncio wrapper's
        async generators instead would wake the event loop once per message: about 60 per
        sim second per vehicle, times the speed, which cost more than all of the control.
        Controllers read the snapshot at their own rate; `wait_for` polls it.
        """
        assert self.telemetry is not None and self.system is not None, "connect() first"
        tel = self.telemetry
        streams: list[tuple[Callable[..., Any], Callable[[Any], None], Callable[[Any], None]]] = [
            (tel.subscribe_position_velocity_ned, tel.unsubscribe_position_velocity_ned, self._on_pv),
            (tel.subscribe_attitude_euler, tel.unsubscribe_attitude_euler, self._on_att),
            (tel.subscribe_flight_mode, tel.unsubscribe_flight_mode, self._on_mode),
            (tel.subscribe_armed, tel.unsubscribe_armed, self._on_armed),
            (tel.subscribe_in_air, tel.unsubscribe_in_air, self._on_in_air),
            (tel.subscribe_landed_state, tel.unsubscribe_landed_state, self._on_landed),
            (tel.subscribe_health_all_ok, tel.unsubscribe_health_all_ok, self._on_health),
            (tel.subscribe_gps_info, tel.unsubscribe_gps_info, self._on_gps_info),
        ]
        if self.home is not None:
            streams.append((tel.subscribe_raw_gps, tel.unsubscribe_raw_gps, self._on_raw_gps))
        streams.append((self.system.subscribe_is_connected, self.system.unsubscribe_is_connected,
                        self._on_connected))
        for subscribe, unsubscribe, handler in streams:
            handle = subscribe(self._guarded(handler))
            self._subscriptions.append((unsubscribe, handle))

    def _guarded(self, handler: Callable[[Any], None]) -> Callable[[Any, Any], None]:
        def callback(data: Any, _user_data: Any = None) -> None:
            try:
                handler(data)
            except Exception:  # never let a bad message raise into MAVSDK's thread
                log.exception("vehicle %d: telemetry handler", self.k)

        return callback

    def stop_streams(self) -> None:
        """Unsubscribe (before `close()`; idempotent)."""
        while self._subscriptions:
            unsubscribe, handle = self._subscriptions.pop()
            with contextlib.suppress(Exception):
                unsubscribe(handle)

    def _on_pv(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        self.tel.pos_ned_m = (float(p.north_m), float(p.east_m), float(p.down_m))
        self.tel.vel_ned_mps = (float(v.north_m_s), float(v.east_m_s), float(v.down_m_s))
        self.tel.position_wall_s = wall_s()
        self.tel.n_position += 1

    def _on_raw_gps(self, g: Any) -> None:
        assert self.home is not None
        ned = geodetic_to_ned(self.home, float(g.latitude_deg), float(g.longitude_deg), float(g.absolute_altitude_m))
        fix = (float(ned[0]), float(ned[1]), float(ned[2]))
        self.tel.gps_fixes_ned_m = (*self.tel.gps_fixes_ned_m[-(GPS_AVG_FIXES - 1):], fix)

    def _on_att(self, e: Any) -> None:
        self.tel.yaw_rad = math.radians(float(e.yaw_deg))
        self.tel.attitude_t_us = int(e.timestamp_us)
        if self.on_marker is not None:
            self.on_marker(self.k, self.tel.attitude_t_us * 1000)

    def _on_mode(self, mode: Any) -> None:
        m = int(mode)
        if m != self.tel.flight_mode:
            self.tel.flight_mode = m
            self.tel.mode_changes = (*self.tel.mode_changes, (wall_s(), m))
            for cb in self._mode_listeners:
                cb(self.k, m)

    def _on_armed(self, armed: Any) -> None:
        self.tel.armed = bool(armed)

    def _on_in_air(self, in_air: Any) -> None:
        self.tel.in_air = bool(in_air)
        self.tel.saw_in_air |= self.tel.in_air

    def _on_landed(self, state: Any) -> None:
        self.tel.landed_state = int(state)

    def _on_gps_info(self, info: Any) -> None:
        self.tel.gps_fix_type = int(info.fix_type)

    def _on_health(self, ok: Any) -> None:
        self.tel.health_all_ok = bool(ok)

    def _on_connected(self, connected: Any) -> None:
        self.tel.connected = bool(connected)

    # Commands: thin wrappers so controllers speak SI units and radians.

    # Setpoints: MAVSDK 4.1's synchronous set_velocity_ned / set_position_ned only store the
    # setpoint and send one datagram (measured: 2-3 us of CPU, median wall 3 us), so they are
    # called on the event loop: handing each to a worker thread cost two thread hand-overs
    # and a loop wake-up per setpoint (about 40 us of CPU, and more of latency on the
    # lockstep's critical path). Offboard start waits for its ACK and runs on this vehicle's
    # own worker thread; a setpoint asked for while one of those runs follows it there, so
    # the vehicle gets them in order.

    async def _offboard_call(self, fn: Callable[..., Any], *args: Any) -> Any:
        self._offboard_pending += 1
        try:
            return await asyncio.get_running_loop().run_in_executor(self._setpoints, fn, *args)
        finally:
            self._offboard_pending -= 1

    def _send_setpoint(self, key: tuple[object, ...], send: Callable[[Any], Any], setpoint: Any) -> None:
        """Hand the setpoint to MAVSDK, then count it if it changed.

        Counted once it is sent, never when it is asked for: a change announced but never
        sent (a caller cancelled while its setpoint waited for the worker thread) would make
        a lockstep world wait LATE_SETPOINT_WALL_S for it at every grant (the shim counts
        what it receives).
        """
        send(setpoint)
        if key != self._setpoint_key:
            self._setpoint_key = key
            self.setpoint_changes += 1

    async def _setpoint(self, key: tuple[object, ...], send: Callable[[Any], Any], setpoint: Any) -> None:
        if self._offboard_pending:
            await self._offboard_call(self._send_setpoint, key, send, setpoint)
            return
        self._send_setpoint(key, send, setpoint)
        # Yield once, as an awaited send does: the other controllers woken at this sim time
        # then run to their first await before this one goes on (what they read of each
        # other, such as the master's cruise flags, stays the same at every speed).
        await asyncio.sleep(0)

    async def set_velocity_ned(self, vel_ned_mps: tuple[float, float, float], yaw_rad: float) -> None:
        assert self.offboard is not None
        n, e, d = vel_ned_mps
        key = ("v", *(float(np.float32(x)) for x in vel_ned_mps))
        await self._setpoint(key, self.offboard.set_velocity_ned, VelocityNedYaw(n, e, d, math.degrees(yaw_rad)))

    async def set_position_ned(self, pos_ned_m: tuple[float, float, float], yaw_rad: float) -> None:
        assert self.offboard is not None
        n, e, d = pos_ned_m
        key = ("p", *(float(np.float32(x)) for x in pos_ned_m))
        await self._setpoint(key, self.offboard.set_position_ned, PositionNedYaw(n, e, d, math.degrees(yaw_rad)))

    async def start_offboard(self) -> None:
        """Offboard start (after a first setpoint, as PX4 requires); raises MAVSDK's OffboardError."""
        assert self.offboard is not None
        await self._offboard_call(self.offboard.start)

    async def wait_for(self, predicate: Callable[[TelemetrySnapshot], bool], timeout_s: float,
                       what: str, poll_s: float = WAIT_POLL_S) -> None:
        """Wait on the telemetry until `predicate` holds; TimeoutError naming `what` if not.

        Polls: the snapshot is written from MAVSDK's thread (see `start_streams`).
        """
        try:
            async with asyncio.timeout(timeout_s):
                while True:
                    if predicate(self.tel):
                        return
                    await asyncio.sleep(poll_s)
        except TimeoutError:
            raise TimeoutError(f"vehicle {self.k}: {what} not within {timeout_s:g} s") from None

    async def call(self, what: str, coro: Awaitable[Any], timeout_s: float) -> Any:
        """Await one MAVSDK request, bounded; errors name the vehicle and the request."""
        try:
            async with asyncio.timeout(timeout_s):
                return await coro
        except TimeoutError:
            raise TimeoutError(f"vehicle {self.k}: {what} not answered within {timeout_s:g} s") from None

    def close(self) -> None:
        """Unsubscribe, then destroy the MAVSDK instance (idempotent)."""
        self.stop_streams()
        self._setpoints.shutdown(wait=True, cancel_futures=True)
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
