"""A follower that hears no broadcast for `swarm.link_timeout_s` holds where it believed its slot
was, and rejoins its policy when broadcasts return (the controllers' own reaction, the same in
the headless runner and SITL).

Its estimate of the slot is the newest broadcast's master position plus the slot offset turned
by the master's heading, frozen when the link times out: extrapolating a master it no longer
hears is how a follower ends up hundreds of metres away. The other followers keep their slots,
so the hold is clear of them as long as the formation was (the slots are `min_separation_m`
apart by construction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.slots import slot_positions_ned


@dataclass(frozen=True)
class FallbackStep:
    hold_pos_ned_m: NDArray[np.float64] | None  # None: fly the policy
    event: str | None = None  # "link_timeout" / "link_regained" when it changes
    message: str = ""


class SlotHoldFallback:
    """One follower's fallback: `step(age_s, newest broadcast)` at each control step."""

    def __init__(self, timeout_s: float, offset_frd_m: NDArray[np.float64]) -> None:
        self.timeout_s = float(timeout_s)
        self.offset_frd_m = np.asarray(offset_frd_m, dtype=np.float64).reshape(1, 3)
        self.hold: NDArray[np.float64] | None = None

    def step(self, age_s: float, newest: MasterBroadcast | None) -> FallbackStep:
        if age_s <= self.timeout_s:
            if self.hold is None:
                return FallbackStep(None)
            self.hold = None
            return FallbackStep(None, "link_regained", f"broadcasts back (newest {age_s:.2f} s old): rejoining")
        if self.hold is None:
            if newest is None:  # never heard the master: nothing to hold on to but its own policy
                return FallbackStep(None)
            self.hold = slot_positions_ned(np.array(newest.pos_ned_m), newest.yaw_rad, self.offset_frd_m)[0]
            where = ", ".join(f"{x:.1f}" for x in self.hold)
            return FallbackStep(self.hold, "link_timeout", f"no broadcast for {age_s:.2f} s (swarm.link_timeout_s "
                                f"{self.timeout_s:g} s): holding the estimated slot at NED ({where}) m")
        return FallbackStep(self.hold)
