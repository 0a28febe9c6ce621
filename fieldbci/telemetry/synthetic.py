"""A synthetic trial written at the world's log rates, for tests and `fieldbci bench scoring`.

Point-mass kinematics (each vehicle flies exactly the velocity it was told), with the world's
own pieces for everything else: the master's guidance (`mission.guidance.MasterGuidance`)
and the expert follower law (`mission.formation`) stepped at `core.rates.CONTROL_HZ` (20 Hz),
truth logged at `core.rates.TRUTH_LOG_HZ` (50 Hz), the master's broadcasts through the
radio channel (`radio.channel.Channel`) at the mission's `radio.broadcast_hz`. Each of the
three runs on its own grid of integer sim-time nanoseconds, so none is rounded to another's
period. It is no substitute for `fieldbci sim`: it exists so the log format and the scorer
can be tested and timed without the dynamics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import ned_to_geodetic
from fieldbci.core.rates import CONTROL_DT_NS, TRUTH_LOG_DT_NS
from fieldbci.core.units import ns_to_s, s_to_ns
from fieldbci.mission.formation import expert_follower_velocity, formation_settled, slot_errors_m
from fieldbci.mission.guidance import MasterGuidance
from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.radio.broadcast import log_packets
from fieldbci.radio.channel import Channel
from fieldbci.radio.compute import compute_cycles
from fieldbci.telemetry.writer import FlightLog


@dataclass(frozen=True)
class SyntheticConfig:
    duration_s: float | None = None  # None: until the mission ends; else loop the spiral
    followers: str = "expert"  # expert | hover
    seed: int = 0
    hover_power_w: float = 180.0


class _World:
    """The kinematic swarm and what the log needs of it; `control`, `broadcast`, `log_truth` at their rates."""

    def __init__(self, mission: Mission, cfg: SyntheticConfig, fl: FlightLog) -> None:
        self.m, self.cfg, self.fl = mission, cfg, fl
        self.channel = Channel(mission.radio, mission.n_followers, cfg.seed)  # the world's one link
        n = mission.n_vehicles
        self.offsets = mission.slot_offsets_frd_m()
        self.guidance = MasterGuidance(mission, 1)
        start = mission.spiral.position_ned(np.array([0.0]))[0]
        yaw0 = float(mission.spiral.heading_rad(np.array([0.0]))[0])
        self.pos: NDArray[np.float64] = np.zeros((n, 3))
        self.pos[0] = start
        self.pos[1:] = slot_positions_ned(start[None], np.array([yaw0]), self.offsets)[0]
        self.vel: NDArray[np.float64] = np.zeros((n, 3))
        self.yaw: NDArray[np.float64] = np.full(n, yaw0)
        self.cpu_cycles = float(compute_cycles(mission.compute.sample_bits,
                                               mission.compute.workload_cycles_per_bit))

    def control(self, t_ns: int) -> bool:
        """One 20 Hz step of the master's guidance and the followers' law; True once the spiral is done."""
        m, fl, pos, yaw = self.m, self.fl, self.pos, self.yaw
        dt_s = ns_to_s(CONTROL_DT_NS)
        errs = slot_errors_m(pos[0][None], yaw[:1], pos[None, 1:], self.offsets)
        settled = formation_settled(errs, m.path.settle_tolerance_m)
        out = self.guidance.step(ns_to_s(t_ns), dt_s, pos[0][None], settled)
        if out.hover_started[0]:
            fl.mission(t_ns, "hover_start", hover_index=int(out.hover_index[0]))
        if out.hover_ended[0]:
            fl.mission(t_ns, "hover_end", hover_index=int(out.hover_index[0]) - 1)
        new_yaw = float(out.yaw_cmd_rad[0])
        yaw_rate = float(out.yaw_rate_cmd_radps[0])
        cmd = np.zeros_like(self.vel)
        cmd[0] = out.vel_cmd_ned_mps[0]
        if self.cfg.followers == "expert":
            cmd[1:] = expert_follower_velocity(pos[0][None], yaw[:1], np.array([yaw_rate]), cmd[:1],
                                               pos[None, 1:], self.offsets)[0]
        for k in range(m.n_vehicles):
            fl.setpoint(t_ns, k, cmd[k], yaw_rad=new_yaw, yaw_rate_radps=yaw_rate if k == 0 else None)
            fl.policy(t_ns, k, cmd[k], obs_age_s=0.05, belief_norm=1.0, compute_cycles=self.cpu_cycles)
        yaw[:] = new_yaw
        self.vel[:] = cmd
        return bool(out.finished[0])

    def broadcast(self, t_ns: int) -> None:
        """The master's state broadcast to every follower, through the radio link model."""
        d = np.linalg.norm(self.pos[1:] - self.pos[0], axis=1)
        log_packets(self.fl, t_ns, self.channel.send(t_ns, d))

    def log_truth(self, t_ns: int) -> None:
        n = self.m.n_vehicles
        state = SimpleNamespace(
            pos_ned_m=self.pos, vel_ned_mps=self.vel,
            rpy_rad=np.column_stack([np.zeros(n), np.zeros(n), self.yaw]),
            rates_frd_radps=np.zeros((n, 3)), motor_cmd=np.full((n, 4), 0.5),
            propulsion_power_w=np.full(n, self.cfg.hover_power_w), on_ground=np.zeros(n, dtype=bool),
            geodetic=ned_to_geodetic(self.m.home, self.pos),
        )
        for k in range(n):
            self.fl.truth(t_ns, k, state)


def write_synthetic_trial(path: str | os.PathLike[str], mission: Mission, config: SyntheticConfig | None = None,
                          **log_kwargs: object) -> int:
    """Write a synthetic trial to `path`; returns the number of logged messages."""
    cfg = config or SyntheticConfig()
    radio_dt_ns = s_to_ns(1.0 / mission.radio.broadcast_hz)
    end_ns = None if cfg.duration_s is None else s_to_ns(cfg.duration_s)
    fl = FlightLog.create(path, mission=mission, seed=cfg.seed, source="test", policy_algo=cfg.followers,
                          **log_kwargs)  # type: ignore[arg-type]
    with fl:
        world = _World(mission, cfg, fl)
        fl.mission(0, "cruise_start")
        t_ns = next_ctrl = next_radio = next_truth = 0
        while True:
            t_next = min(next_ctrl, next_radio, next_truth)
            world.pos += world.vel * ns_to_s(t_next - t_ns)  # the commanded velocity, flown exactly
            t_ns = t_next
            if end_ns is not None and t_ns > end_ns:
                break
            if t_ns == next_ctrl:
                next_ctrl += CONTROL_DT_NS
                if world.control(t_ns):
                    fl.mission(t_ns, "cruise_end")
                    if end_ns is None:
                        break
                    world.guidance.reset()  # loop the spiral for long benchmark logs
                    fl.mission(t_ns, "cruise_start")
            if t_ns == next_radio:
                next_radio += radio_dt_ns
                world.broadcast(t_ns)
            if t_ns == next_truth:
                next_truth += TRUTH_LOG_DT_NS
                world.log_truth(t_ns)
        fl.mission(t_ns, "landed")
    return fl.messages_written
