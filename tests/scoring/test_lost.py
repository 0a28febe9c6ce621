"""Followers lost: slot error above 5 m for 5 s without a break, inside the mission window."""

from __future__ import annotations

import numpy as np

from fieldbci.scoring.lost import followers_lost

NS = 1_000_000_000


def test_a_follower_is_lost_only_after_five_unbroken_seconds_above_five_metres() -> None:
    t = np.arange(0, 30 * 50) * (NS // 50)  # 30 s at 50 Hz
    err = np.full((len(t), 4), 1.0)
    s = t / NS
    err[(s >= 2) & (s < 7.1), 0] = 6.0  # 5.1 s above: lost
    err[(s >= 2) & (s < 6.9), 1] = 6.0  # 4.9 s above: kept
    err[(s >= 2) & (s < 5), 2] = 9.0  # two 3 s spells with a break: kept
    err[(s >= 5.02) & (s < 8), 2] = 9.0
    err[(s >= 20) & (s < 26), 3] = np.nan  # vanished for 6 s: lost
    assert followers_lost(t, err, 0, 29 * NS) == [0, 3]
    # Outside the window nothing counts; without a window nobody can be judged.
    assert followers_lost(t, err, 8 * NS, 19 * NS) == []
    assert followers_lost(t, err, None, None) == []
    assert followers_lost(t, err, 0, None, duration_s=4.8) == [0, 1, 3]
