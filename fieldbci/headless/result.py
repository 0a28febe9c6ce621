"""What a headless trial measured: slot errors, separation, link, energy, timing.

Slot errors are sampled at 50 Hz against the master's *true* pose (the paper's average
relative position error): over the cruise (guidance phase CRUISE) and over the whole
guided mission (cruise start to cruise end, hovers included). Separation is checked at
every 50 Hz sample of the whole flight, ground to ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.units import ns_to_s
from fieldbci.dynamics.state import SwarmState
from fieldbci.mission.formation import slot_errors_m
from fieldbci.mission.guidance import Phase
from fieldbci.mission.loader import Mission
from fieldbci.radio.broadcast import BroadcastLinks

SAMPLE_DT_S = 0.02


@dataclass(frozen=True)
class HeadlessResult:
    """One trial's figures; per-follower arrays have shape (N,), per-vehicle (N + 1,)."""

    mission_name: str
    policy: str
    seed: int
    completed: bool  # the guidance finished the path and every vehicle landed
    sim_s: float
    wall_s: float
    cpu_s: float  # process CPU time (all threads: the log writer's too)
    completion_s: float  # cruise start to cruise end (nan if the cruise did not finish)
    slot_error_mean_cruise_m: NDArray[np.float64]
    slot_error_max_cruise_m: NDArray[np.float64]
    slot_error_mean_mission_m: NDArray[np.float64]
    slot_error_max_mission_m: NDArray[np.float64]
    master_track_error_mean_m: float  # master vs its guidance reference, during the cruise
    master_track_error_max_m: float
    min_separation_m: float
    min_separation_pair: tuple[int, int]
    min_separation_t_s: float
    separation_violation_s: float  # time with some pair closer than min_separation_m
    broadcasts: int  # link transmissions (one broadcast to N followers counts N)
    delivery_ratio: float
    mean_delay_s: float
    comm_energy_j: float
    propulsion_energy_j: NDArray[np.float64]

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")

    @property
    def mean_slot_error_cruise_m(self) -> float:
        return float(np.mean(self.slot_error_mean_cruise_m))

    @property
    def mean_slot_error_mission_m(self) -> float:
        return float(np.mean(self.slot_error_mean_mission_m))

    def summary_lines(self) -> list[str]:
        lines = [
            f"{'vehicle':<10}{'cruise mean':>12}{'cruise max':>12}{'mission mean':>14}{'mission max':>13}  (m)",
            f"{'0 master':<10}{self.master_track_error_mean_m:>12.3f}{self.master_track_error_max_m:>12.3f}"
            f"{'':>14}{'':>13}  (vs its guidance reference)",
        ]
        for i in range(len(self.slot_error_mean_cruise_m)):
            lines.append(
                f"{i + 1:<10}{self.slot_error_mean_cruise_m[i]:>12.3f}{self.slot_error_max_cruise_m[i]:>12.3f}"
                f"{self.slot_error_mean_mission_m[i]:>14.3f}{self.slot_error_max_mission_m[i]:>13.3f}"
            )
        a, b = self.min_separation_pair
        lines += [
            f"mean slot error: cruise {self.mean_slot_error_cruise_m:.3f} m, mission {self.mean_slot_error_mission_m:.3f} m",
            f"minimum separation {self.min_separation_m:.2f} m (vehicles {a} and {b} at t={self.min_separation_t_s:.1f} s);"
            f" {self.separation_violation_s:.2f} s below the minimum",
            f"link: {self.broadcasts} transmissions, {100 * self.delivery_ratio:.1f}% delivered, mean delay "
            f"{1e3 * self.mean_delay_s:.2f} ms, {self.comm_energy_j:.3g} J",
            f"completion {self.completion_s:.1f} s; sim {self.sim_s:.1f} s in {self.wall_s:.1f} s wall "
            f"({self.real_time_factor:.1f}x; {self.cpu_s:.1f} s CPU); {'completed' if self.completed else 'NOT completed'}",
        ]
        return lines


class MetricsRecorder:
    """Accumulates the figures while the trial flies (sampled at 50 Hz and control rate)."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        nf = mission.n_followers
        self.offsets = mission.slot_offsets_frd_m()
        self.min_sep_allowed = mission.swarm.min_separation_m
        self._sum = {"cruise": np.zeros(nf), "mission": np.zeros(nf)}
        self._max = {"cruise": np.zeros(nf), "mission": np.zeros(nf)}
        self._count = {"cruise": 0, "mission": 0}
        self._track: list[float] = []
        self.min_sep = np.inf
        self.min_pair = (0, 0)
        self.min_sep_t_s = 0.0
        self.violation_samples = 0
        self.energy_j = np.zeros(mission.n_vehicles)
        self.marks: dict[str, int] = {}
        iu = np.triu_indices(mission.n_vehicles, 1)
        self._iu = iu

    def sample(self, s: SwarmState, phase: int) -> None:
        p = s.pos_ned_m
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)[self._iu]
        j = int(np.argmin(d))
        if d[j] < self.min_sep:
            self.min_sep = float(d[j])
            self.min_pair = (int(self._iu[0][j]), int(self._iu[1][j]))
            self.min_sep_t_s = ns_to_s(s.t_ns)
        if d[j] < self.min_sep_allowed:
            self.violation_samples += 1
        self.energy_j += s.propulsion_power_w * SAMPLE_DT_S
        if phase < 0:
            return
        err = slot_errors_m(p[0][None], np.array([s.rpy_rad[0, 2]]), p[None, 1:], self.offsets)[0]
        keys = ("mission", "cruise") if phase == Phase.CRUISE else ("mission",)
        for key in keys:
            self._sum[key] += err
            np.maximum(self._max[key], err, out=self._max[key])
            self._count[key] += 1

    def track(self, master_pos: NDArray[np.float64], ref_pos: NDArray[np.float64]) -> None:
        self._track.append(float(np.linalg.norm(master_pos - ref_pos)))

    def mark(self, phase: str, t_ns: int) -> None:
        self.marks.setdefault(phase, t_ns)

    def _mean(self, key: str) -> NDArray[np.float64]:
        c = self._count[key]
        return self._sum[key] / c if c else np.full_like(self._sum[key], np.nan)

    def result(self, *, policy: str, seed: int, completed: bool, sim_s: float, wall_s: float,
               cpu_s: float, channel: BroadcastLinks) -> HeadlessResult:
        mk = self.marks
        done = "cruise_start" in mk and "cruise_end" in mk
        completion = ns_to_s(mk["cruise_end"] - mk["cruise_start"]) if done else float("nan")
        tr = np.array(self._track) if self._track else np.array([np.nan])
        return HeadlessResult(
            mission_name=self.mission.name, policy=policy, seed=seed, completed=completed, sim_s=sim_s,
            wall_s=wall_s, cpu_s=cpu_s, completion_s=completion,
            slot_error_mean_cruise_m=self._mean("cruise"), slot_error_max_cruise_m=self._max["cruise"].copy(),
            slot_error_mean_mission_m=self._mean("mission"), slot_error_max_mission_m=self._max["mission"].copy(),
            master_track_error_mean_m=float(np.mean(tr)), master_track_error_max_m=float(np.max(tr)),
            min_separation_m=self.min_sep, min_separation_pair=self.min_pair, min_separation_t_s=self.min_sep_t_s,
            separation_violation_s=self.violation_samples * SAMPLE_DT_S,
            broadcasts=channel.sent, delivery_ratio=channel.delivery_ratio, mean_delay_s=channel.mean_delay_s,
            comm_energy_j=channel.energy_j, propulsion_energy_j=self.energy_j.copy(),
        )
