"""`swarm.collision_prevention_m` in the headless runner: the SITL fleet's rule
(`fieldbci.core.collision`) on every follower's command, against the other vehicles still in
the formation, from this step's estimates (what the ground station's telemetry says)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.collision import CollisionGuard, GuardEvent


class HeadlessGuard:
    """`trial` is the runner's `_Trial` (its `n`, `faults.out` and `event`)."""

    def __init__(self, trial: Any, guard: CollisionGuard) -> None:
        self.trial = trial
        self.guard = guard
        self.est_ned_m = np.zeros((trial.n, 3))
        self.est_vel_ned_mps = np.zeros((trial.n, 3))

    def see(self, est_ned_m: NDArray[np.float64], est_vel_ned_mps: NDArray[np.float64]) -> None:
        """Every vehicle's position and velocity estimates (n, 3) of this control step."""
        self.est_ned_m, self.est_vel_ned_mps = est_ned_m, est_vel_ned_mps

    def limit(self, k: int, t_ns: int, vel_ned_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Follower k's command limited against every other vehicle still in the formation."""
        others = [j for j in range(self.trial.n) if j != k and j not in self.trial.faults.out]
        est, vel = self.est_ned_m, self.est_vel_ned_mps
        out, events = self.guard.limit(k, t_ns, est[k], vel_ned_mps, others, est[others], vel[others],
                                      own_vel_ned_mps=vel[k])
        self._log(events)
        return out

    def finish(self, t_ns: int) -> None:
        self._log(self.guard.finish(t_ns))

    def _log(self, events: list[GuardEvent]) -> None:
        for e in events:
            self.trial.event(e.k, e.kind, e.message, e.severity)
