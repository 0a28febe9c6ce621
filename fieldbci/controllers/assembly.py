"""Takeoff and assembly without crossing paths: the plan every vehicle's controller follows.

The vehicles start on the ground in a row; their slots around the spiral's start point lie
elsewhere. Flying straight there could bring two of them closer than `min_separation_m`.
The plan: (1) every vehicle takes off vertically to its own *layer* altitude, layers
`LAYER_GAP_M` apart; (2) all fly level, each in its layer, to the column above or below its
slot; (3) all move vertically into their slots. Layers are ranked by slot altitude (lowest
slot, lowest layer), so vehicles that share a column (master, `up`, `down`) keep their
vertical order while they move into it and never pass through each other. A barrier
between stages (`Fleet.stage`) keeps the stages apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import ground_offsets_ned_m, slot_positions_ned

LAYER_GAP_M = 2.5


@dataclass(frozen=True)
class AssemblyPlan:
    """Per vehicle (0 = master): ground start, layer altitude, slot at the spiral start (NED m)."""

    ground_ned_m: NDArray[np.float64]  # (n, 3)
    layer_down_m: NDArray[np.float64]  # (n,) NED down of each vehicle's transit layer
    slot_ned_m: NDArray[np.float64]  # (n, 3) formation positions at the spiral start
    yaw0_rad: float  # master's heading at the spiral start

    @property
    def n_vehicles(self) -> int:
        return len(self.layer_down_m)

    def takeoff_alt_m(self, k: int) -> float:
        """Height above home of vehicle k's layer (what MIS_TAKEOFF_ALT is set to)."""
        return float(-self.layer_down_m[k])

    def transit_ned_m(self, k: int) -> tuple[float, float, float]:
        s = self.slot_ned_m[k]
        return (float(s[0]), float(s[1]), float(self.layer_down_m[k]))

    def slot(self, k: int) -> tuple[float, float, float]:
        s = self.slot_ned_m[k]
        return (float(s[0]), float(s[1]), float(s[2]))


def assembly_plan(mission: Mission) -> AssemblyPlan:
    """The layered takeoff/assembly plan of `mission` (deterministic: every controller agrees)."""
    n = mission.n_vehicles
    start = mission.spiral.position_ned(np.array([0.0]))[0]
    tangent = mission.spiral.tangent_ned(np.array([0.0]))[0]
    yaw0 = math.atan2(float(tangent[1]), float(tangent[0]))
    followers = slot_positions_ned(start, yaw0, mission.slot_offsets_frd_m())
    slots = np.vstack([start[None, :], followers])
    # Lowest slot (largest NED down) gets the lowest layer; ties keep vehicle order.
    order = sorted(range(n), key=lambda k: (-slots[k, 2], k))
    base_down = float(slots[:, 2].min())  # the highest slot: layers start at or above it
    layer = np.zeros(n)
    for rank, k in enumerate(order):
        layer[k] = base_down - LAYER_GAP_M * rank
    # Shift all layers down as a block so the lowest layer sits at the lowest slot's
    # altitude: no higher than needed, and still LAYER_GAP_M apart.
    layer += float(slots[:, 2].max()) - float(layer.max())
    layer = np.minimum(layer, -2.0)  # at least 2 m above ground whatever the slots
    ground = ground_offsets_ned_m(n, mission.swarm.slot_spacing_m)
    return AssemblyPlan(ground_ned_m=ground, layer_down_m=layer, slot_ned_m=slots, yaw0_rad=yaw0)
