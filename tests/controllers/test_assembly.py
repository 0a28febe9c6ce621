"""The layered assembly plan: no two vehicles ever come closer than min_separation_m."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.controllers.assembly import LAYER_GAP_M, assembly_plan
from fieldbci.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _stage_paths(plan, n_samples: int = 200) -> list[np.ndarray]:
    """Positions (T, n, 3) of every vehicle in each stage, moving at proportional speed."""
    n = plan.n_vehicles
    takeoff_end = plan.ground_ned_m.copy()
    takeoff_end[:, 2] = plan.layer_down_m
    transit_end = np.array([plan.transit_ned_m(k) for k in range(n)])
    slot_end = plan.slot_ned_m
    s = np.linspace(0.0, 1.0, n_samples)[:, None, None]
    stages = []
    for a, b in ((plan.ground_ned_m, takeoff_end), (takeoff_end, transit_end), (transit_end, slot_end)):
        stages.append(a[None] + s * (b - a)[None])
    return stages


def _min_pair_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    n = p.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return float(d.min())


@pytest.mark.parametrize("name", ["tiny.yaml", "spiral_5.yaml", "spiral_8.yaml"])
def test_layers_are_apart_and_stages_never_cross(name: str) -> None:
    mission = load_mission(MISSIONS / name)
    plan = assembly_plan(mission)
    layers = np.sort(plan.layer_down_m)
    assert np.all(np.diff(layers) >= LAYER_GAP_M - 1e-9)
    # Every vehicle ends in its slot: the master at the spiral start, the followers around it.
    start = mission.spiral.position_ned(np.array([0.0]))[0]
    assert np.allclose(plan.slot_ned_m[0], start)
    dist = np.linalg.norm(plan.slot_ned_m[1:] - start, axis=1)
    assert np.allclose(dist, np.linalg.norm(mission.slot_offsets_frd_m(), axis=1))
    # Takeoff altitudes are above ground and below the fence.
    alts = [plan.takeoff_alt_m(k) for k in range(plan.n_vehicles)]
    assert min(alts) >= 2.0 and max(alts) < mission.geofence.max_alt_m
    for stage in _stage_paths(plan):
        # Vertical stages keep columns apart; the level stage keeps layers apart.
        assert _min_pair_distance(stage) >= mission.swarm.min_separation_m, name


def test_lowest_slot_gets_lowest_layer() -> None:
    mission = load_mission(MISSIONS / "spiral_5.yaml")
    plan = assembly_plan(mission)
    order_slots = np.argsort(-plan.slot_ned_m[:, 2], kind="stable")
    order_layers = np.argsort(-plan.layer_down_m, kind="stable")
    assert list(order_slots) == list(order_layers)
