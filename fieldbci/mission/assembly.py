"""Takeoff, assembly and return without crossing paths: the one plan that the headless
runner and every SITL vehicle's controller fly.

The vehicles start on the ground in a row; their slots around the spiral's start point lie
elsewhere. Flying straight there could bring two of them closer than `min_separation_m`.
The plan: (1) every vehicle takes off vertically to its own *layer* altitude; (2) all fly
level, each in its layer, to the column above or below its slot; (3) all move vertically
into their slots. Landing is the same in reverse: vertically to the layer where the
vehicle is, level to above its launch spot, down. A barrier between stages keeps the
stages apart (`Fleet.stage` in SITL, every vehicle's arrival headless).

Layers are ranked by slot altitude (lowest slot, lowest layer; ties by vehicle index), so
vehicles that share a column (master, `up`, `down`) keep their vertical order while they
move into it and never pass through each other. They are `layer_spacing_m` apart: at
least LAYER_SPACING_M and never less than the mission's `min_separation_m`, so two
vehicles in level flight are always that far apart. The lowest layer sits at the lowest
slot's altitude, or at MIN_LAYER_ALT_M if that is lower; the whole block moves up
together, so the floor never squeezes two layers closer (clamping each layer to a floor
would).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import ground_offsets_ned_m, slot_positions_ned

LAYER_SPACING_M = 2.5
MIN_LAYER_ALT_M = 5.0  # no level flight lower: clear of vehicles that landed early


def layer_spacing_m(mission: Mission) -> float:
    """Vertical gap between adjacent layers (m)."""
    return max(LAYER_SPACING_M, float(mission.swarm.min_separation_m))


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

    @property
    def takeoff_points_ned_m(self) -> NDArray[np.float64]:
        """(n, 3) end of each vertical takeoff (and start of each landing): launch spot, layer."""
        return np.column_stack([self.ground_ned_m[:, 0], self.ground_ned_m[:, 1], self.layer_down_m])

    @property
    def transit_points_ned_m(self) -> NDArray[np.float64]:
        """(n, 3) end of each level transit: above or below the slot, in the layer."""
        return np.column_stack([self.slot_ned_m[:, 0], self.slot_ned_m[:, 1], self.layer_down_m])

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
    slot_alt = -slots[:, 2]
    # Lowest slot gets the lowest layer; ties keep vehicle order.
    order = np.lexsort((np.arange(n), slot_alt))
    base_alt = max(float(slot_alt.min()), MIN_LAYER_ALT_M)
    layer_alt = np.empty(n)
    layer_alt[order] = base_alt + layer_spacing_m(mission) * np.arange(n)
    ground = ground_offsets_ned_m(n, mission.swarm.slot_spacing_m)
    return AssemblyPlan(ground_ned_m=ground, layer_down_m=-layer_alt, slot_ned_m=slots, yaw0_rad=yaw0)
