"""The multicopter flight controller, vectorised over every vehicle of a trial.

Cascade (PX4's multicopter structure, simplified):

    position --P--> velocity --PI--> acceleration --(tilt limit)--> thrust vector
    thrust vector + yaw --> roll, pitch, yaw setpoints --P--> body rates --P--> torques
    torques + collective --X mixer--> four rotor thrusts --static table--> throttles

Rates: the attitude and rate loops and the mixer run at RATE_LOOP_HZ (200 Hz; the motors'
0.053 s time constant is 10x slower than that), the position and velocity loops at
POSITION_LOOP_HZ (100 Hz, as PX4 runs its position controller slower than its attitude
loops). The physics holds each motor command for PHYSICS_HZ / RATE_LOOP_HZ frames.

Every array has the vehicles on its first axis; the hot path (`compute`) has no per-vehicle
Python loop, so one call costs the same for 1 or 100 vehicles. The surrogate runs this
very class, so JSBSim and the surrogate fly the same control law.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.dynamics import airframe as af

RATE_LOOP_HZ = 200
POSITION_LOOP_HZ = 100


class Mode(IntEnum):
    DISARMED = 0
    IDLE = 1  # armed, props at idle, on the ground
    VELOCITY = 2
    POSITION = 3
    LAND = 4


@dataclass(frozen=True)
class ControllerLimits:
    """Envelope the controller keeps to (SI units)."""

    max_tilt_rad: float = float(np.radians(35.0))
    max_speed_xy_mps: float = 12.0
    max_climb_mps: float = 3.0
    max_descent_mps: float = 2.0
    land_speed_mps: float = 0.5
    """Descent speed in LAND below `land_slow_alt_m` above the ground."""
    land_slow_alt_m: float = 2.0
    max_yaw_rate_radps: float = 1.5
    max_tilt_rate_radps: float = 4.0
    max_accel_up_mps2: float = 6.0
    max_accel_down_mps2: float = 4.0
    min_thrust_n: float = 0.15
    """Per rotor in flight: keeps every rotor spinning, so attitude control never stalls."""
    max_thrust_n: float = 0.92 * af.MAX_THRUST_N
    idle_throttle: float = 0.05
    brake_accel_xy_mps2: float = 3.0
    """Deceleration the position loop plans with when far from its setpoint."""
    brake_accel_z_mps2: float = 2.0


@dataclass(frozen=True)
class ControllerGains:
    """Loop gains (1/s, or 1/s^2 for the integrator), tuned on the JSBSim F450."""

    kp_pos_per_s: float = 1.2
    kp_vel_per_s: float = 4.0
    ki_vel_per_s2: float = 1.5
    vel_int_limit_mps2: float = 3.0
    kp_att_per_s: float = 7.0
    kp_yaw_per_s: float = 2.5
    kp_rate_per_s: float = 14.0
    kp_rate_yaw_per_s: float = 6.0


_TWO_PI = 2.0 * np.pi
# np.interp's compiled core: the wrapper's argument checks cost more than interpolating 4n values.
try:
    from numpy._core.multiarray import interp as _interp
except ImportError:  # numpy 1.x
    from numpy.core.multiarray import interp as _interp  # type: ignore[no-redef]

# Plain ints for the hot path: comparing numpy arrays with IntEnum members goes through
# the enum machinery on every call.
_DISARMED, _IDLE, _VELOCITY, _POSITION, _LAND = (int(m) for m in Mode)

# What ParallelJSBSimSwarm copies between its mirror controller and the workers' ones.
_TRANSFER_FIELDS = ("modes", "pos_sp", "vel_sp", "vel_ff", "yaw_sp", "yaw_hold", "vel_int", "touchdown_s",
                    "motor_cmd", "_last_yaw", "att_sp", "up_accel", "_idle", "_off")

# Touchdown: weight on wheels and barely moving vertically for this long ends a landing.
TOUCHDOWN_HOLD_S = 0.3
TOUCHDOWN_MAX_VZ_MPS = 0.25


def _mixer_matrices() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Map rotor thrusts (4,) to [collective, tau_x, tau_y, tau_z] and back."""
    x, y = af.ROTOR_XY_M[:, 0], af.ROTOR_XY_M[:, 1]
    # Thrust along -z_body at (x, y): torque r x F = (-y T, x T, 0); yaw from rotor drag.
    m = np.stack([np.ones(4), -y, x, af.ROTOR_YAW_SIGN * af.YAW_TORQUE_PER_THRUST_M])
    return m, np.linalg.inv(m)


