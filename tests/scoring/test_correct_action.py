"""The normalized reward's correct action on a synthetic constant turn, by hand.

The master flies a circle of radius 18 m at 6 m/s (yaw rate 1/3 rad/s, turning right); two
followers fly exactly rigid with it, 4 m to its left (outside of the turn) and right
(inside). Rigid, each moves at 6 m/s x (18 +- 4) / 18 = 7.33 or 4.67 m/s, 1.33 m/s off the
master's command: the rigid-slot rule scores them 1.0, the paper-literal rule 0.0.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fieldbci.mission import load_mission
from fieldbci.scoring import metrics as mt
from fieldbci.scoring import score_log
from fieldbci.telemetry import FlightLog

REPO = Path(__file__).resolve().parents[2]
S = 1_000_000_000
R_M, V_MPS = 18.0, 6.0
W_RADPS = V_MPS / R_M
OFFSETS = np.array([[0.0, -4.0, 0.0], [0.0, 4.0, 0.0]])  # left, right (FRD)


def _turn(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Master on a clockwise circle (seen from above) about the origin, heading north at
    t = 0 from (0, -18): position (T, 3), velocity (T, 3), heading (T,)."""
    th = W_RADPS * t_s  # heading, increasing: a right turn
    pos = np.stack([R_M * np.sin(th), -R_M * np.cos(th), np.full_like(th, -20.0)], -1)
    vel = np.stack([V_MPS * np.cos(th), V_MPS * np.sin(th), np.zeros_like(th)], -1)
    return pos, vel, th


def _rigid_follower_velocity(t_s: np.ndarray, k: int) -> np.ndarray:
    """Follower k's true velocity from its positions (central differences): no formula
    of the scorer involved."""
    h = 1e-4

    def p(tt: np.ndarray) -> np.ndarray:
        mpos, _, th = _turn(tt)
        off = OFFSETS[k]
        return mpos + np.stack([off[0] * np.cos(th) - off[1] * np.sin(th),
                                off[0] * np.sin(th) + off[1] * np.cos(th), np.zeros_like(th)], -1)

    return (p(t_s + h) - p(t_s - h)) / (2 * h)


def test_rigid_velocity_on_a_constant_turn() -> None:
    t = np.arange(0, 200) * 0.05
    _, mvel, yaw = _turn(t)
    correct = mt.rigid_slot_velocity_ned_mps(mvel, np.full(len(t), W_RADPS), yaw, OFFSETS)
    for k in (0, 1):
        truth = _rigid_follower_velocity(t, k)
        assert np.abs(correct[:, k] - truth).max() < 1e-6
    speeds = np.linalg.norm(correct, axis=-1)
    assert speeds[:, 0] == pytest.approx(np.full(len(t), V_MPS * 22 / 18))  # outside: 7.33 m/s
    assert speeds[:, 1] == pytest.approx(np.full(len(t), V_MPS * 14 / 18))  # inside: 4.67 m/s
    assert np.linalg.norm(correct[:, 0] - mvel, axis=-1) == pytest.approx(np.full(len(t), 4 * W_RADPS))


def test_commanded_yaw_rate_from_headings_wraps() -> None:
    t = (np.arange(5) * 0.05 * S).astype(np.int64)
    yaw = np.array([3.10, -3.13, -3.08, np.nan, -3.0])  # through +-pi, then a setpoint without heading
    rate = mt.commanded_yaw_rate_radps(t, yaw)
    assert rate[0] == 0.0
    assert rate[1] == pytest.approx((2 * math.pi - 6.23) / 0.05)
    assert rate[2] == pytest.approx(0.05 / 0.05)
    assert rate[3] == 0.0 and rate[4] == 0.0


def test_rigid_followers_score_one_new_rule_zero_old_rule() -> None:
    t_s = np.arange(0, 201) * 0.05  # 20 Hz for 10 s
    t_ns = np.round(t_s * S).astype(np.int64)
    _, mvel, yaw = _turn(t_s)
    followers = [(t_ns, _rigid_follower_velocity(t_s, k)) for k in (0, 1)]
    kw = {"tolerance_mps": 1.0, "delay_s": 1.0, "t0_ns": 1 * S, "t1_ns": 9 * S}
    correct = mt.rigid_slot_velocity_ned_mps(mvel, mt.commanded_yaw_rate_radps(t_ns, yaw), yaw, OFFSETS)
    new, new_per = mt.normalized_reward(t_ns, correct, followers, **kw)
    old, old_per = mt.normalized_reward(t_ns, mvel, followers, **kw)
    assert new == 1.0 and new_per == [1.0, 1.0]
    # 1.33 m/s off the master's command at every instant of the window: no step scores.
    assert old == 0.0 and old_per == [0.0, 0.0]


@pytest.mark.parametrize("log_rate", [True, False], ids=["yaw-rate-logged", "old-log-heading-only"])
def test_scorer_on_a_turning_log(tmp_path: Path, log_rate: bool) -> None:
    """Through a real MCAP log and the scorer: the commanded yaw rate comes from the
    setpoints' `yaw_rate_radps`, or, in a log written before that field, from the
    commanded headings."""
    mission = load_mission(REPO / "missions" / "tight_2.yaml")
    t_s = np.arange(0, 201) * 0.05
    mpos, mvel, yaw = _turn(t_s)
    path = tmp_path / "turn.mcap"
    with FlightLog.create(path, mission=mission, seed=0, source="test", policy_algo="hand") as log:
        log.mission(int(0.5 * S), "cruise_start")
        for i, ts in enumerate(t_s):
            t = int(round(ts * S))
            fpos = [mpos[i] + np.array([o[0] * math.cos(yaw[i]) - o[1] * math.sin(yaw[i]),
                                        o[0] * math.sin(yaw[i]) + o[1] * math.cos(yaw[i]), 0.0]) for o in OFFSETS]
            state = SimpleNamespace(
                pos_ned_m=np.array([mpos[i], *fpos]), vel_ned_mps=np.zeros((3, 3)),
                rpy_rad=np.tile([0.0, 0.0, float(np.angle(np.exp(1j * yaw[i])))], (3, 1)),
                rates_frd_radps=np.zeros((3, 3)), motor_cmd=np.full((3, 4), 0.5),
                propulsion_power_w=np.full(3, 150.0), on_ground=np.zeros(3, dtype=bool),
            )
            for k in range(3):
                log.truth(t, k, state)
            log.setpoint(t, 0, mvel[i], yaw_rad=float(np.angle(np.exp(1j * yaw[i]))),
                         yaw_rate_radps=W_RADPS if log_rate else None)
            for k in (0, 1):
                log.setpoint(t, k + 1, _rigid_follower_velocity(t_s[i:i + 1], k)[0], yaw_rad=float(yaw[i]))
        log.mission(int(9.5 * S), "cruise_end")
    s = score_log(path)
    assert s["mean_position_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert s["normalized_reward"] == 1.0
    assert s["normalized_reward_master_cmd"] == 0.0
    assert [r["normalized_reward"] for r in s["per_vehicle"][1:]] == [1.0, 1.0]
    assert [r["normalized_reward_master_cmd"] for r in s["per_vehicle"][1:]] == [0.0, 0.0]
