"""The headless master's settle judgement: averaged raw GPS fixes, as the SITL master's."""

from __future__ import annotations

import numpy as np

from fieldbci.core.rates import CONTROL_DT_NS, GPS_AVG_FIXES, GPS_FIX_HZ
from fieldbci.headless.settle import GpsSettleJudge

OFFSETS = np.array([[0.0, -3.0, 0.0], [-3.0, 0.0, 0.0]])  # left, back


def _truth(err_m: float) -> np.ndarray:
    """Master at the origin facing north; 'left' on its slot, 'back' err_m east of its slot."""
    return np.array([[0.0, 0.0, -20.0], [0.0, -3.0, -20.0], [-3.0, err_m, -20.0]])


def test_fixes_come_at_5_hz_and_the_last_five_are_averaged() -> None:
    judge = GpsSettleJudge(3, 0.0, np.random.default_rng(0))
    for step in range(40):  # 2 s of 20 Hz control steps
        judge.sample(step * CONTROL_DT_NS, _truth(0.0))
    assert GPS_FIX_HZ == 5.0 and len(judge.fixes) == GPS_AVG_FIXES == 5
    assert judge.next_fix_ns == 10 * 200_000_000  # fixes at 0, 0.2, ..., 1.8 s
    np.testing.assert_allclose(judge.slot_errors_m(0.0, OFFSETS), [0.0, 0.0], atol=1e-12)


def test_noise_free_judgement_is_the_true_slot_error() -> None:
    judge = GpsSettleJudge(3, 0.0, np.random.default_rng(0))
    judge.sample(0, _truth(0.8))
    np.testing.assert_allclose(judge.slot_errors_m(0.0, OFFSETS), [0.0, 0.8], atol=1e-12)
    assert judge.settled(0.0, OFFSETS, 1.0)
    assert not judge.settled(0.0, OFFSETS, 0.7)
    # Facing east (yaw pi/2) the same positions are 3 m+ off their slots.
    assert not judge.settled(np.pi / 2, OFFSETS, 1.0)


def test_averaging_shrinks_the_fix_noise_by_sqrt_5() -> None:
    # Per-axis error of one follower relative to the master from averaged 0.3 m fixes:
    # 0.3 * sqrt(2 / 5) = 0.19 m (fixes of master and follower are independent).
    rng = np.random.default_rng(1)
    diffs = []
    for _ in range(400):
        judge = GpsSettleJudge(3, 0.3, rng)
        for step in range(20):  # 1 s: exactly 5 fixes
            judge.sample(step * CONTROL_DT_NS, _truth(0.0))
        avg = np.mean(judge.fixes, axis=0)
        diffs.append(avg[1] - avg[0])
    std = np.std(np.array(diffs), axis=0)
    np.testing.assert_allclose(std, 0.3 * np.sqrt(2 / 5), rtol=0.12)


def test_no_fix_yet_is_not_settled() -> None:
    judge = GpsSettleJudge(3, 0.3, np.random.default_rng(0))
    assert not judge.settled(0.0, OFFSETS, 1.0)
    assert np.all(np.isinf(judge.slot_errors_m(0.0, OFFSETS)))
