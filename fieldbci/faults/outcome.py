"""What became of a faulted vehicle: it came down gently (`touchdown`) or hit the ground (`crashed`).

Judged from ground truth the same way by the headless runner and the SITL trial: a vehicle
that was in the air after its fault started and is now on the ground either touched down
(vertical speed below CRASH_SPEED_MPS and attitude within CRASH_TILT_RAD at contact) or
crashed. Reported once per vehicle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

CRASH_SPEED_MPS = 2.0  # PX4's land detector sees anything above ~1 m/s as not landing gently
CRASH_TILT_RAD = math.radians(60.0)


class OutcomeWatch:
    """Vehicles under watch since their fault, and what became of each."""

    def __init__(self, n_vehicles: int) -> None:
        self.watched: set[int] = set()
        self.outcome: dict[int, str] = {}
        self._airborne = np.zeros(n_vehicles, dtype=bool)
        self._peak_down_mps = np.zeros(n_vehicles)
        self._peak_tilt_rad = np.zeros(n_vehicles)

    def watch(self, k: int) -> None:
        self.watched.add(k)

    def sample(self, vel_ned_mps: NDArray[np.float64], rpy_rad: NDArray[np.float64],
               on_ground: NDArray[np.bool_]) -> list[tuple[int, str, str]]:
        """One truth sample; returns the (vehicle, kind, message) outcomes decided by it."""
        out: list[tuple[int, str, str]] = []
        for k in sorted(self.watched - set(self.outcome)):
            vd = float(vel_ned_mps[k][2])
            tilt = max(abs(float(rpy_rad[k][0])), abs(float(rpy_rad[k][1])))
            if not bool(on_ground[k]):
                self._airborne[k] = True
                # The last samples before contact: what it hit the ground with.
                self._peak_down_mps[k] = max(0.8 * self._peak_down_mps[k], vd)
                self._peak_tilt_rad[k] = max(0.8 * self._peak_tilt_rad[k], tilt)
                continue
            if not self._airborne[k]:
                continue
            speed = max(self._peak_down_mps[k], vd)
            tilt = max(self._peak_tilt_rad[k], tilt)
            if speed > CRASH_SPEED_MPS or tilt > CRASH_TILT_RAD:
                self.outcome[k] = "crashed"
                out.append((k, "crashed", f"hit the ground at {speed:.1f} m/s, tilted {math.degrees(tilt):.0f} deg"))
            else:
                self.outcome[k] = "touchdown"
                out.append((k, "touchdown", f"on the ground at {speed:.1f} m/s"))
        return out
