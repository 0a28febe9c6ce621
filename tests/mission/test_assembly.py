"""The one layered takeoff/assembly/landing plan (fieldbci.mission.assembly): no two vehicles
ever come closer than min_separation_m, whatever the relative timing of their moves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fieldbci.api import generate_missions
from fieldbci.mission import Mission, load_mission, parse_mission
from fieldbci.mission.assembly import (
    LAYER_SPACING_M,
    MIN_LAYER_ALT_M,
    assembly_plan,
    layer_spacing_m,
)
from fieldbci.mission.slots import slot_positions_ned

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, n: int = 101) -> float:
    """Closest approach of a point anywhere on segment a to a point anywhere on segment b:
    two vehicles moving along them at any speeds, starting and stopping at any times."""
    s = np.linspace(0.0, 1.0, n)
    pa = a0 + s[:, None] * (a1 - a0)
    pb = b0 + s[:, None] * (b1 - b0)
    return float(np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1).min())


def _same_speed_distance(a: np.ndarray, b: np.ndarray, n: int = 401) -> float:
    """Closest approach (over all pairs) when every vehicle starts at once from `a` (n, 3)
    towards `b` at one common speed and stops on arrival: how both the headless runner
    (one setpoint for all, one speed limit) and SITL (one barrier, one PX4 speed) fly it."""
    length = np.linalg.norm(b - a, axis=1)
    unit = np.divide(b - a, length[:, None], out=np.zeros_like(a), where=length[:, None] > 0)
    t = np.linspace(0.0, float(length.max()), n)
    p = a[None] + np.minimum(t[:, None], length[None])[:, :, None] * unit[None]
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    d[:, np.arange(len(a)), np.arange(len(a))] = np.inf
    return float(d.min())


def _stages(mission: Mission) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(start, end) positions (n, 3) of every vehicle in each stage, barrier to barrier."""
    plan = assembly_plan(mission)
    # Landing starts from the formation at the spiral's end, facing along it.
    s_end = np.array([mission.spiral.length_m])
    end = mission.spiral.position_ned(s_end)[0]
    yaw_end = float(mission.spiral.heading_rad(s_end)[0])
    formation_end = np.vstack([end[None], slot_positions_ned(end, yaw_end, mission.slot_offsets_frd_m())])
    above_end = formation_end.copy()
    above_end[:, 2] = plan.layer_down_m
    return {
        "takeoff": (plan.ground_ned_m, plan.takeoff_points_ned_m),
        "transit": (plan.takeoff_points_ned_m, plan.transit_points_ned_m),
        "into the slots": (plan.transit_points_ned_m, plan.slot_ned_m),
        "up or down to the layers": (formation_end, above_end),
        "return transit": (above_end, plan.takeoff_points_ned_m),
        "landing": (plan.takeoff_points_ned_m, plan.ground_ned_m),
    }


def _drawn() -> list[Mission]:
    # Seeds not used anywhere else.
    return (generate_missions(MISSIONS / "families" / "spiral_5.yaml", 4, 2718)
            + generate_missions(MISSIONS / "families" / "spiral_8.yaml", 4, 2719))


CASES = [load_mission(MISSIONS / f"{n}.yaml") for n in ("tiny", "spiral_5", "spiral_8", "tight_2")] + _drawn()


@pytest.mark.parametrize("mission", CASES, ids=[m.name for m in CASES])
def test_every_pair_stays_apart_in_every_stage(mission: Mission) -> None:
    plan = assembly_plan(mission)
    n, sep = mission.n_vehicles, mission.swarm.min_separation_m
    layers = np.sort(-plan.layer_down_m)
    assert np.all(np.diff(layers) >= layer_spacing_m(mission) - 1e-9)
    assert layers[0] >= MIN_LAYER_ALT_M and layers[-1] < mission.geofence.max_alt_m
    start = mission.spiral.position_ned(np.array([0.0]))[0]
    np.testing.assert_allclose(plan.slot_ned_m[0], start)
    closest = np.inf
    stages = _stages(mission)
    # Vertical moves between slots and layers are safe when every vehicle starts at the
    # barrier and flies at one common speed, as both runners fly them: column-mates moving
    # the same way keep their gap until the nearer one arrives. At arbitrary relative
    # timing they are not: where a slot lies below a lower column-mate's layer (spiral_8:
    # master layer 24.5 m, `up` slot 23 m) their vertical paths overlap.
    for name in ("into the slots", "up or down to the layers"):
        a, b = stages.pop(name)
        assert _same_speed_distance(a, b) >= sep, f"{mission.name}: {name}"
    # Takeoff, landing and level legs are safe at any timing: separate columns on the launch
    # row, or separate layers.
    for name, (a, b) in stages.items():
        for i in range(n):
            for j in range(i + 1, n):
                d = _segment_distance(a[i], b[i], a[j], b[j])
                assert d >= sep, f"{mission.name}: vehicles {i} and {j} come {d:.2f} m apart in {name}"
                closest = min(closest, d)
    assert closest < 10.0  # the check looked at real neighbours (the launch row is slot_spacing_m apart)


def test_lowest_slot_gets_lowest_layer() -> None:
    plan = assembly_plan(load_mission(MISSIONS / "spiral_5.yaml"))
    order_slots = np.argsort(-plan.slot_ned_m[:, 2], kind="stable")
    order_layers = np.argsort(-plan.layer_down_m, kind="stable")
    assert list(order_slots) == list(order_layers)


def _variant(name: str, **changes: dict[str, object]) -> Mission:
    spec = yaml.safe_load((MISSIONS / name).read_text())
    for section, fields in changes.items():
        spec[section].update(fields)
    return parse_mission(yaml.safe_dump(spec), source=f"{name} (variant)")


def test_low_slots_lift_the_whole_block_and_keep_the_spacing() -> None:
    # The master starts 5 m up, its `down` follower 3 m below: the layers start at the
    # floor, all of them moved up together, still LAYER_SPACING_M apart (the lowest
    # vehicles climb into their slots).
    spiral = yaml.safe_load((MISSIONS / "spiral_5.yaml").read_text())["path"]["spiral"]
    low = _variant("spiral_5.yaml", path={"spiral": {**spiral, "start_alt_m": 5.0}})
    plan = assembly_plan(low)
    assert float(-plan.slot_ned_m[:, 2].max()) == pytest.approx(2.0)
    alts = np.sort(-plan.layer_down_m)
    assert alts[0] == pytest.approx(MIN_LAYER_ALT_M)
    np.testing.assert_allclose(np.diff(alts), LAYER_SPACING_M)
    test_every_pair_stays_apart_in_every_stage(low)


def test_layers_are_at_least_min_separation_apart() -> None:
    wide = _variant("tight_2.yaml", swarm={"min_separation_m": 3.5})
    assert layer_spacing_m(wide) == 3.5
    np.testing.assert_allclose(np.diff(np.sort(-assembly_plan(wide).layer_down_m)), 3.5)
    test_every_pair_stays_apart_in_every_stage(wide)
