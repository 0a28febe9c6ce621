"""Fixtures: a small flight log whose every score is computed by hand in test_metrics.py.

tiny.yaml: 3 followers in slots left, right, back at 3 m; master at (10, 20, -10) facing
east (yaw pi/2), truth at 1 Hz for t = 0..10 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fieldbci.mission import load_mission
from fieldbci.telemetry import FlightLog

REPO = Path(__file__).resolve().parents[2]
S = 1_000_000_000

MASTER = (10.0, 20.0, -10.0)
# Facing east: left of the master is north, right is south, back is west.
SLOTS = {1: (13.0, 20.0, -10.0), 2: (7.0, 20.0, -10.0), 3: (10.0, 17.0, -10.0)}


def positions(t_s: int) -> np.ndarray:
    pos = np.array([MASTER, SLOTS[1], SLOTS[2], SLOTS[3]], dtype=float)
    pos[1, 0] += 0.5  # follower 1: always 0.5 m north of its slot
    if t_s <= 4:
        pos[2, 2] += 1.0  # follower 2: 1 m low until t = 4 s, then in its slot
    if t_s >= 9:
        pos[3] = (10.0, 19.0, -10.0)  # follower 3: 1 m from the master at t = 9, 10 s
    return pos


def master_vel(t_s: int) -> list[float]:
    return [1.0, 0.0, 0.0] if t_s <= 4 else [5.0, 0.0, 0.0]


def write_hand_log(path: Path, *, cruise_end_s: float = 7.0, last_hover_end_s: float | None = 8.5,
                   skip_truth_of: int | None = None) -> Path:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    with FlightLog.create(path, mission=mission, seed=7, source="test", policy_algo="hand") as log:
        log.mission(0, "takeoff")
        log.mission(1 * S, "cruise_start")
        log.mission(int(3.5 * S), "hover_start", hover_index=0)
        log.mission(int(5.5 * S), "hover_end", hover_index=0)
        log.mission(int(6.5 * S), "hover_start", hover_index=1)
        log.mission(int(cruise_end_s * S), "cruise_end")
        if last_hover_end_s is not None:
            log.mission(int(last_hover_end_s * S), "hover_end", hover_index=1)
        for t in range(11):
            pos = positions(t)
            state = SimpleNamespace(
                pos_ned_m=pos, vel_ned_mps=np.zeros((4, 3)),
                rpy_rad=np.tile([0.0, 0.0, math.pi / 2], (4, 1)), rates_frd_radps=np.zeros((4, 3)),
                motor_cmd=np.full((4, 4), 0.5),
                propulsion_power_w=np.array([100.0, 10.0 * t, 0.0, 0.0]),  # master 100 W; follower 1 ramps
                on_ground=np.zeros(4, dtype=bool),
            )
            for k in range(4):
                if k != skip_truth_of:
                    log.truth(t * S, k, state)
            # Setpoints at 1 Hz: follower 1 copies the master 1 s late, follower 2 2 s late,
            # follower 3 always commands 1.9 m/s north.
            log.setpoint(t * S, 0, master_vel(t), yaw_rad=math.pi / 2)
            log.setpoint(t * S, 1, master_vel(t - 1))
            log.setpoint(t * S, 2, master_vel(t - 2))
            log.setpoint(t * S, 3, [1.9, 0.0, 0.0])
            log.policy(t * S, 0, master_vel(t), obs_age_s=0.0, belief_norm=None, compute_cycles=1e6)
            if t < 5:
                log.policy(t * S, 1, master_vel(t - 1), obs_age_s=0.1, belief_norm=2.0, compute_cycles=2e6)
        log.radio(2 * S, 0, 1, distance_m=3.5, sinr_db=10.0, delivered=True, delay_s=2048 / (1e6 * math.log2(11)),
                  bits=2048, energy_j=5.920047642990344e-05)
        log.radio(2 * S, 0, 2, distance_m=3.2, sinr_db=20.0, delivered=True, delay_s=2048 / (1e6 * math.log2(101)),
                  bits=2048, energy_j=3.07590109642113e-05)
        log.radio(2 * S, 0, 3, distance_m=3.0, sinr_db=0.0, delivered=False, delay_s=math.inf,
                  bits=2048, energy_j=0.00012940057072377274)
    return path


@pytest.fixture(scope="session")
def hand_log_writer() -> Callable[..., Path]:
    return write_hand_log
