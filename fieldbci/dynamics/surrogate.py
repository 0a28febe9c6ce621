"""A vectorised rigid-body surrogate of the JSBSim F450, batched over B vehicles.

Same airframe (mass, inertia, rotor geometry, propeller tables read from the jsbsim
wheel), the same rotor-speed dynamics (identified exactly from JSBSim, including its
one-frame actuator lag), the same drag, and the very same `FlightController` class, so a
policy trained on it meets the same closed loop on JSBSim. B is any mix of vehicles and
environments: the learning code reshapes (E, N) to (E * N,).

What it leaves out: ground contact is a plain floor (no gear springs), no Earth rotation,
no propeller gyroscopic terms. It is meant for airborne flight.

Per step of dt (order as JSBSim's, measured): forces come from the rotor speeds at the
start of the step; rotor speeds then move under the throttle commanded one step earlier;
the rigid body is integrated with semi-implicit Euler and the attitude quaternion is
renormalised.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.core.frames import Geodetic, euler_to_quaternion, ned_to_geodetic, quaternion_to_euler
from fieldbci.core.units import s_to_ns
from fieldbci.dynamics import airframe as af
from fieldbci.dynamics.controller import ControllerGains, ControllerLimits, FlightController, Mode
from fieldbci.dynamics.gusts import GaussMarkovGusts
from fieldbci.dynamics.jsbsim_vehicle import GROUND_CG_HEIGHT_M
from fieldbci.dynamics.propeller import propeller_tables
from fieldbci.dynamics.state import SwarmState

DEFAULT_HOME = Geodetic(47.397742, 8.545594, 488.0)


class Surrogate:
    """B F450s in numpy; `controller` is a `FlightController` over all of them."""

    def __init__(self, n: int, dt_s: float = 0.0025, *, home: Geodetic = DEFAULT_HOME,
                 wind_ned_mps: ArrayLike = (0.0, 0.0, 0.0), gust_std_mps: float = 0.0, seed: int = 0,
                 limits: ControllerLimits | None = None, gains: ControllerGains | None = None,
                 control_every: int = 2) -> None:
        self.n = n
        self.dt_s = dt_s
        self.dt_ns = s_to_ns(dt_s)
        self.home = home
        self.wind_ned_mps = np.broadcast_to(np.asarray(wind_ned_mps, dtype=np.float64), (n, 3)).copy()
        self.gusts = GaussMarkovGusts(n, gust_std_mps, seed=seed)
        # The controller runs every `control_every` frames, as on JSBSimSwarm (RATE_LOOP_HZ).
        self.control_every = control_every
        self.controller = FlightController(n, dt_s=dt_s * control_every, limits=limits, gains=gains)
        self._frame = 0
        self._cmd = np.zeros((n, 4))
        tab = propeller_tables()
        self._j, self._ct, self._cp = tab["J"], tab["C_THRUST"], tab["C_POWER"]
        self._cp0 = float(self._cp[0])
        d = af.PROP_DIAMETER_M
        self._d4, self._d5 = d**4, d**5
        self._inertia = af.INERTIA_KGM2
        self._inv_inertia = 1.0 / af.INERTIA_KGM2
        # Rotor thrusts (B, 4) -> body torques (B, 3): roll -y T, pitch x T (yaw from the props).
        self._roll_arm = -af.ROTOR_XY_M[:, 1]
        self._pitch_arm = af.ROTOR_XY_M[:, 0]
        self.ground_down_m = np.full(n, -GROUND_CG_HEIGHT_M)
        self.t_ns = 0
        self.reset(np.zeros((n, 3)) + np.array([0.0, 0.0, -10.0]))

    # --- state -------------------------------------------------------------------------
    def reset(self, pos_ned_m: ArrayLike, *, vel_ned_mps: ArrayLike | None = None,
              rpy_rad: ArrayLike | None = None, rates_frd_radps: ArrayLike | None = None,
              rotor_rps: ArrayLike | None = None, mask: NDArray[np.bool_] | None = None,
              hold_position: bool = True) -> None:
        """Put vehicles (all, or where `mask`) in the air at `pos_ned_m` (B, 3).

        By default at rest, level, rotors at hover speed, armed and holding that position;
        pass velocities, attitudes, rates and rotor speeds to start from any other state.
        """
        n = self.n
        sel = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        first = not hasattr(self, "pos")
        if first:
            self.pos = np.zeros((n, 3))
            self.vel = np.zeros((n, 3))
            self.q = np.zeros((n, 4))
            self.q[:, 0] = 1.0
            self.omega = np.zeros((n, 3))
            self.rotor_rps = np.zeros((n, 4))
            self.u_prev = np.zeros((n, 4))
            self._specific_force_ned = np.zeros((n, 3))
            self._specific_force_ned[:, 2] = -af.G_LOCAL_MPS2
            self.power_w = np.zeros(n)
        b = lambda a, shape: np.broadcast_to(np.asarray(a, dtype=np.float64), shape)  # noqa: E731
        self.pos[sel] = b(pos_ned_m, (n, 3))[sel]
        self.vel[sel] = 0.0 if vel_ned_mps is None else b(vel_ned_mps, (n, 3))[sel]
        rpy = np.zeros((n, 3)) if rpy_rad is None else b(rpy_rad, (n, 3)).copy()
        self.q[sel] = euler_to_quaternion(rpy)[sel]
        self.omega[sel] = 0.0 if rates_frd_radps is None else b(rates_frd_radps, (n, 3))[sel]
        hover_rps = float(np.sqrt(af.HOVER_THRUST_N / (self._ct[0] * self._rho0() * self._d4)))
        self.rotor_rps[sel] = hover_rps if rotor_rps is None else b(rotor_rps, (n, 4))[sel]
        hover_u = float(af.throttle_for_thrust(np.array(af.HOVER_THRUST_N)))
        self.u_prev[sel] = hover_u
        ctl = self.controller
        ctl.vel_int[sel] = 0.0
        ctl.modes[sel & (ctl.modes == Mode.DISARMED)] = Mode.IDLE
        if hold_position:
            ctl.command_positions(self.pos, rpy[:, 2], mask=sel)
        self._update_derived()

    def _rho0(self) -> float:
        return float(af.isa_density_kgm3(self.home.alt_m))

    def _update_derived(self) -> None:
        self.rpy = quaternion_to_euler(self.q)
        self.on_ground = self.pos[:, 2] >= self.ground_down_m - 1e-3

    # --- dynamics ----------------------------------------------------------------------
    def step(self, n_steps: int = 1, *, vel_cmd_ned_mps: ArrayLike | None = None,
             yaw_cmd_rad: ArrayLike | None = None) -> None:
        """Advance `n_steps` frames; optionally command velocities (B, 3) (and yaws) first."""
        if vel_cmd_ned_mps is not None:
            self.controller.command_velocities(vel_cmd_ned_mps, yaw_cmd_rad)
        for _ in range(n_steps):
            self._step_once()

    def _step_once(self) -> None:
        dt = self.dt_s
        if self._frame % self.control_every == 0:
            self._cmd = self.controller.compute(self.pos, self.vel, self.rpy, self.omega, self.on_ground)
        self._frame += 1
        cmd = self._cmd
        q = self.q
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        # Body z axis in NED (third column of the body-to-NED rotation).
        b3 = np.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)], axis=1)
        wind = self.wind_ned_mps if self.gusts.std_mps <= 0.0 else self.wind_ned_mps + self.gusts.step(dt)
        v_air = self.vel - wind
        rho = af.isa_density_kgm3(self.home.alt_m - self.pos[:, 2])[:, None]

        # Propellers: advance ratio from the inflow along the thrust axis (-b3).
        n_rps = self.rotor_rps
        v_axial = -(v_air * b3).sum(axis=1, keepdims=True)
        j = np.where(n_rps > 1.0, v_axial / (np.maximum(n_rps, 1.0) * af.PROP_DIAMETER_M), 0.0)
        ct = np.interp(j, self._j, self._ct)
        cp = np.interp(j, self._j, self._cp)
        rn2 = rho * n_rps * n_rps
        thrust = ct * rn2 * self._d4  # (B, 4) N
        torque = cp * rn2 * (self._d5 / (2.0 * np.pi))  # N m, reaction on the body
        self.power_w = (2.0 * np.pi * torque * n_rps).sum(axis=1)

        # Rotor speeds move under last frame's throttle (JSBSim's one-frame actuator lag).
        dn = (af.ROTOR_A_RPS2 * self.u_prev - af.ROTOR_B_PER_S * n_rps - af.ROTOR_C_RPS2
              - af.ROTOR_D_PER_REV * (cp / self._cp0) * (rho / af.RHO0_KGM3) * n_rps * n_rps)
        self.rotor_rps = np.maximum(n_rps + dn * dt, 0.0)
        self.u_prev = cmd

        # Forces (NED): thrust along -b3, drag against the air velocity, gravity.
        t_sum = thrust.sum(axis=1)
        speed_air = np.linalg.norm(v_air, axis=1, keepdims=True)
        drag = -0.5 * rho * af.DRAG_CDA_M2 * speed_air * v_air
        acc = (-t_sum[:, None] * b3 + drag) / af.MASS_KG
        acc[:, 2] += af.G_LOCAL_MPS2
        # Specific force (what the IMU reads), NED; rotated to the body only in `state()`.
        self._specific_force_ned = acc.copy()
        self._specific_force_ned[:, 2] -= af.G_LOCAL_MPS2

        # Moments (FRD) and Euler's equations.
        tau = np.empty((self.n, 3))
        tau[:, 0] = thrust @ self._roll_arm
        tau[:, 1] = thrust @ self._pitch_arm
        tau[:, 2] = torque @ af.ROTOR_YAW_SIGN
        om = self.omega
        i_om = om * self._inertia
        gyro = np.empty_like(om)  # omega x (I omega), written out: np.cross is slow on small arrays
        gyro[:, 0] = om[:, 1] * i_om[:, 2] - om[:, 2] * i_om[:, 1]
        gyro[:, 1] = om[:, 2] * i_om[:, 0] - om[:, 0] * i_om[:, 2]
        gyro[:, 2] = om[:, 0] * i_om[:, 1] - om[:, 1] * i_om[:, 0]
        self.omega = om + (tau - gyro) * self._inv_inertia * dt

        # Integrate (semi-implicit Euler) and renormalise the quaternion.
        self.vel = self.vel + acc * dt
        self.pos = self.pos + self.vel * dt
        p, qq, r = self.omega[:, 0], self.omega[:, 1], self.omega[:, 2]
        dq = 0.5 * dt * np.stack([
            -x * p - y * qq - z * r,
            w * p + y * r - z * qq,
            w * qq - x * r + z * p,
            w * r + x * qq - y * p,
        ], axis=1)
        q = q + dq
        self.q = q / np.linalg.norm(q, axis=1, keepdims=True)

        # A plain floor: stop at the ground, keep no downward speed.
        below = self.pos[:, 2] > self.ground_down_m
        if below.any():
            self.pos[below, 2] = self.ground_down_m[below]
            self.vel[below] = np.where(self.vel[below] > 0.0, 0.0, self.vel[below]) * np.array([0.0, 0.0, 1.0])
            self.omega[below] = 0.0
        self._update_derived()
        self.t_ns += self.dt_ns

    def _ned_to_body(self, v_ned: NDArray[np.float64]) -> NDArray[np.float64]:
        q = self.q
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        # Rows of R (body->NED); body = R^T v.
        r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
        r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        vx, vy, vz = v_ned[:, 0], v_ned[:, 1], v_ned[:, 2]
        return np.stack([r00 * vx + r10 * vy + r20 * vz,
                         r01 * vx + r11 * vy + r21 * vz,
                         r02 * vx + r12 * vy + r22 * vz], axis=1)

    def state(self) -> SwarmState:
        """The same arrays as `JSBSimSwarm.state()`, for all B vehicles."""
        return SwarmState(
            t_ns=self.t_ns,
            pos_ned_m=self.pos.copy(),
            vel_ned_mps=self.vel.copy(),
            rpy_rad=self.rpy.copy(),
            rates_frd_radps=self.omega.copy(),
            accel_frd_mps2=self._ned_to_body(self._specific_force_ned),
            motor_cmd=self.controller.motor_cmd.copy(),
            propulsion_power_w=self.power_w.copy(),
            on_ground=self.on_ground.copy(),
            geodetic=ned_to_geodetic(self.home, self.pos),
        )
