"""The touchdown / crash judge on hand-made truth samples (20 Hz)."""

from __future__ import annotations

import numpy as np

from fieldbci.faults.outcome import OutcomeWatch

GROUND_DOWN_M = -0.15  # the F450's NED down resting on its gear


def _sample(w: OutcomeWatch, alt_m: float, vd_mps: float, on_ground: bool, tilt_rad: float = 0.0) -> list[tuple[int, str, str]]:
    pos = np.array([[0.0, 0.0, GROUND_DOWN_M - alt_m]])
    vel = np.array([[0.0, 0.0, vd_mps]])
    rpy = np.array([[tilt_rad, 0.0, 0.0]])
    return w.sample(pos, vel, rpy, np.array([on_ground]))


def test_a_wreck_that_reaches_the_ground_between_two_samples_crashed() -> None:
    """Falling at 16 m/s it is 1.2 m up at one sample and already held still on the ground (not on
    its gear: JSBSim's hold-down, tilted 62 deg) at the next: a crash at 16 m/s, not nothing."""
    w = OutcomeWatch(np.array([GROUND_DOWN_M]))
    w.watch(0)
    assert _sample(w, 20.0, 10.0, False) == []
    assert _sample(w, 1.2, 16.0, False) == []
    assert _sample(w, 0.14, 0.0, False, tilt_rad=1.08) == [(0, "crashed", "hit the ground at 16.0 m/s")]
    assert _sample(w, 0.14, 0.0, False) == []  # once


def test_a_landing_touches_down_and_a_vehicle_never_airborne_is_not_judged() -> None:
    w = OutcomeWatch(np.array([GROUND_DOWN_M]))
    w.watch(0)
    for alt in (5.0, 3.0, 1.05):
        assert _sample(w, alt, 1.5, False) == []
    assert _sample(w, 0.4, 0.7, False) == []  # below a metre, slow, not yet down
    assert _sample(w, 0.0, 0.1, True) == [(0, "touchdown", "on the ground at 0.1 m/s")]
    w2 = OutcomeWatch(np.array([GROUND_DOWN_M]))
    w2.watch(0)
    assert _sample(w2, 0.0, 0.0, True) == []  # faulted on the ground: no outcome due
    assert not w2.airborne(0)
