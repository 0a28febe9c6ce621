"""Every metric against a hand computation on the log of conftest.write_hand_log."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fieldbci.scoring import metrics as mt
from fieldbci.scoring import score_log

S = 1_000_000_000


@pytest.fixture(scope="module")
def scores(tmp_path_factory: pytest.TempPathFactory, hand_log_writer: Callable[..., Path]) -> dict:
    return score_log(hand_log_writer(tmp_path_factory.mktemp("hand") / "hand.mcap"))


def test_normalized_reward_with_action_delay_window(scores: dict) -> None:
    # Master steps in the window [1, 8.5] s: t = 1..8 (8 steps). The master's command
    # steps from 1 to 5 m/s at t = 5.
    # follower 1 (1 s late): at t = 5 it still commands 1 m/s; the master's command at
    #   t - 1 s = 4 s was 1 m/s, inside the 1 s delay window: a hit. 8/8.
    # follower 2 (2 s late): at t = 6 it commands 1, the master's window [5, 6] holds only
    #   5 m/s: a miss. 7/8.
    # follower 3 (always 1.9): within 1 m/s of 1 m/s up to t = 5 (window [4, 5]): 5/8.
    per = [row["normalized_reward"] for row in scores["per_vehicle"][1:]]
    assert per == [1.0, 0.875, 0.625]
    assert scores["normalized_reward"] == pytest.approx((1.0 + 0.875 + 0.625) / 3, abs=1e-6)


def test_reward_window_edge_without_delay() -> None:
    t = np.arange(11, dtype=np.int64) * S
    master = np.array([[1.0, 0, 0] if s <= 4 else [5.0, 0, 0] for s in range(11)])
    lag1 = np.array([[1.0, 0, 0] if s - 1 <= 4 else [5.0, 0, 0] for s in range(11)])
    total, per = mt.normalized_reward(t, master, [(t, lag1)], tolerance_mps=1.0, delay_s=0.0, t0_ns=1 * S, t1_ns=8 * S)
    assert per == [7 / 8]  # with no delay window the 1 s-late copy misses the step at t = 5
    total, per = mt.normalized_reward(t, master, [(t, lag1)], tolerance_mps=1.0, delay_s=1.0, t0_ns=1 * S, t1_ns=8 * S)
    assert per == [1.0]
    # A follower that stopped commanding after t = 2 s stops scoring once its last command is
    # stale: three of its 1 s command periods, so it still holds 1 m/s at t = 3, 4, 5 (hits:
    # the master's window at t = 5 reaches back to its 1 m/s at t = 4), and no more: 5/8.
    total, per = mt.normalized_reward(t, master, [(t[:3], lag1[:3])], tolerance_mps=1.0, delay_s=1.0, t0_ns=1 * S, t1_ns=8 * S)
    assert per == [5 / 8]
    # At 20 Hz the staleness limit is 0.25 s: a follower silent after t = 2 s scores its
    # steps up to 2.25 s only. Master steps in [1, 8] s: 141; follower hits: 1.0 .. 2.25 s = 26.
    t20 = np.arange(0, 8 * 20 + 1, dtype=np.int64) * (S // 20)
    still = np.zeros((len(t20), 3))
    total, per = mt.normalized_reward(t20, still, [(t20[:41], still[:41])], tolerance_mps=1.0, delay_s=1.0,
                                      t0_ns=1 * S, t1_ns=8 * S)
    assert per == [26 / 141]


def test_position_error_mission_and_cruise(scores: dict) -> None:
    # Mission window [1, 8.5]: t = 1..8. Follower 1: 0.5 m every sample; follower 2: 1 m at
    # t = 1..4, then 0; follower 3: 0. Mean = (8 * 0.5 + 4 * 1) / 24 = 1/3.
    assert scores["mean_position_error_m"] == pytest.approx(1 / 3, abs=1e-6)
    # Cruise legs: [1, 7] minus hovers [3.5, 5.5], [6.5, 8.5] = [1, 3.5] and [5.5, 6.5]:
    # t = 1, 2, 3, 6. Mean = (4 * 0.5 + 3 * 1) / 12 = 5/12.
    assert scores["mean_position_error_cruise_m"] == pytest.approx(5 / 12, abs=1e-6)
    errs = [row["mean_position_error_m"] for row in scores["per_vehicle"][1:]]
    assert errs == pytest.approx([0.5, 0.5, 0.0], abs=1e-6)


def test_completion_time_settle_rule(scores: dict, tmp_path: Path, hand_log_writer: Callable[..., Path]) -> None:
    # The last hover ended (settled) at 8.5 s, after cruise_end at 7 s: 8.5 - 1 = 7.5 s.
    assert scores["completion_time_s"] == 7.5
    assert scores["completed"] is True
    # cruise_end later than the last hover's end: it decides.
    later = score_log(hand_log_writer(tmp_path / "late.mcap", cruise_end_s=9.25, last_hover_end_s=8.5))
    assert later["completion_time_s"] == 8.25
    # The log stops before the last hover point ended: no completion time, but cruise_end
    # alone with hover points left is still an end (whichever is later of the two present).
    cut = score_log(hand_log_writer(tmp_path / "cut.mcap", cruise_end_s=7.0, last_hover_end_s=None))
    assert cut["completion_time_s"] == 6.0
    times = mt.mission_times(np.array([1 * S, 2 * S]), ["cruise_start", "hover_start"], [None, 0], 2)
    assert times.completion_time_s is None


def test_energy_equations(scores: dict) -> None:
    # Computation (eqs. 4-5): master (tx2, 2 GHz) 11 steps of 1e6 cycles:
    # 11 * 1e-28 * 1e6 * (2e9)^2 = 4.4e-3 J; follower 1 (nano, 1.4 GHz) 5 steps of 2e6 cycles:
    # 5 * 1e-28 * 2e6 * (1.4e9)^2 = 1.96e-3 J.
    pv = scores["per_vehicle"]
    assert pv[0]["energy_j"]["computation"] == pytest.approx(4.4e-3, rel=1e-9)
    assert pv[1]["energy_j"]["computation"] == pytest.approx(1.96e-3, rel=1e-9)
    assert scores["energy_j"]["computation"] == pytest.approx(6.36e-3, rel=1e-9)
    # Communication (eqs. 6-9): E = P bits / (B log2(1 + SINR)), P = 0.1 W, bits = 2048,
    # B = 1 MHz; the lost packet (0 dB < 3 dB) at the threshold rate log2(1 + 10^0.3).
    e1 = 0.1 * 2048 / (1e6 * math.log2(1 + 10.0))
    e2 = 0.1 * 2048 / (1e6 * math.log2(1 + 100.0))
    e3 = 0.1 * 2048 / (1e6 * math.log2(1 + 10**0.3))
    assert (e1, e2, e3) == pytest.approx((5.920047642990344e-05, 3.07590109642113e-05, 1.2940057072377274e-04))
    assert pv[0]["energy_j"]["communication"] == pytest.approx(e1 + e2 + e3, rel=1e-9)
    assert scores["energy_j"]["communication"] == pytest.approx(2.1936005811788747e-04, rel=1e-9)
    assert scores["energy_j"]["comp_comm"] == pytest.approx(6.36e-3 + 2.1936005811788747e-04, rel=1e-9)
    assert pv[0]["energy_j"]["comp_comm"] == pytest.approx(4.4e-3 + e1 + e2 + e3, rel=1e-9)
    # Propulsion: master 100 W for 10 s = 1000 J; follower 1 ramps 10 t W: 500 J.
    assert pv[0]["energy_j"]["propulsion"] == 1000.0
    assert pv[1]["energy_j"]["propulsion"] == 500.0
    assert scores["energy_j"]["propulsion"] == 1500.0
    # total: computation + communication + propulsion.
    assert scores["energy_j"]["total"] == pytest.approx(1500.0 + 6.36e-3 + 2.1936005811788747e-04, rel=1e-12)
    assert pv[1]["energy_j"]["total"] == pytest.approx(500.0 + 1.96e-3, rel=1e-12)
    assert not scores["warnings"]  # the logged energy_j agrees with the recomputation


def test_separation_and_link(scores: dict) -> None:
    # Follower 3 comes 1 m from the master at t = 9 and 10 s: one episode, 1 s below 1.5 m.
    assert scores["min_separation_m"] == pytest.approx(1.0)
    assert scores["min_separation_pair"] == [0, 3]
    assert scores["min_separation_t_s"] == 9.0
    assert scores["separation_violations"] == 1
    assert scores["separation_violation_s"] == 1.0
    # Per vehicle: follower 1 stays 3.5 m from the master, follower 2 reaches its slot 3 m away.
    mins = [row["min_separation_m"] for row in scores["per_vehicle"]]
    assert mins == pytest.approx([1.0, 3.5, 3.0, 1.0])
    # Link: 2 of 3 delivered; mean delay of the delivered two.
    assert scores["link_delivery_ratio"] == pytest.approx(2 / 3, abs=1e-6)
    d = (2048 / (1e6 * math.log2(11)) + 2048 / (1e6 * math.log2(101))) / 2
    assert scores["link_delay_s"] == pytest.approx(d, abs=1e-9)
    assert [row["link"]["delivery_ratio"] for row in scores["per_vehicle"][1:]] == [1.0, 1.0, 0.0]


def test_metadata_fields(scores: dict) -> None:
    assert scores["policy_algo"] == "hand"
    assert scores["seed"] == 7
    assert scores["n_followers"] == 3
    assert scores["truncated"] is False
    assert scores["phases_s"]["hovers"] == [[3.5, 5.5], [6.5, 8.5]]