MIX, UNMIX = _mixer_matrices()


class FlightController:
    """Per-vehicle modes and setpoints; `compute` turns states into four throttles each."""

    def __init__(self, n_vehicles: int, *, dt_s: float = 1.0 / RATE_LOOP_HZ, limits: ControllerLimits | None = None,
                 gains: ControllerGains | None = None, ground_down_m: ArrayLike | None = None,
                 outer_every: int = RATE_LOOP_HZ // POSITION_LOOP_HZ) -> None:
        self.n = n_vehicles
        self.dt_s = dt_s
        self.limits = limits or ControllerLimits()
        self.gains = gains or ControllerGains()
        n = n_vehicles
        # NED down of each vehicle's ground (0: flat terrain at home); LAND slows down
        # `land_slow_alt_m` above it.
        self.ground_down_m = np.zeros(n) if ground_down_m is None else np.asarray(ground_down_m, float).copy()
        self.modes = np.zeros(n, dtype=np.int64)
        self.pos_sp = np.zeros((n, 3))
        self.vel_sp = np.zeros((n, 3))
        self.vel_ff = np.zeros((n, 3))
        self.yaw_sp = np.zeros(n)
        self.yaw_hold = np.ones(n, dtype=bool)  # True: hold the yaw captured at the last command
        self.vel_int = np.zeros((n, 3))
        self.touchdown_s = np.zeros(n)
        self.motor_cmd = np.zeros((n, 4))
        self._last_yaw = np.zeros(n)
        self.outer_every = outer_every
        self.att_sp = np.zeros((n, 3))  # roll, pitch, yaw setpoints (rad) from the outer loop
        self.up_accel = np.full(n, af.G_MPS2)  # wanted vertical specific force (m/s^2, up)
        self._idle = np.zeros(n, dtype=bool)
        self._off = np.ones(n, dtype=bool)
        self._any_ground_mode = True
        self._count = 0
        self._dirty = True
        g = self.gains
        self._k_att = np.array([g.kp_att_per_s, g.kp_att_per_s, g.kp_yaw_per_s])
        self._rate_lim = np.array([self.limits.max_tilt_rate_radps, self.limits.max_tilt_rate_radps,
                                   self.limits.max_yaw_rate_radps])
        self._k_rate = af.INERTIA_KGM2 * np.array([g.kp_rate_per_s, g.kp_rate_per_s, g.kp_rate_yaw_per_s])
        # Constants of the hot path, computed once (the same values the formulas give).
        lim = self.limits
        self._neg_rate_lim = -self._rate_lim
        self._min_thrust = lim.min_thrust_n
        self._max_thrust = lim.max_thrust_n
        self._min_collective = 4.0 * lim.min_thrust_n
        self._max_collective = 4.0 * lim.max_thrust_n
        self._yaw_cap_per_headroom = 2.0 * af.YAW_TORQUE_PER_THRUST_M
        self._tan_max_tilt = np.tan(lim.max_tilt_rad)

    # --- commands (called at control rate; cheap, per vehicle) ---------------------------
    def mode(self, k: int) -> Mode:
        return Mode(int(self.modes[k]))

    def arm(self, k: int) -> None:
        self._dirty = True
        if self.modes[k] == Mode.DISARMED:
            self.modes[k] = Mode.IDLE
            self.vel_int[k] = 0.0

    def disarm(self, k: int) -> None:
        self._dirty = True
        self.modes[k] = Mode.DISARMED
        self.vel_int[k] = 0.0

    def _need_armed(self, k: int) -> None:
        if self.modes[k] == Mode.DISARMED:
            raise RuntimeError(f"vehicle {k} is disarmed: arm it before sending setpoints")

    def _set_yaw(self, k: int, yaw_rad: float | None) -> None:
        if yaw_rad is None:
            if not self.yaw_hold[k] or self.modes[k] in (Mode.IDLE, Mode.LAND):
                self.yaw_sp[k] = self._last_yaw[k]
            self.yaw_hold[k] = True
        else:
            self.yaw_sp[k] = float(yaw_rad)
            self.yaw_hold[k] = False

    def set_velocity(self, k: int, vel_ned_mps: ArrayLike, yaw_rad: float | None = None) -> None:
        self._dirty = True
        self._need_armed(k)
        self._set_yaw(k, yaw_rad)
        self.vel_sp[k] = np.asarray(vel_ned_mps, dtype=np.float64)
        self.modes[k] = Mode.VELOCITY

    def set_position(self, k: int, pos_ned_m: ArrayLike, yaw_rad: float | None = None,
                     vel_ff_ned_mps: ArrayLike | None = None) -> None:
        self._dirty = True
        self._need_armed(k)
        self._set_yaw(k, yaw_rad)
        self.pos_sp[k] = np.asarray(pos_ned_m, dtype=np.float64)
        self.vel_ff[k] = 0.0 if vel_ff_ned_mps is None else np.asarray(vel_ff_ned_mps, dtype=np.float64)
        self.modes[k] = Mode.POSITION

    def land(self, k: int) -> None:
        """Descend where it is; on touchdown the vehicle goes to IDLE (armed, on the ground)."""
        self._dirty = True
        self._need_armed(k)
        if self.modes[k] == Mode.IDLE:
            return
        self._set_yaw(k, None)
        self.touchdown_s[k] = 0.0
        self.modes[k] = Mode.LAND
        self.pos_sp[k, :2] = np.nan  # captured at the next compute (needs the position)

    def command_velocities(self, vel_ned_mps: ArrayLike, yaw_rad: ArrayLike | None = None,
                           mask: NDArray[np.bool_] | None = None) -> None:
        """Vectorised `set_velocity` for many vehicles at once (the learning environments
        command thousands per step): vel (n, 3), yaw (n,) or None (keep each yaw setpoint),
        applied where `mask` (n,) is True; disarmed vehicles are left alone."""
        sel = self.modes != Mode.DISARMED
        if mask is not None:
            sel &= mask
        v = np.broadcast_to(np.asarray(vel_ned_mps, dtype=np.float64), (self.n, 3))
        self.vel_sp[sel] = v[sel]
        if yaw_rad is not None:
            y = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (self.n,))
            self.yaw_sp[sel] = y[sel]
            self.yaw_hold[sel] = False
        self.modes[sel] = Mode.VELOCITY
        self._dirty = True

    def command_positions(self, pos_ned_m: ArrayLike, yaw_rad: ArrayLike | None = None,
                          mask: NDArray[np.bool_] | None = None) -> None:
        """Vectorised `set_position` (no velocity feed-forward): pos (n, 3), yaw (n,) or None."""
        sel = self.modes != Mode.DISARMED
        if mask is not None:
            sel &= mask
        p = np.broadcast_to(np.asarray(pos_ned_m, dtype=np.float64), (self.n, 3))
        self.pos_sp[sel] = p[sel]
        self.vel_ff[sel] = 0.0
        if yaw_rad is not None:
            y = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (self.n,))
            self.yaw_sp[sel] = y[sel]
            self.yaw_hold[sel] = False
        self.modes[sel] = Mode.POSITION
        self._dirty = True

    def _pos_to_vel(self, err_ned_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Position error -> velocity: linear near the setpoint, square root far from it, so
        the vehicle can brake within `brake_accel` (a linear law would ask for more
        deceleration than the tilt limit allows from a long way out, and overshoot)."""
        g, lim = self.gains, self.limits
        kp = g.kp_pos_per_s
        d = np.empty((err_ned_m.shape[0], 2))  # horizontal and vertical distances
        d[:, 0] = np.hypot(err_ned_m[:, 0], err_ned_m[:, 1])
        d[:, 1] = np.abs(err_ned_m[:, 2])
        acc = np.array([lim.brake_accel_xy_mps2, lim.brake_accel_z_mps2])
        d_lin = acc / (kp * kp)
        v = np.where(d > d_lin, np.sqrt(2.0 * acc * np.maximum(d - 0.5 * d_lin, 0.0)), kp * d)
        gain = v / np.maximum(d, 1e-9)
        out = err_ned_m * gain[:, (0, 0, 1)]
        return out

    # --- state transfer (ParallelJSBSimSwarm keeps a mirror of its workers' controllers) --
    def export_rows(self, rows: slice) -> dict[str, NDArray[np.float64]]:
        """Copies of the per-vehicle state of `rows` (commands and internal loop state)."""
        return {name: np.array(getattr(self, name)[rows]) for name in _TRANSFER_FIELDS}

    def import_rows(self, rows: slice, data: dict[str, NDArray[np.float64]], *, dirty: bool) -> None:
        """Overwrite `rows` with `export_rows` output; `dirty`: a command changed, so the
        position loop must run at the next `compute`."""
        for name in _TRANSFER_FIELDS:
            getattr(self, name)[rows] = data[name]
        self._any_ground_mode = bool(self._idle.any() or self._off.any())
        if dirty:
            self._dirty = True

    # --- the hot path -------------------------------------------------------------------
    def compute(self, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                rpy_rad: NDArray[np.float64], rates_frd_radps: NDArray[np.float64],
                on_ground: NDArray[np.bool_]) -> NDArray[np.float64]:
        """Throttles (n, 4), engine order FR, AL, FL, AR, for the states (n, 3)/(n,).

        Call it every `dt_s`. The position/velocity loop runs every `outer_every` calls,
        and at once after any new command; the attitude/rate loops and the mixer run on
        every call.
        """
        self._last_yaw = rpy_rad[:, 2].copy()
        if self._dirty or self._count % self.outer_every == 0:
            self._outer(pos_ned_m, vel_ned_mps, rpy_rad, on_ground)
            self._dirty = False
        self._count += 1
        return self._inner(rpy_rad, rates_frd_radps)

    def _outer(self, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
               rpy_rad: NDArray[np.float64], on_ground: NDArray[np.bool_]) -> None:
        lim, g = self.limits, self.gains
        dt = self.dt_s * self.outer_every
        modes = self.modes
        yaw = rpy_rad[:, 2]
        flying = modes >= _VELOCITY
        pos_mode = modes == _POSITION
        land_mode = modes == _LAND
        any_land = bool(land_mode.any())

        # Position -> velocity.
        if any_land:
            unset = land_mode & np.isnan(self.pos_sp[:, 0])
            self.pos_sp[unset, :2] = pos_ned_m[unset, :2]
        if pos_mode.any():
            vel_des = np.where(pos_mode[:, None], self.vel_ff + self._pos_to_vel(self.pos_sp - pos_ned_m),
                               self.vel_sp)
        else:  # no vehicle in POSITION (cruise): the same values without the position law's dozen calls
            vel_des = self.vel_sp.copy()
        if any_land:
            agl = self.ground_down_m - pos_ned_m[:, 2]
            v_land = np.where(agl > lim.land_slow_alt_m, lim.max_descent_mps, lim.land_speed_mps)
            lv = g.kp_pos_per_s * (self.pos_sp[:, :2] - pos_ned_m[:, :2])
            # Once the gear touches, ask for more descent: the collective drops, the gear
            # takes the weight and contact stays made (wind and gusts would lift it again).
            v_land = np.where(on_ground, 2.0 * lim.land_speed_mps, v_land)
            vel_des[land_mode, :2] = lv[land_mode]
            vel_des[land_mode, 2] = v_land[land_mode]
        sxy = np.hypot(vel_des[:, 0], vel_des[:, 1])
        vel_des[:, :2] *= np.minimum(1.0, lim.max_speed_xy_mps / np.maximum(sxy, 1e-9))[:, None]
        # (np.minimum/np.maximum: np.clip's Python wrapper costs more than the work here)
        vel_des[:, 2] = np.minimum(np.maximum(vel_des[:, 2], -lim.max_climb_mps), lim.max_descent_mps)

        # Velocity -> acceleration (PI).
        err_v = vel_des - vel_ned_mps
        acc = g.kp_vel_per_s * err_v + self.vel_int
        acc[:, 2] = np.minimum(np.maximum(acc[:, 2], -lim.max_accel_up_mps2), lim.max_accel_down_mps2)

        # Acceleration -> thrust direction with the tilt limit: the horizontal part may be at
        # most tan(max_tilt) of the vertical part (which always points up: g - a_z > 0).
        up = af.G_MPS2 - acc[:, 2]
        axy = np.hypot(acc[:, 0], acc[:, 1])
        scale = np.minimum(1.0, up * self._tan_max_tilt / np.maximum(axy, 1e-9))
        ax, ay = acc[:, 0] * scale, acc[:, 1] * scale
        # Integrate only in the air (friction and the gear would wind it up on the ground)
        # and while the horizontal command is not tilt-limited (conditional anti-windup: a
        # saturated acceleration would wind up an overshoot).
        integrate = (flying & ~on_ground & (scale >= 1.0))[:, None]
        self.vel_int += np.where(integrate, g.ki_vel_per_s2 * err_v * dt, 0.0)
        np.maximum(self.vel_int, -g.vel_int_limit_mps2, out=self.vel_int)
        np.minimum(self.vel_int, g.vel_int_limit_mps2, out=self.vel_int)
        # Split in the heading frame of the *actual* yaw: while the vehicle still yaws toward
        # its setpoint, roll and pitch must act along the axes it has now.
        # ZYX Euler: the body z axis in the heading frame is (s th c ph, -s ph, c th c ph).
        cyy, syy = np.cos(yaw), np.sin(yaw)
        f_fwd = cyy * ax + syy * ay
        f_right = -syy * ax + cyy * ay
        fnorm = np.sqrt(f_fwd**2 + f_right**2 + up**2)
        self.att_sp[:, 0] = np.arcsin(f_right / fnorm)  # |f_right| <= fnorm by construction
        self.att_sp[:, 1] = np.arctan2(-f_fwd, up)
        self.att_sp[:, 2] = self.yaw_sp
        self.up_accel = up

        # Touchdown ends LAND: weight on wheels and barely moving vertically for a while.
        if any_land:
            down = land_mode & on_ground & (np.abs(vel_ned_mps[:, 2]) < TOUCHDOWN_MAX_VZ_MPS)
            # A leaky count: a gust lifting a wheel for a frame does not restart it.
            self.touchdown_s = np.where(down, self.touchdown_s + dt, np.maximum(self.touchdown_s - dt, 0.0))
            landed = self.touchdown_s >= TOUCHDOWN_HOLD_S
            if landed.any():
                modes[landed] = _IDLE
                self.vel_int[landed] = 0.0
        self._idle = modes == _IDLE
        self._off = modes == _DISARMED
        self._any_ground_mode = bool(self._idle.any() or self._off.any())

    def _inner(self, rpy_rad: NDArray[np.float64], rates_frd_radps: NDArray[np.float64]) -> NDArray[np.float64]:
        # 200 Hz for every vehicle: each line is one numpy call on (n, k) arrays, whose Python
        # overhead is most of the cost at swarm sizes; constants are precomputed in __init__,
        # and every arithmetic step is the same operation in the same order as written out
        # below (the results are bit for bit those of the plain formulas).
        # Attitude -> Euler-rate demands (P, limited), then through the Euler kinematics to
        # body rates: p = phi' - psi' s th, q = th' c ph + psi' s ph c th, r = -th' s ph + psi' c ph c th.
        e = self.att_sp - rpy_rad
        e[:, 2] = (e[:, 2] + np.pi) % _TWO_PI - np.pi  # wrap_pi
        d = e * self._k_att
        np.maximum(d, self._neg_rate_lim, out=d)
        np.minimum(d, self._rate_lim, out=d)
        s = np.sin(rpy_rad[:, :2])
        c = np.cos(rpy_rad[:, :2])
        sr, sp, cr, cp = s[:, 0], s[:, 1], c[:, 0], c[:, 1]
        d1, d2 = d[:, 1], d[:, 2]
        rates_sp = np.empty_like(d)
        rates_sp[:, 0] = d[:, 0] - d2 * sp
        rates_sp[:, 1] = d1 * cr + d2 * sr * cp
        rates_sp[:, 2] = d2 * cr * cp - d1 * sr
        # Rates -> torques (P with the inertia folded into the gain).
        rates_sp -= rates_frd_radps
        rates_sp *= self._k_rate
        tau = rates_sp
        # Collective: the vertical specific force, tilt-compensated (capped at 60 degrees).
        wrench = np.empty((self.n, 4))
        collective = wrench[:, 0]
        np.divide(af.MASS_KG * self.up_accel, np.maximum(cr * cp, 0.5), out=collective)
        np.maximum(collective, self._min_collective, out=collective)
        np.minimum(collective, self._max_collective, out=collective)
        # Yaw has the least priority: cap it to half of what the collective leaves.
        t_avg = 0.25 * collective
        headroom = np.maximum(np.minimum(t_avg - self._min_thrust, self._max_thrust - t_avg), 0.0)
        yaw_cap = self._yaw_cap_per_headroom * headroom
        wrench[:, 1:3] = tau[:, :2]
        yaw = wrench[:, 3]
        np.maximum(tau[:, 2], -yaw_cap, out=yaw)
        np.minimum(yaw, yaw_cap, out=yaw)
        thrust = wrench @ UNMIX.T
        np.maximum(thrust, self._min_thrust, out=thrust)
        np.minimum(thrust, self._max_thrust, out=thrust)
        cmd: NDArray[np.float64] = _interp(thrust, af.STATIC_THRUST_N, af.THROTTLE_TABLE, None, None)
        if self._any_ground_mode:
            cmd[self._idle] = self.limits.idle_throttle
            cmd[self._off] = 0.0
        self.motor_cmd = cmd
        return cmd
