"""The formation POMDP, vectorised over E environments x N followers (numpy).

One control step is `1 / CONTROL_HZ` = 0.05 s. In each step:

1. the followers' velocity setpoints (the actions) and the master's guidance command are
   applied to a point-mass model of every vehicle: the closed-loop velocity response of
   the flight controller, a first-order lag (`vel_tau_s`) with horizontal and vertical
   acceleration limits (the tilt limit), plus gusts (a first-order Gauss-Markov velocity
   disturbance per vehicle; a steady wind is rejected by the controller's integrator and
   is left out). The JSBSim rigid body at 400 Hz is ~20x slower per control step than
   needed here, so this model stands in for it; `fieldbci bench learning` reports its gap;
2. the master's guidance (`MasterGuidance`) advances and yields the next command: the action
   the followers imitate;
3. at `radio.broadcast_hz` the master broadcasts its state and command through the world's
   one radio channel (`fieldbci.radio.channel`, the same as the headless runner's and the
   SITL trial's, seeded [seed, RADIO_STREAM]): SINR outage (Rayleigh fading, lost below the
   threshold, delayed by bits / R), the mission's `radio.extra_loss` (composed with
   `extra_loss_prob`), bursts, latency and jitter. A delivered message becomes visible once
   its delay has passed; each follower keeps the newest-sent visible one, with its age in
   the observation;
4. navigation estimates (`fieldbci.dynamics.sensors.NavErrorModel`, the world's one model):
   each vehicle's position error is Gauss-Markov (`gps_noise_m`, `pos_error_tau_s`), its
   velocity noise white; followers observe their own estimates, and the master broadcasts
   its estimate of itself, as in the headless runner and SITL;
5. observation (`fieldbci.learning.obs`), privileged expert action (master TRUE state and
   command), slot errors and the scorer's imitation-hit rule.

Episodes have a fixed horizon (`horizon_steps`), no early termination; finished
environments reset automatically (the returned `obs` is then the new episode's first,
`final_obs` the last of the old). Starts are randomised along the spiral and off-slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import wrap_pi
from fieldbci.core.rates import CONTROL_HZ
from fieldbci.core.units import NS_PER_S
from fieldbci.dynamics.sensors import NavErrorModel
from fieldbci.learning.env_config import FAR_START_VERTICAL, EnvConfig
from fieldbci.learning.obs import build_obs, obs_dim
from fieldbci.mission.formation import (
    expert_follower_velocity,
    formation_settled,
    rigid_slot_velocity_ned_mps,
    slot_errors_m,
)
from fieldbci.mission.guidance import MasterGuidance, Phase
from fieldbci.mission.loader import Mission
from fieldbci.mission.predict import FlightPlan
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.radio.channel import RADIO_STREAM, Channel

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class StepResult:
    """One vectorised step. Shapes: E envs, N followers."""

    obs: F32  # (E, N, obs_dim) after the step (first obs of the next episode where done)
    expert_action: F32  # (E, N, 3) privileged expert's action for `obs`
    master_cmd: F32  # (E, 3) master commanded velocity for the state of `obs`
    slot_error_m: F32  # (E, N) true distance to the slot after the step
    done: NDArray[np.bool_]  # (E,) the horizon was reached (and the env was reset)
    imitation_hit: NDArray[np.bool_]  # (E, N) the action just taken scored +1 (scorer's rule)
    final_obs: F32  # (E, N, obs_dim) last obs of the finished episode where done, else == obs


class FormationEnv:
    """The formation POMDP over `mission`, vectorised over `config.n_envs` environments.

    One actor is shared by all followers; they differ by the slot offset in their
    observation. Actions: (E, N, 3) float32 velocity setpoints NED (m/s), clipped to
    `max_speed_mps`. Use `last_action` (E, N, 3) as the previous action of a recurrent
    policy (zeros at an episode's start).
    """

    def __init__(self, mission: Mission, config: EnvConfig | None = None) -> None:
        self.mission = mission
        self.config = config or EnvConfig()
        c = self.config
        self.n_envs = c.n_envs
        self.n_followers = mission.n_followers
        self.obs_dim = obs_dim(c.obs)
        self.act_dim = 3
        self.dt_s = 1.0 / CONTROL_HZ
        self.offsets_frd_m = mission.slot_offsets_frd_m()
        self.rng = np.random.default_rng(c.seed)
        self.guidance = MasterGuidance(mission, c.n_envs)
        self.broadcast_period_s = 1.0 / mission.radio.broadcast_hz
        self.tol_mps = mission.scoring.action_tolerance_mps
        # The scorer's window: the master's commands of the last `action_delay_s`, now included.
        self.hist_len = max(1, round(mission.scoring.action_delay_s * CONTROL_HZ)) + 1
        self.gust_std_base = mission.environment.gust_std_mps
        e, n = c.n_envs, self.n_followers
        self.t_s = np.zeros(e)
        self.step_count = np.zeros(e, dtype=np.int64)
        self.next_broadcast_s = np.zeros(e)
        self.m_pos = np.zeros((e, 3))
        self.m_vel = np.zeros((e, 3))
        self.m_yaw = np.zeros(e)
        self.m_yaw_rate = np.zeros(e)
        self.m_cmd = np.zeros((e, 3))
        self.m_yaw_cmd = np.zeros(e)
        self.m_phase = np.zeros(e, dtype=np.int64)
        self.f_pos = np.zeros((e, n, 3))
        self.f_vel = np.zeros((e, n, 3))
        self.gust = np.zeros((e, n + 1, 3))
        self.acc = np.zeros((e, n + 1, 3))  # vehicles' accelerations, master first
        self.gust_std = np.zeros(e)
        self.cmd_hist = np.zeros((e, self.hist_len, 3))
        # The scorer's correct actions over the same window: each follower's rigid-slot velocity.
        self.m_yaw_rate_cmd = np.zeros(e)
        self.correct_hist = np.zeros((e, self.hist_len, n, 3))
        self.hist_pos = 0
        # The master's broadcast as each link carries it (the follower's view of the master).
        self.radio = mission.radio
        if c.extra_loss_prob > 0.0:
            both = 1.0 - (1.0 - mission.radio.extra_loss) * (1.0 - c.extra_loss_prob)
            self.radio = mission.radio.model_copy(update={"extra_loss": both})
        self.channel = Channel(self.radio, (e, n), [c.seed, RADIO_STREAM], payload={
            "pos": ((3,), np.float64), "vel": ((3,), np.float64), "yaw": ((), np.float64),
            "cmd": ((3,), np.float64), "phase": ((), np.int64),
            "path_s": ((), np.float64), "path_v": ((), np.float64), "hover": ((), np.int64),
            "hover_t": ((), np.float64),
        })
        # The flight plan every follower carries (used by the `plan` observation).
        self.plan = FlightPlan.from_mission(mission)
        sens = mission.sensors
        # Every vehicle's own navigation estimate (master first): the world's one error model,
        # the same the headless runner and the SITL shim apply.
        self.nav = NavErrorModel(
            (e, n + 1), gps_noise_m=sens.gps_noise_m, vel_noise_mps=sens.vel_noise_mps,
            tau_s=sens.pos_error_tau_s, rng=self.rng,
        )
        self.last_action = np.zeros((e, n, 3), dtype=np.float32)
        self._obs = np.zeros((e, n, self.obs_dim), dtype=np.float32)
        self._expert = np.zeros((e, n, 3), dtype=np.float32)
        self.blackout_left_s = np.zeros((e, n))  # per link: how long it stays deaf (blackout_rate_hz)
        self.blackout_pending_s = np.zeros((e, n))  # deaf for this long once it has a broadcast
        self._blackouts_on = c.blackout_rate_hz > 0.0 or c.start_blackout_fraction > 0.0
        self.obs_age_s = np.full((e, n), np.inf)
        self._err_cache: F64 | None = None

    # ------------------------------------------------------------------ reset
    def reset(self) -> F32:
        """Reset every environment; returns the first observations (E, N, obs_dim)."""
        self._reset_mask(np.ones(self.n_envs, dtype=bool))
        return self._obs.copy()

    def _reset_mask(self, mask: NDArray[np.bool_]) -> None:
        c, rng = self.config, self.rng
        k = int(mask.sum())
        if k == 0:
            return
        n = self.n_followers
        g = self.guidance
        g.reset(mask, 0.0)
        length = self.mission.spiral.length_m
        s0 = rng.uniform(0.0, length, size=k) if c.random_start else np.zeros(k)
        g.s_m[mask] = s0
        g.hover_index[mask] = np.searchsorted(g.hover_s_m, s0 - 1e-9)
        pos0 = self.mission.spiral.position_ned(s0).reshape(k, 3)
        tan0 = self.mission.spiral.tangent_ned(s0).reshape(k, 3)
        yaw0 = np.arctan2(tan0[:, 1], tan0[:, 0])
        self.t_s[mask] = 0.0
        self.step_count[mask] = 0
        self.next_broadcast_s[mask] = 0.0
        self.m_pos[mask] = pos0
        self.m_vel[mask] = 0.0
        self.m_yaw[mask] = yaw0
        self.m_yaw_rate[mask] = 0.0
        slots = slot_positions_ned(pos0, yaw0, self.offsets_frd_m)  # (k, N, 3)
        f_pos = slots + rng.normal(0.0, c.start_offslot_std_m, size=(k, n, 3))
        if c.far_start_fraction > 0.0:  # drawn only when asked: older configs keep their streams
            far = rng.random((k, n)) < c.far_start_fraction
            away = rng.normal(size=(k, n, 3))
            away[..., 2] *= FAR_START_VERTICAL
            away *= rng.uniform(0.0, c.far_start_max_m, size=(k, n, 1)) / np.maximum(
                np.linalg.norm(away, axis=-1, keepdims=True), 1e-9)
            f_pos = np.where(far[..., None], slots + away, f_pos)
        self.f_pos[mask] = f_pos
        self.f_vel[mask] = rng.normal(0.0, c.start_vel_std_mps, size=(k, n, 3))
        self.acc[mask] = 0.0
        self._err_cache = None
        self.gust_std[mask] = self.gust_std_base + rng.uniform(0.0, c.gust_std_max_mps, size=k)
        self.gust[mask] = rng.normal(size=(k, n + 1, 3)) * self.gust_std[mask][:, None, None]
        self.channel.clear(mask[:, None])
        self.blackout_left_s[mask] = 0.0
        if c.start_blackout_fraction > 0.0:  # drawn only when asked: older configs keep their streams
            deaf = rng.random((k, n)) < c.start_blackout_fraction
            self.blackout_pending_s[mask] = np.where(deaf, rng.uniform(1.0, c.blackout_max_s, size=(k, n)), 0.0)
        self.nav.reset(np.repeat(mask[:, None], n + 1, axis=1))
        self.last_action[mask] = 0.0
        self._guide(mask, self.dt_s)
        self.cmd_hist[mask] = self.m_cmd[mask][:, None, :]
        self.correct_hist[mask] = self._correct_action()[mask][:, None]
        self._broadcast(mask)
        self._observe(mask)

    # ------------------------------------------------------------------ step
    def step(self, action: NDArray[np.floating]) -> StepResult:
        """Apply (E, N, 3) velocity setpoints for one control step; see the module docstring."""
        a = np.asarray(action, dtype=np.float64)
        e, n = self.n_envs, self.n_followers
        if a.shape != (e, n, 3):
            raise ValueError(f"action shape {a.shape}, expected {(e, n, 3)}")
        a = np.nan_to_num(a)
        speed = _norm(a)[..., None]
        a = a * np.minimum(1.0, self.config.max_speed_mps / np.maximum(speed, 1e-9))

        hit = self._imitation_hit(a)
        self._physics(a)
        self.nav.step(self.dt_s)
        self.t_s += self.dt_s
        self.step_count += 1
        every = np.ones(e, dtype=bool)
        self._guide(every, self.dt_s)
        self.hist_pos = (self.hist_pos + 1) % self.hist_len
        self.cmd_hist[:, self.hist_pos] = self.m_cmd
        self.correct_hist[:, self.hist_pos] = self._correct_action()
        if self._blackouts_on:  # drawn only when asked: older configs keep their streams
            self._blackouts()
        self._broadcast(every)
        self.last_action = a.astype(np.float32)
        self._observe(every)
        err = self._slot_errors().astype(np.float32)
        done = self.step_count >= self.config.horizon_steps
        final_obs = self._obs.copy()
        expert = self._expert.copy()
        cmd = self.m_cmd.astype(np.float32)
        if done.any():
            self._reset_mask(done)
            expert[done] = self._expert[done]
            cmd[done] = self.m_cmd[done]
        return StepResult(
            obs=self._obs.copy(), expert_action=expert, master_cmd=cmd, slot_error_m=err,
            done=done, imitation_hit=hit, final_obs=final_obs,
        )

    @property
    def expert_action(self) -> F32:
        """(E, N, 3) the privileged expert's action for the current observation."""
        return self._expert.copy()

    @property
    def master_cmd(self) -> F32:
        """(E, 3) the master's command now (what the followers should imitate)."""
        return self.m_cmd.astype(np.float32)

    # ------------------------------------------------------------------ parts
    def _imitation_hit(self, a: F64) -> NDArray[np.bool_]:
        """+1 where the action is within tolerance of the follower's correct action (rigid-slot
        velocity) at some instant of the last `action_delay_s` (the scorer's reward rule)."""
        d = a[:, None] - self.correct_hist  # (E, H, N, 3)
        return np.einsum("ehnk,ehnk->ehn", d, d).min(axis=1) <= self.tol_mps**2

    def _imitation_hit_master_cmd(self, a: F64) -> NDArray[np.bool_]:
        """The paper-literal variant, against the master's raw command (`..._master_cmd`)."""
        # |a - c|^2 = |a|^2 + |c|^2 - 2 a.c over the window, as one batched matmul (E, N, H).
        h = self.cmd_hist
        d2 = (np.einsum("enk,enk->en", a, a)[:, :, None] + np.einsum("ehk,ehk->eh", h, h)[:, None, :]
              - 2.0 * np.matmul(a, h.transpose(0, 2, 1)))
        return d2.min(axis=-1) <= self.tol_mps**2

    def _correct_action(self) -> F64:
        """(E, N, 3) each follower's rigid-slot velocity for the command just issued."""
        return rigid_slot_velocity_ned_mps(self.m_cmd, self.m_yaw_rate_cmd, self.m_yaw, self.offsets_frd_m)

    def _physics(self, a: F64) -> None:
        c, dt = self.config, self.dt_s
        # Gauss-Markov gusts: exact discretisation keeps the stationary std at gust_std.
        phi = np.exp(-dt / c.gust_tau_s)
        sig = self.gust_std[:, None, None] * np.sqrt(1.0 - phi * phi)
        self.gust = phi * self.gust + sig * self.rng.normal(size=self.gust.shape)
        cmd = np.concatenate([self.m_cmd[:, None, :], a], axis=1)  # (E, N+1, 3), master first
        pos = np.concatenate([self.m_pos[:, None, :], self.f_pos], axis=1)
        vel = np.concatenate([self.m_vel[:, None, :], self.f_vel], axis=1)
        pos, new_vel, self.acc = point_mass_step(
            pos, vel, self.acc, cmd, dt, c, accel_dist_mps2=c.gust_coupling_per_s * self.gust
        )
        self.m_pos, self.f_pos = pos[:, 0], pos[:, 1:]
        self.m_vel, self.f_vel = new_vel[:, 0], new_vel[:, 1:]
        # Master heading: first-order toward the guidance yaw, rate limited.
        err = wrap_pi(self.m_yaw_cmd - self.m_yaw)
        rate = np.clip(err * (1.0 - np.exp(-dt / c.yaw_tau_s)) / dt, -c.max_yaw_rate_radps, c.max_yaw_rate_radps)
        self.m_yaw = wrap_pi(self.m_yaw + rate * dt)
        self.m_yaw_rate = rate
        self._err_cache = None

    def _guide(self, mask: NDArray[np.bool_], dt_s: float) -> None:
        """Advance the master's guidance by `dt_s` where `mask` and read its command.

        Each call yields the command for the coming control step (at a reset: the first).
        `MasterGuidance` steps all its trials at once; for a partial (auto-)reset the state
        of the other trials is restored afterwards, so they do not move twice.
        """
        g = self.guidance
        settled = formation_settled(self._slot_errors(), self.mission.path.settle_tolerance_m)
        partial = not bool(mask.all())
        snap = {k: np.copy(getattr(g, k)) for k in _GUIDANCE_STATE} if partial else {}
        # The master steers by its own navigation estimate, as it does in SITL and in the
        # headless runner: its true path wobbles with the estimate's error, its command too.
        out = g.step(self.t_s, dt_s, self.m_pos + self.nav.pos_err_m[:, 0], settled)
        if partial:
            keep = ~mask
            for k, old in snap.items():
                getattr(g, k)[keep] = old[keep]
        self.m_cmd[mask] = out.vel_cmd_ned_mps[mask]
        self.m_yaw_rate_cmd[mask] = out.yaw_rate_cmd_radps[mask]
        self.m_yaw_cmd[mask] = out.yaw_cmd_rad[mask]
        self.m_phase[mask] = out.phase[mask]

    def _slot_errors(self) -> F64:
        """(E, N) true slot errors now; cached until the vehicles move."""
        if self._err_cache is None:
            self._err_cache = slot_errors_m(self.m_pos, self.m_yaw, self.f_pos, self.offsets_frd_m)
        return self._err_cache

    @property
    def n_sent(self) -> NDArray[np.int64]:
        """(E, N) broadcasts sent per link since construction."""
        return self.channel.sent

    @property
    def n_delivered(self) -> NDArray[np.int64]:
        """(E, N) broadcasts the channel delivered per link since construction."""
        return self.channel.delivered

    def _t_ns(self) -> NDArray[np.int64]:
        """(E, 1) each env's clock in integer ns, the channel's time."""
        return np.round(self.t_s * NS_PER_S).astype(np.int64)[:, None]

    def _blackouts(self) -> None:
        """Count the running blackouts down, begin the start blackouts of links that now have a
        broadcast (`start_blackout_fraction`) and start new ones (`blackout_rate_hz`)."""
        c, left = self.config, self.blackout_left_s
        np.maximum(left - self.dt_s, 0.0, out=left)
        if c.start_blackout_fraction > 0.0:  # a start blackout begins once the link has a broadcast
            begin = (self.blackout_pending_s > 0.0) & self.channel.has
            left[begin] = self.blackout_pending_s[begin]
            self.blackout_pending_s[begin] = 0.0
        if c.blackout_rate_hz > 0.0:
            start = (left <= 0.0) & (self.rng.random(left.shape) < c.blackout_rate_hz * self.dt_s)
            left[start] = self.rng.uniform(1.0, c.blackout_max_s, size=int(start.sum()))

    def _broadcast(self, mask: NDArray[np.bool_]) -> None:
        """Where a broadcast is due, send the master's state to every follower through the radio."""
        ch = self.channel
        ch.release(self._t_ns())
        due = mask & (self.t_s >= self.next_broadcast_s - 1e-9)
        if not due.any():
            return
        n = self.n_followers
        dist = _norm(self.f_pos[due] - self.m_pos[due][:, None, :])  # (k, N)

        def per_link(x: NDArray[np.generic]) -> NDArray[np.generic]:
            return np.repeat(x[due], n, axis=0)  # (k N, ...): the due links in C order

        # The master broadcasts what it believes of itself: its own estimate.
        payload = {
            "pos": per_link(self.m_pos + self.nav.pos_err_m[:, 0]),
            "vel": per_link(self.m_vel + self.nav.vel_err_mps[:, 0]),
            "yaw": per_link(self.m_yaw), "cmd": per_link(self.m_cmd), "phase": per_link(self.m_phase),
            "path_s": per_link(self.guidance.s_m), "path_v": per_link(self.guidance.speed_mps),
            "hover": per_link(self.guidance.hover_index),
            "hover_t": per_link(np.where(self.guidance.phase == Phase.HOVER, self.guidance.t_s - self.guidance.hover_t0_s, 0.0)),
        }
        if self._blackouts_on:
            ch.send(self._t_ns(), dist.ravel(), where=due[:, None], payload=payload,
                    blackout=(self.blackout_left_s[due] > 0.0).ravel())
        else:
            ch.send(self._t_ns(), dist.ravel(), where=due[:, None], payload=payload)
        self.next_broadcast_s[due] += self.broadcast_period_s

    def _observe(self, mask: NDArray[np.bool_]) -> None:
        """Sensors, observation and expert action; written for the envs in `mask`."""
        ch = self.channel
        ch.release(self._t_ns())
        nav = self.nav
        gps = self.f_pos + nav.pos_err_m[:, 1:]
        vel = self.f_vel + nav.vel_err_mps[:, 1:]
        b, has = ch.newest, ch.has
        age = self.t_s[:, None] - ch.newest_sent_ns / NS_PER_S
        obs = build_obs(
            self.config.obs, gps, vel, b["pos"], b["vel"], b["yaw"], b["cmd"], b["phase"], has, age,
            self.offsets_frd_m, plan=self.plan, bc_path_s_m=b["path_s"], bc_path_speed_mps=b["path_v"],
            bc_hover_index=b["hover"], bc_hover_elapsed_s=b["hover_t"],
        )
        m_pos, f_pos = self.m_pos, self.f_pos
        if self.config.expert_source == "telemetry":
            m_pos, f_pos = self.m_pos + nav.pos_err_m[:, 0], gps
        expert = expert_follower_velocity(
            m_pos, self.m_yaw, self.m_yaw_rate, self.m_cmd, f_pos, self.offsets_frd_m,
            self.config.max_speed_mps,
        ).astype(np.float32)
        if mask.all():
            self._obs, self._expert = obs, expert
        else:
            self._obs[mask] = obs[mask]
            self._expert[mask] = expert[mask]
        self.obs_age_s = np.where(has, age, np.inf)

    def radio_loss_fraction(self) -> float:
        """Measured fraction of broadcasts lost over all links since construction."""
        sent = int(self.n_sent.sum())
        return 1.0 - self.channel.delivery_ratio if sent else float("nan")

    def expected_loss_fraction(self) -> float:
        """Mean SINR outage probability (eqs. 6-7) of the links at the instants broadcasts were sent."""
        sent = int(self.n_sent.sum())
        return float(self.channel.expected_outage_sum.sum()) / sent if sent else float("nan")


def point_mass_step(
    pos_ned_m: F64, vel_ned_mps: F64, acc_ned_mps2: F64, cmd_ned_mps: F64, dt_s: float, cfg: EnvConfig,
    accel_dist_mps2: F64 | None = None, substeps: int = 2,
) -> tuple[F64, F64, F64]:
    """One control step of the closed-loop point-mass model, any leading shape (..., 3).

    The flight controller's velocity loop, as a second-order response: the commanded
    velocity is limited (climb and descent speed), the desired acceleration is
    (cmd - v) / `vel_tau_s` limited by the horizontal (tilt) and vertical acceleration
    limits, and the actual acceleration follows it with the attitude loop's lag
    `accel_tau_s` (what makes a real multicopter start late). Returns (pos, vel, acc).
    """
    cmd = cmd_ned_mps.copy()
    cmd[..., 2] = np.clip(cmd[..., 2], -cfg.max_climb_mps, cfg.max_descent_mps)
    h = dt_s / substeps
    beta = np.exp(-h / cfg.accel_tau_s)
    lim_xy, lim_z = cfg.max_accel_xy_mps2, cfg.max_accel_z_mps2
    pos, vel, acc = pos_ned_m, vel_ned_mps, acc_ned_mps2
    for _ in range(substeps):
        a_des = (cmd - vel) / cfg.vel_tau_s
        nxy = _norm(a_des[..., :2])[..., None]
        a_des[..., :2] *= np.minimum(1.0, lim_xy / np.maximum(nxy, 1e-9))
        a_des[..., 2] = np.clip(a_des[..., 2], -lim_z, lim_z)
        new_acc = a_des + (acc - a_des) * beta
        if accel_dist_mps2 is not None:
            new_acc = new_acc + accel_dist_mps2 * (1.0 - beta)
        new_vel = vel + 0.5 * (acc + new_acc) * h
        pos = pos + 0.5 * (vel + new_vel) * h
        vel, acc = new_vel, new_acc
    return pos, vel, acc


def _norm(x: F64) -> F64:
    """Euclidean norm over the last axis (faster than np.linalg.norm for size-3 vectors)."""
    return np.sqrt(np.einsum("...k,...k->...", x, x))


_GUIDANCE_STATE = ("s_m", "speed_mps", "phase", "hover_index", "hover_t0_s", "t_s")
