"""The swarm on JSBSim: one `FGFDMExec` F450 per vehicle, stepped together at 400 Hz.

Each step: every FDM runs one frame at 400 Hz; every second frame (the controller's
RATE_LOOP_HZ) the state is read back through cached property nodes into one (n, 16)
matrix, converted to SI/NED with a handful of array operations, and the flight controller
(vectorised over the swarm) turns it into motor commands. Gusts are written every frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import Geodetic, wrap_pi
from fieldbci.core.rates import PHYSICS_DT_NS, PHYSICS_HZ
from fieldbci.core.units import FT_TO_M, ns_to_s
from fieldbci.dynamics.airframe import throttle_for_thrust, thrust_for_throttle
from fieldbci.dynamics.controller import RATE_LOOP_HZ, FlightController
from fieldbci.dynamics.gusts import GaussMarkovGusts
from fieldbci.dynamics.jsbsim_vehicle import N_CONTROL_STATE, N_STATE, JSBSimVehicle
from fieldbci.dynamics.state import SwarmState
from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import ground_offsets_ned_m as default_ground_offsets

WRECK_SPEED_MPS = 3.0  # a vehicle reaching its ground this fast (down) is wrecked
# ...and so is one flying into it this fast along the ground (a follower flown into the
# ground by its policy: at 9 m/s JSBSim's gear friction flips the quad and the contact forces
# throw it hundreds of metres up until its state is NaN). A landing or takeoff moves well under.
WRECK_GROUND_SPEED_MPS = 3.0
WRECK_HEIGHT_M = 0.3
_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def geodetic_linearisation(home: Geodetic) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Origin and per-axis scale turning [lat_deg, lon_deg, alt_m] into local NED metres;
    linear (exact to well under a centimetre) over a mission's extent, see core.frames."""
    s = math.sin(math.radians(home.lat_deg))
    w = math.sqrt(1.0 - _WGS84_E2 * s * s)
    r_n = _WGS84_A_M * (1.0 - _WGS84_E2) / w**3
    r_e = _WGS84_A_M / w * math.cos(math.radians(home.lat_deg))
    return (np.array([home.lat_deg, home.lon_deg, home.alt_m]),
            np.array([math.radians(1.0) * r_n, math.radians(1.0) * r_e, -1.0]))


def raw_to_si(raw: NDArray[np.float64], geo0: NDArray[np.float64], geo_scale: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                         NDArray[np.bool_]]:
    """The (n, 16) STATE_PROPS matrix (or its first N_CONTROL_STATE columns) -> pos NED m,
    vel NED m/s, rpy rad (yaw in [-pi, pi)), body rates rad/s, weight on wheels."""
    pos = (raw[:, 0:3] - geo0) * geo_scale
    vel = raw[:, 3:6] * FT_TO_M
    rpy = raw[:, 6:9].copy()
    rpy[:, 2] = wrap_pi(rpy[:, 2])
    return pos, vel, rpy, raw[:, 9:12], raw[:, 12] > 0.5


