"""The collision-prevention limit (`fieldbci.core.collision`) in numbers, and the mission and
family fields that switch it on (bad values are exit-2 errors naming the field)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fieldbci.core.collision import CollisionGuard, limit_closing
from fieldbci.mission import MissionError, parse_mission
from fieldbci.mission.guard import guard_for_mission

REPO = Path(__file__).resolve().parents[2]


def _lim(p: list[float], v: list[float], others: list[list[float]], ov: list[list[float]], d: float = 2.0
         ) -> tuple[np.ndarray, list[int]]:
    return limit_closing(np.array(p, float), np.array(v, float), np.array(others, float), np.array(ov, float), d)


def test_closing_on_a_vehicle_at_rest_is_limited_to_stop_at_the_distance() -> None:
    # 3 m north of us, at rest; we fly 5 m/s north and 1 m/s east: we may close at (3 - 2) / 1 s.
    out, acted = _lim([0, 0, 0], [5, 1, 0], [[3, 0, 0]], [[0, 0, 0]])
    assert acted == [0]
    assert out == pytest.approx([1.0, 1.0, 0.0])  # the sideways part is left alone


def test_a_neighbour_flying_the_same_velocity_is_not_in_the_way() -> None:
    out, acted = _lim([0, 0, 0], [9, 0, 0], [[2.5, 0, 0]], [[9, 0, 0]])
    assert acted == [] and out == pytest.approx([9.0, 0.0, 0.0])


def test_inside_the_distance_it_backs_away() -> None:
    # 1.5 m from a vehicle at rest, 0.5 m short of 2 m: it opens at 1.5 /s * 0.5 m = 0.75 m/s.
    out, acted = _lim([0, 0, 0], [0, 0, 0], [[0, 1.5, 0]], [[0, 0, 0]])
    assert acted == [0] and out == pytest.approx([0.0, -0.75, 0.0])
    # ...at most 3 m/s however deep.
    out, _ = _lim([0, 0, 0], [0, 0, 0], [[0, 0.01, 0]], [[0, 0, 0]])
    assert out == pytest.approx([0.0, -2.985, 0.0])


def test_a_vehicle_stacked_above_is_kept_clear_too() -> None:
    out, acted = _lim([0, 0, -10], [0, 0, -4], [[0, 0, -13]], [[0, 0, 0]])  # climbing into it
    assert acted == [0] and out == pytest.approx([0.0, 0.0, -1.0])


def test_the_closing_it_cannot_shed_within_the_response_lag_counts_against_the_gap() -> None:
    # 3 m from a vehicle at rest, asking 1 m/s toward it: allowed without knowing how fast we fly.
    out, acted = _lim([0, 0, 0], [1, 0, 0], [[3, 0, 0]], [[0, 0, 0]])
    assert acted == [] and out == pytest.approx([1.0, 0.0, 0.0])
    # Flying 1.6 m/s at it now: 0.8 m of the 1 m gap goes before a new command takes hold,
    # so the command may close at 0.2 m/s only.
    out, acted = limit_closing(np.zeros(3), np.array([1.0, 0, 0]), np.array([[3.0, 0, 0]]), np.zeros((1, 3)), 2.0,
                               own_vel_ned_mps=np.array([1.6, 0, 0]))
    assert acted == [0] and out == pytest.approx([0.2, 0.0, 0.0])
    # Faster still (3 m/s now: 1.5 m would go): the gap is used up, it backs away (0.5 m short).
    out, _ = limit_closing(np.zeros(3), np.array([1.0, 0, 0]), np.array([[3.0, 0, 0]]), np.zeros((1, 3)), 2.0,
                           own_vel_ned_mps=np.array([3.0, 0, 0]))
    assert out == pytest.approx([-0.75, 0.0, 0.0])
    # Opening now (flying away) gives no credit: the plain limit.
    out, _ = limit_closing(np.zeros(3), np.array([5.0, 0, 0]), np.array([[3.0, 0, 0]]), np.zeros((1, 3)), 2.0,
                           own_vel_ned_mps=np.array([-2.0, 0, 0]))
    assert out == pytest.approx([1.0, 0.0, 0.0])


def test_the_estimate_margin_is_kept_on_top_of_the_distance() -> None:
    # margin 0.4 m: 3 m away, the command may close at (3 - 2.4) / 1 s.
    out, acted = limit_closing(np.zeros(3), np.array([5.0, 0, 0]), np.array([[3.0, 0, 0]]), np.zeros((1, 3)), 2.0,
                               margin_m=0.4)
    assert acted == [0] and out == pytest.approx([0.6, 0.0, 0.0])
    # and the guard of a mission takes sqrt(2) gps_noise_m (tiny.yaml's default 0.3 m: 0.42 m)
    g = guard_for_mission(parse_mission(_tiny(collision_prevention_m=2.0), source="tiny"))
    assert g is not None and g.margin_m == pytest.approx(0.3 * 2 ** 0.5)


def test_far_vehicles_and_opening_commands_are_left_alone() -> None:
    out, acted = _lim([0, 0, 0], [5, 0, 0], [[20, 0, 0], [-1.0, 0, 0]], [[0, 0, 0], [0, 0, 0]], d=0.5)
    assert acted == [] and out == pytest.approx([5.0, 0.0, 0.0])


def test_the_guard_reports_each_episode_once_with_how_long_and_how_close() -> None:
    g = CollisionGuard(2.0, ["master", "left", "right"], 0.05)
    p, others = np.zeros(3), np.array([[1.8, 0.0, 0.0]])
    events = []
    for step in range(10):  # 0.5 s of acting against the master
        _, ev = g.limit(1, step * 50_000_000, p, np.array([1.0, 0, 0]), [0], others, np.zeros((1, 3)))
        events += ev
    assert [e.kind for e in events] == ["collision_prevention"]
    assert "master at 1.80 m" in events[0].message
    # 2 s later with nothing near: the episode ends (gap 1 s), then the end event says 0.5 s.
    _, ev = g.limit(1, 2_500_000_000, p, np.array([1.0, 0, 0]), [2], np.array([[30.0, 0, 0]]), np.zeros((1, 3)))
    assert [e.kind for e in ev] == ["collision_prevention_end"]
    assert "limited 0.5 s" in ev[0].message and "nearest 1.80 m" in ev[0].message
    assert g.finish(3_000_000_000) == []  # nothing left open


def _closing(out: np.ndarray, u: np.ndarray) -> float:
    return float(out @ (u / np.linalg.norm(u)))


def test_backing_away_from_one_vehicle_does_not_push_into_another() -> None:
    """The geometry of spiral_5-s9100-000 in 3 s bursts (run seed 5001, session 18's 0.82 m):
    the master 2.2 m above and ahead, a neighbour 3 m below and behind, the follower closing on
    the neighbour at 3 m/s and commanded on at 5 m/s. Backing away from the neighbour alone
    points the command at the master (one pass over the limits: +0.65 m/s toward it, where
    0.2 m/s is what its limit allows); every limit holds together."""
    u_master = np.array([-0.04, 0.63, -0.78])
    u_other = np.array([0.1, -0.93, 0.36])
    u_m, u_o = u_master / np.linalg.norm(u_master), u_other / np.linalg.norm(u_other)
    out, acted = limit_closing(np.zeros(3), 5.0 * u_o, np.array([2.2 * u_m, 3.0 * u_o]), np.zeros((2, 3)), 2.0,
                               own_vel_ned_mps=3.0 * u_o)
    # The neighbour: gap 3 - 2 - 3 m/s x 0.5 s = -0.5 m, so it must open at 0.75 m/s; the
    # master: gap 0.2 m (we do not close on it now), so at most 0.2 m/s toward it.
    assert _closing(out, u_o) <= -0.75 + 1e-6 and _closing(out, u_m) <= 0.2 + 1e-6, out
    assert sorted(acted) == [0, 1]
    # The conflict is real: the neighbour's limit alone points the command at the master.
    alone, _ = limit_closing(np.zeros(3), 5.0 * u_o, np.array([3.0 * u_o]), np.zeros((1, 3)), 2.0,
                             own_vel_ned_mps=3.0 * u_o)
    assert _closing(alone, u_m) > 0.6, alone


def test_boxed_in_the_nearest_vehicle_s_limit_holds() -> None:
    # The master 1.8 m straight above (0.2 m short: open at 0.3 m/s, i.e. descend), a neighbour
    # 2.1 m straight below (may be closed on at 0.1 m/s): no command keeps both.
    out, acted = _lim([0, 0, 0], [0, 0, 0], [[0, 0, -1.8], [0, 0, 2.1]], [[0, 0, 0], [0, 0, 0]])
    assert out[2] >= 0.3 - 1e-9, out  # away from the master, the nearer one
    assert sorted(acted) == [0, 1]


def _tiny(**swarm: object) -> str:
    spec = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    spec["swarm"].update(swarm)
    return yaml.safe_dump(spec)


def test_a_guard_wider_than_the_slots_is_refused_naming_the_field() -> None:
    with pytest.raises(MissionError) as err:
        parse_mission(_tiny(collision_prevention_m=3.0), source="tiny")  # slots 3 m apart
    assert any(d.startswith("swarm.collision_prevention_m: 3 m plus the estimates' error (0.42 m")
               and "not below the distance between the closest slots (3.00 m)" in d for d in err.value.details), err.value.details
    with pytest.raises(MissionError) as err:  # 2.7 m + 0.42 m does not fit between slots 3 m apart
        parse_mission(_tiny(collision_prevention_m=2.7), source="tiny")
    with pytest.raises(MissionError) as err:
        parse_mission(_tiny(collision_prevention_m=-1.0), source="tiny")
    assert any("swarm.collision_prevention_m" in d for d in err.value.details), err.value.details
    assert parse_mission(_tiny(collision_prevention_m=2.5), source="tiny").swarm.collision_prevention_m == 2.5


def test_validate_exits_2_on_a_bad_guard(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(_tiny(collision_prevention_m="wide"))
    p = subprocess.run([sys.executable, "-m", "fieldbci", "validate", str(f)], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert "swarm.collision_prevention_m" in p.stderr + p.stdout and "Traceback" not in p.stderr
