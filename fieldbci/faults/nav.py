"""GPS faults on the navigation error model: what the estimate does without a fix or with a jump.

Without GPS a multicopter's EKF dead-reckons on its accelerometers: the horizontal position
error then grows as half an accelerometer bias times t^2 (the barometer keeps the height).
PX4 trusts that for EKF2_NOAID_TOUT (5 s), then declares the horizontal position invalid;
its failsafe acts COM_POS_FS_DELAY (1 s) later (see `POSITION_INVALID_AFTER_S`). When the fix
returns the EKF resets onto it: the drift is gone at once. A glitch is a jump of the fix
that the EKF follows (PX4 SITL's `failure gps` glitch): the estimate carries the offset for
its duration.

`GpsFaults` writes `bias_m` and `gps_lost` of a `NavErrorModel` (the shim's and the headless
runner's are the same class), stepped with it: one model on both sides, drawn from the same
seed, so SITL and the headless runner drift alike.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fieldbci.dynamics.sensors import NavErrorModel

EKF2_NOAID_TOUT_S = 5.0  # PX4: dead reckoning without aiding trusted this long
COM_POS_FS_DELAY_S = 1.0  # PX4: delay from an invalid position to its failsafe
POSITION_INVALID_AFTER_S = EKF2_NOAID_TOUT_S + COM_POS_FS_DELAY_S
ACCEL_BIAS_STD_MPS2 = 0.05  # per horizontal axis: a consumer-grade IMU's residual bias
FAULT_SEED_KEY = 7000  # rng stream of fault i: [seed, FAULT_SEED_KEY + i]


class GpsFaults:
    """GPS loss and glitch state of every vehicle of a `NavErrorModel` (rows = vehicles)."""

    def __init__(self, nav: NavErrorModel, seed: int) -> None:
        self.nav = nav
        self.seed = int(seed)
        n = nav.shape[0]
        self.lost_s = nav.lost_s  # seconds without a fix; < 0: has one (the model's own array)
        self.accel_bias_mps2 = np.zeros((n, 3))
        self.glitch_m = np.zeros((n, 3))

    def lose(self, k: int, fault_index: int) -> None:
        rng = np.random.default_rng([self.seed, FAULT_SEED_KEY + fault_index, k])
        self.lost_s[k] = 0.0
        self.accel_bias_mps2[k] = (*rng.normal(0.0, ACCEL_BIAS_STD_MPS2, 2), 0.0)
        self.nav.gps_lost[k] = True
        self._write()

    def regain(self, k: int) -> None:
        self.lost_s[k] = -1.0
        self.accel_bias_mps2[k] = 0.0
        self.nav.gps_lost[k] = False
        self._write()

    def glitch(self, k: int, offset_ned_m: tuple[float, float, float] | NDArray[np.float64] | None) -> None:
        self.glitch_m[k] = 0.0 if offset_ned_m is None else np.asarray(offset_ned_m, dtype=np.float64)
        self._write()

    def step(self, dt_s: float) -> None:
        lost = self.lost_s >= 0.0
        if lost.any():
            self.lost_s[lost] += dt_s
            self._write()

    def position_invalid(self, k: int) -> bool:
        return position_invalid(self.nav, k)

    def _write(self) -> None:
        t = np.maximum(self.lost_s, 0.0)[:, None]
        self.nav.bias_m[...] = 0.5 * self.accel_bias_mps2 * t * t + self.glitch_m


def position_invalid(nav: NavErrorModel, k: int) -> bool:
    """PX4's verdict that vehicle k's failsafe for an invalid position estimate is due."""
    # The time is summed in steps (0.05 s, 0.025 s): allow for the sum's rounding.
    return bool(nav.lost_s[k] >= POSITION_INVALID_AFTER_S - 1e-6)