class JSBSimSwarm:
    """All vehicles of a mission on JSBSim, started on the ground at home + offsets."""

    def __init__(self, mission: Mission, *, seed: int = 0,
                 ground_offsets_ned_m: NDArray[np.float64] | None = None,
                 _rows: tuple[int, int] | None = None) -> None:
        """`_rows` = (a, b): fly only vehicles a..b-1 (a worker of `ParallelJSBSimSwarm`);
        their gusts are rows of the whole swarm's seeded process, so a split swarm flies
        the same world as a whole one."""
        self.mission = mission
        n_all = mission.n_vehicles
        a, b = (0, n_all) if _rows is None else _rows
        self._rows = slice(a, b)
        self.n_vehicles = b - a
        self.dt_ns = PHYSICS_DT_NS
        self.dt_s = ns_to_s(self.dt_ns)
        self.t_ns = 0
        home = mission.home
        self.home = home
        offsets = (default_ground_offsets(n_all, mission.swarm.slot_spacing_m)
                   if ground_offsets_ned_m is None else np.asarray(ground_offsets_ned_m, dtype=np.float64))
        if offsets.shape != (n_all, 3):
            raise ValueError(f"ground_offsets_ned_m must be ({n_all}, 3), got {offsets.shape}")
        offsets = offsets[self._rows]
        self.ground_offsets_ned_m = offsets
        self.vehicles = [JSBSimVehicle(home, offsets[k], dt_s=self.dt_s) for k in range(self.n_vehicles)]
        wind = np.asarray(mission.environment.wind_ned_mps, dtype=np.float64)
        for v in self.vehicles:
            v.set_wind_ned(wind)
        self._wind_ned_mps = wind
        # Scripted faults (fieldbci.faults): each motor's share of its commanded thrust.
        self.thrust_fraction = np.ones((self.n_vehicles, 4))
        self.wrecked = np.zeros(self.n_vehicles, dtype=bool)
        self.wreck_speed_mps = np.zeros(self.n_vehicles)  # its speed when it hit (m/s)
        self.gusts = GaussMarkovGusts(n_all, mission.environment.gust_std_mps, seed=seed)
        self._gust_setters = [node.set_double_value for v in self.vehicles for node in v.gust_nodes]
        self._gusty = mission.environment.gust_std_mps > 0.0
        self._write_gusts()
        self.control_every = PHYSICS_HZ // RATE_LOOP_HZ  # physics frames per controller call
        self.controller = FlightController(self.n_vehicles, dt_s=self.dt_s * self.control_every,
                                           ground_down_m=offsets[:, 2])
        self._frame = 0
        self._scaled = False
        self._geo0, self._geo_scale = geodetic_linearisation(home)
        self._raw = np.empty((self.n_vehicles, N_STATE))
        # The hot path's bound methods, looked up once: every vehicle's state getters in
        # STATE_PROPS order (one flat list: one comprehension per read instead of one per
        # vehicle), its motor-command setters and its FDM's run.
        self._getters = [node.get_double_value for v in self.vehicles for node in v.state_nodes[:N_CONTROL_STATE]]
        self._accel_getters = [node.get_double_value for v in self.vehicles for node in v.state_nodes[N_CONTROL_STATE:]]
        self._accel_read = False
        self._runs = [v.fdm.run for v in self.vehicles]
        self._cmd_setters = [node.set_double_value for v in self.vehicles for node in v.cmd_nodes]
        self._read()
        self._stale = False

    # --- internals ---------------------------------------------------------------------
    def _write_gusts(self) -> None:
        # Every frame: one array division and one flat list of setters (north, east, down of
        # each vehicle) instead of a method call and three float conversions per vehicle.
        fps = (self.gusts.gust_ned_mps[self._rows] / FT_TO_M).ravel().tolist()
        for set_value, value in zip(self._gust_setters, fps, strict=True):
            set_value(value)

    def _read(self) -> None:
        """The controller's part of the state, now (the IMU's columns on demand: `_read_accel`)."""
        self._raw[:, :N_CONTROL_STATE] = np.array([get() for get in self._getters]).reshape(
            self.n_vehicles, N_CONTROL_STATE)
        self._accel_read = False
        self._pos, self._vel, self._rpy, self._rates, self._wow = raw_to_si(self._raw, self._geo0, self._geo_scale)

    def _read_accel(self) -> None:
        self._raw[:, N_CONTROL_STATE:] = np.array([get() for get in self._accel_getters]).reshape(
            self.n_vehicles, N_STATE - N_CONTROL_STATE)
        self._accel_read = True

    # --- API ---------------------------------------------------------------------------
    def set_extra_wind(self, extra_ned_mps: NDArray[np.float64]) -> None:
        """The mission's wind plus `extra_ned_mps` on every vehicle (a wind_gust fault)."""
        wind = self._wind_ned_mps + np.asarray(extra_ned_mps, dtype=np.float64)
        for v in self.vehicles:
            v.set_wind_ned(wind)

    def set_motor_thrust_fraction(self, k: int, motor: int, fraction: float) -> None:
        """Motor `motor` (1..4: PX4's and JSBSim's order, FR, BL, FL, BR) of vehicle k gives
        `fraction` of the thrust its command asks for (0: a dead motor), through the F450's
        measured static thrust curve (`airframe`)."""
        self.thrust_fraction[k, motor - 1] = max(0.0, min(1.0, float(fraction)))
        self._scaled = bool((self.thrust_fraction != 1.0).any())

    def _check_wrecks(self) -> None:
        """A vehicle that hits the ground hard (down, or along it) is wrecked: it stays where it
        hit, motors dead (JSBSim's gear would otherwise throw a quad hitting it at 13 m/s back up
        to 90 m), whether a fault or its commands brought it there. Cheap when nobody is near the
        ground: one comparison per vehicle."""
        near = self._pos[:, 2] > self.ground_offsets_ned_m[:, 2] - WRECK_HEIGHT_M
        if not near.any():
            return
        ground_speed = np.hypot(self._vel[:, 0], self._vel[:, 1])
        hit = near & ~self.wrecked & ((self._vel[:, 2] > WRECK_SPEED_MPS) | (ground_speed > WRECK_GROUND_SPEED_MPS))
        for k in np.flatnonzero(hit):
            self.wrecked[k] = True
            self.wreck_speed_mps[k] = float(np.linalg.norm(self._vel[k]))
            self.thrust_fraction[k] = 0.0
            self.vehicles[k].fdm["forces/hold-down"] = 1
            self._scaled = True

    def _faulted_cmd(self, cmd: NDArray[np.float64]) -> NDArray[np.float64]:
        frac = self.thrust_fraction
        return np.where(frac == 1.0, cmd, throttle_for_thrust(thrust_for_throttle(np.clip(cmd, 0.0, 1.0)) * frac))

    def step(self, n_steps: int = 1) -> None:
        """Advance `n_steps` physics frames of 2.5 ms: controller, gusts, JSBSim, read back."""
        ctrl = self.controller
        cmd_setters = self._cmd_setters
        runs = self._runs
        every = self.control_every
        gusty = self._gusty
        for _ in range(n_steps):
            if self._frame % every == 0:
                # The controller runs at RATE_LOOP_HZ; the state is read only when it does
                # (or when someone asks for it), and the commands hold in between.
                if self._stale:
                    self._read()
                    self._stale = False
                self._check_wrecks()
                raw_cmd = ctrl.compute(self._pos, self._vel, self._rpy, self._rates, self._wow)
                cmd = (self._faulted_cmd(raw_cmd) if self._scaled else raw_cmd).ravel().tolist()
                for set_value, value in zip(cmd_setters, cmd, strict=True):
                    set_value(value)
            if gusty:
                self.gusts.step(self.dt_s)
                self._write_gusts()
            for run in runs:
                run()
            self._stale = True
            self._frame += 1
            self.t_ns += self.dt_ns

    def state(self) -> SwarmState:
        if self._stale:
            self._read()
            self._stale = False
        if not self._accel_read:  # nothing ran since `_read`: the IMU's values are of the same instant
            self._read_accel()
        r = self._raw
        return SwarmState(
            t_ns=self.t_ns,
            pos_ned_m=self._pos.copy(),
            vel_ned_mps=self._vel.copy(),
            rpy_rad=self._rpy.copy(),
            rates_frd_radps=self._rates.copy(),
            accel_frd_mps2=r[:, N_CONTROL_STATE:].copy(),
            motor_cmd=self.controller.motor_cmd.copy(),
            propulsion_power_w=np.array([v.propulsion_power_w() for v in self.vehicles]),
            on_ground=self._wow.copy(),
            geodetic=r[:, 0:3].copy(),
        )
