"""What became of a faulted vehicle: it came down gently (`touchdown`) or hit the ground (`crashed`).

Judged from ground truth the same way by the headless runner and the SITL trial, sampled at
the control rate (20 Hz): a vehicle that was in the air (more than AIRBORNE_M above its
ground) after its fault started crashed if it comes within AIRBORNE_M of the ground faster
than CRASH_SPEED_MPS (at 20 Hz a falling vehicle can cross the last metre between two
samples: at that height and speed nothing can stop it; so does one that came down faster
than that at its last sample above AIRBORNE_M, as a wreck may already lie still at the next),
or lies on the ground tilted more than CRASH_TILT_RAD; it touched down if it reaches the
ground slower and level. Reported once per vehicle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

CRASH_SPEED_MPS = 2.0  # PX4's land detector expects well under 1 m/s; a landing stays below 1.5
CRASH_TILT_RAD = math.radians(60.0)
AIRBORNE_M = 1.0


class OutcomeWatch:
    """Vehicles under watch since their fault, and what became of each.

    `ground_down_m` (n,): each vehicle's NED down coordinate resting on the ground."""

    def __init__(self, ground_down_m: NDArray[np.float64]) -> None:
        self.ground_down_m = np.asarray(ground_down_m, dtype=np.float64)
        self.watched: set[int] = set()
        self.outcome: dict[int, str] = {}
        self._airborne = np.zeros(len(self.ground_down_m), dtype=bool)
        # Down speed at the last sample above AIRBORNE_M: a wreck can reach the ground between two
        # samples and lie still at the next (JSBSim's hold-down stops it at once), so the impact
        # speed is the larger of the two.
        self._last_vd = np.zeros(len(self.ground_down_m))

    def watch(self, k: int) -> None:
        self.watched.add(k)

    def airborne(self, k: int) -> bool:
        """Vehicle k was in the air since its fault started (so an outcome is due)."""
        return bool(self._airborne[k])

    def sample(self, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64], rpy_rad: NDArray[np.float64],
               on_ground: NDArray[np.bool_]) -> list[tuple[int, str, str]]:
        """One truth sample; returns the (vehicle, kind, message) outcomes decided by it."""
        out: list[tuple[int, str, str]] = []
        for k in sorted(self.watched - set(self.outcome)):
            alt = float(self.ground_down_m[k] - pos_ned_m[k][2])
            vd = float(vel_ned_mps[k][2])
            tilt = max(abs(float(rpy_rad[k][0])), abs(float(rpy_rad[k][1])))
            if alt > AIRBORNE_M:
                self._airborne[k] = True
                self._last_vd[k] = vd
                continue
            if not self._airborne[k]:
                continue
            impact = max(vd, float(self._last_vd[k]))
            if impact > CRASH_SPEED_MPS:
                self.outcome[k] = "crashed"
                out.append((k, "crashed", f"hit the ground at {impact:.1f} m/s"))
            elif bool(on_ground[k]) and tilt > CRASH_TILT_RAD:
                self.outcome[k] = "crashed"
                out.append((k, "crashed", f"on the ground tilted {math.degrees(tilt):.0f} deg"))
            elif bool(on_ground[k]):
                self.outcome[k] = "touchdown"
                out.append((k, "touchdown", f"on the ground at {vd:.1f} m/s"))
        return out
