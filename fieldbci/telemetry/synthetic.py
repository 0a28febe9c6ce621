"""A synthetic trial written at the default log rates, for tests and `fieldbci bench scoring`.

Point-mass kinematics (the vehicle does what it is told), the master's real guidance, the
expert follower law (or followers that hover where they are), the real radio model. It is
no substitute for `fieldbci sim`: it exists so the log format and the scorer can be tested
and timed without the dynamics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from fieldbci.core.frames import ned_to_geodetic
from fieldbci.mission.formation import expert_follower_velocity, formation_settled, slot_errors_m
from fieldbci.mission.guidance import MasterGuidance
from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.radio.compute import compute_cycles
from fieldbci.radio.link import transmit
from fieldbci.telemetry.writer import FlightLog

TRUTH_HZ = 50
CONTROL_HZ = 20


@dataclass(frozen=True)
class SyntheticConfig:
    duration_s: float | None = None  # None: until the mission ends; else loop the spiral
    followers: str = "expert"  # expert | hover
    seed: int = 0
    hover_power_w: float = 180.0


def write_synthetic_trial(path: str | os.PathLike[str], mission: Mission, config: SyntheticConfig | None = None, **log_kwargs: object) -> int:
    """Write a synthetic trial to `path`; returns the number of logged messages."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(cfg.seed)
    n_v, n_f = mission.n_vehicles, mission.n_followers
    offsets = mission.slot_offsets_frd_m()
    guidance = MasterGuidance(mission, 1)
    start = mission.spiral.position_ned(np.array([0.0]))[0]
    yaw0 = float(mission.spiral.heading_rad(np.array([0.0]))[0])
    pos = np.zeros((n_v, 3))
    pos[0] = start
    pos[1:] = slot_positions_ned(start[None], np.array([yaw0]), offsets)[0]
    vel = np.zeros((n_v, 3))
    yaw = np.full(n_v, yaw0)
    yaw_rate = 0.0
    cpu_cycles = compute_cycles(mission.compute.sample_bits, mission.compute.workload_cycles_per_bit)
    dt_ns = 1_000_000_000 // TRUTH_HZ
    ctrl_every = TRUTH_HZ // CONTROL_HZ if TRUTH_HZ % CONTROL_HZ == 0 else 2
    radio_every_ns = int(1e9 / mission.radio.broadcast_hz)
    end_ns = None if cfg.duration_s is None else int(cfg.duration_s * 1e9)
    cmd = np.zeros((n_v, 3))
    fl = FlightLog.create(path, mission=mission, seed=cfg.seed, source="test", policy_algo=cfg.followers, **log_kwargs)  # type: ignore[arg-type]
    with fl:
        fl.mission(0, "cruise_start")
        t_ns, step, next_radio = 0, 0, 0
        done_at = None
        while True:
            if step % ctrl_every == 0:
                dt_c = ctrl_every / TRUTH_HZ
                errs = slot_errors_m(pos[0][None], yaw[:1], pos[None, 1:], offsets)
                settled = formation_settled(errs, mission.path.settle_tolerance_m)
                out = guidance.step(t_ns / 1e9, dt_c, pos[0][None], settled)
                if out.hover_started[0]:
                    fl.mission(t_ns, "hover_start", hover_index=int(out.hover_index[0]))
                if out.hover_ended[0]:
                    fl.mission(t_ns, "hover_end", hover_index=int(out.hover_index[0]) - 1)
                new_yaw = float(out.yaw_cmd_rad[0])
                yaw_rate = float(out.yaw_rate_cmd_radps[0])
                cmd[0] = out.vel_cmd_ned_mps[0]
                if cfg.followers == "expert":
                    cmd[1:] = expert_follower_velocity(pos[0][None], yaw[:1], np.array([yaw_rate]), cmd[:1], pos[None, 1:], offsets)[0]
                else:
                    cmd[1:] = 0.0
                for k in range(n_v):
                    fl.setpoint(t_ns, k, cmd[k], yaw_rad=new_yaw, yaw_rate_radps=yaw_rate if k == 0 else None)
                    fl.policy(t_ns, k, cmd[k], obs_age_s=0.05, belief_norm=1.0, compute_cycles=float(cpu_cycles))
                yaw[:] = new_yaw
                if out.finished[0] and done_at is None:
                    fl.mission(t_ns, "cruise_end")
                    done_at = t_ns
                    if end_ns is None:
                        break
                    guidance.reset()  # loop the spiral for long benchmark logs
                    done_at = None
                    fl.mission(t_ns, "cruise_start")
            if t_ns >= next_radio:
                d = np.linalg.norm(pos[1:] - pos[0], axis=1)
                tx = transmit(d, mission.radio, rng)
                for i in range(n_f):
                    fl.radio(t_ns, 0, i + 1, distance_m=float(d[i]), sinr_db=float(tx.sinr_db[i]), delivered=bool(tx.delivered[i]),
                             delay_s=float(tx.delay_s[i]), bits=tx.bits, energy_j=float(tx.energy_j[i]))
                next_radio += radio_every_ns
            vel[:] = cmd
            state = SimpleNamespace(
                pos_ned_m=pos, vel_ned_mps=vel, rpy_rad=np.column_stack([np.zeros(n_v), np.zeros(n_v), yaw]),
                rates_frd_radps=np.zeros((n_v, 3)), motor_cmd=np.full((n_v, 4), 0.5),
                propulsion_power_w=np.full(n_v, cfg.hover_power_w), on_ground=np.zeros(n_v, dtype=bool),
                geodetic=ned_to_geodetic(mission.home, pos),
            )
            for k in range(n_v):
                fl.truth(t_ns, k, state)
            pos = pos + vel / TRUTH_HZ
            t_ns += dt_ns
            step += 1
            if end_ns is not None and t_ns > end_ns:
                break
        fl.mission(t_ns, "landed")
    return fl.messages_written
