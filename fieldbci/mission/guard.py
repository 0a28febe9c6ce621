"""The collision guard a mission asks for (`swarm.collision_prevention_m`), built the same way
for the headless runner and the SITL fleet so both fly under the same rule."""

from __future__ import annotations

from fieldbci.core.collision import CollisionGuard, estimate_margin_m
from fieldbci.core.rates import CONTROL_DT_NS
from fieldbci.core.units import ns_to_s
from fieldbci.mission.loader import Mission


def guard_for_mission(mission: Mission) -> CollisionGuard | None:
    """The guard of `mission`'s `swarm.collision_prevention_m` at the control rate, keeping the
    estimates' error on top; None when the mission leaves it unset."""
    cp_m = mission.swarm.collision_prevention_m
    if cp_m is None:
        return None
    return CollisionGuard(cp_m, ["master", *mission.swarm.slots], ns_to_s(CONTROL_DT_NS),
                          estimate_margin_m(mission.sensors.gps_noise_m))
