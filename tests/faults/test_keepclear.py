"""The keep-clear geometry both stacks fly (`fieldbci.faults.keepclear`), with numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.core.records import MasterBroadcast
from fieldbci.faults.keepclear import (
    LOOKAHEAD_S,
    MAX_PUSH_MPS,
    PUSH_GAIN_PER_S,
    Departure,
    exit_point_ne_m,
    keep_clear_position,
    keep_clear_velocity,
    make_zone,
    mission_escape_offsets_frd_m,
    neighbour_clear_m,
    zone_radius_m,
)
from fieldbci.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def test_no_zone_returns_the_very_command() -> None:
    v, p = np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, -6.0])
    assert keep_clear_velocity(p, v, [])[0] is v
    assert keep_clear_position(p, [])[0] is p


def test_inside_a_column_the_command_points_out_and_grows_with_the_depth() -> None:
    z = make_zone(3, (10.0, 0.0, -20.0), landing=False, radius_m=2.5)
    # 1 m from the axis, commanded straight at it at 4 m/s: the inward part is gone and it
    # leaves at PUSH_GAIN_PER_S per metre inside; the along-the-edge part stays.
    v, acted = keep_clear_velocity(np.array([9.0, 0.0, -25.0]), np.array([4.0, 1.0, 0.5]), [z])
    assert acted == [3]
    assert v[0] == pytest.approx(-PUSH_GAIN_PER_S * 1.5, abs=0.01) and v[1] == pytest.approx(1.0) and v[2] == 0.5
    # Deep inside the push saturates.
    v, _ = keep_clear_velocity(np.array([10.0, 0.01, -25.0]), np.zeros(3), [z])
    assert v[1] == pytest.approx(min(PUSH_GAIN_PER_S * 2.49, MAX_PUSH_MPS)) and abs(v[0]) < 1e-9


def test_outside_it_may_close_only_as_fast_as_it_stops_at_the_edge() -> None:
    z = make_zone(1, (0.0, 0.0, -20.0), landing=False, radius_m=2.5)
    # 4 m from the axis closing at 3 m/s: within the lookahead; limited to 1.5 m / LOOKAHEAD_S.
    v, acted = keep_clear_velocity(np.array([0.0, 4.0, -10.0]), np.array([0.0, -3.0, 0.0]), [z])
    assert acted == [1] and v[1] == pytest.approx(-1.5 / LOOKAHEAD_S)
    # Moving away, or too far to reach it within the lookahead: untouched.
    away = np.array([0.0, 3.0, 0.0])
    assert keep_clear_velocity(np.array([0.0, 4.0, -10.0]), away, [z])[0] is away
    far = np.array([0.0, -3.0, 0.0])
    assert keep_clear_velocity(np.array([0.0, 6.0, -10.0]), far, [z])[0] is far


def test_a_push_never_drives_a_vehicle_into_a_neighbour_on_its_layer() -> None:
    # spiral_8's geometry (seed 14002): a zone about `back` (FRD -3, 0); `back_left_up` 3 m
    # above it, just inside the zone's column, and `up` 2.2 m ahead of it on its layer, where the
    # push would take it. The push toward `up` is cut to what stops 2 m from it within the
    # lookahead; the sideways part of the push stays.
    clear = neighbour_clear_m(1.5)
    assert clear == pytest.approx(2.0)
    z = make_zone(5, (-3.0, 0.0, -20.0), landing=False, radius_m=3.0)
    p = np.array([-2.0, -1.5, -23.0])  # 1.8 m from the axis, 1.2 m inside
    up = np.array([[0.2, -1.5, -23.0]])
    free, acted = keep_clear_velocity(p, np.zeros(3), [z])
    assert acted == [5] and free[0] > 0.5  # without neighbours it leaves toward `up`
    v, acted = keep_clear_velocity(p, np.zeros(3), [z], up, clear_m=clear)
    assert acted == [5]
    assert v[0] <= (2.2 - clear) / LOOKAHEAD_S + 1e-9 and v[0] == pytest.approx(0.2 / LOOKAHEAD_S)
    assert v[1] == pytest.approx(free[1])  # the sideways part of the push is kept
    # A neighbour on another layer (3 m below) or not in the way is not a limit.
    below = up + np.array([0.0, 0.0, 3.0])
    assert np.allclose(keep_clear_velocity(p, np.zeros(3), [z], below, clear_m=clear)[0], free)
    # Closing speeds are relative: `up` flying what the pushed vehicle flies (the formation
    # flies together) is no limit on it; the same `up` at rest is.
    along = np.array([1.0, 0.0, 0.0])
    alone, _ = keep_clear_velocity(p, along, [z])
    same, _ = keep_clear_velocity(p, along, [z], up, alone[None, :], clear_m=clear)
    assert np.allclose(same, alone) and alone[0] > 1.0
    still, _ = keep_clear_velocity(p, along, [z], up, np.zeros((1, 3)), clear_m=clear)
    assert still[0] == pytest.approx(0.2 / LOOKAHEAD_S)
    # Without a zone acting the command is the very object, neighbours or not.
    cmd = np.array([2.0, 0.0, 0.0])
    assert keep_clear_velocity(np.array([10.0, 10.0, -23.0]), cmd, [z], up, clear_m=clear)[0] is cmd


def test_between_two_zones_the_pushes_add_up_and_leave_sideways() -> None:
    a = make_zone(3, (0.0, -2.0, -20.0), landing=False, radius_m=3.0)
    b = make_zone(5, (0.0, 2.0, -20.0), landing=False, radius_m=3.0)
    # Just north of the midpoint, at rest: the east-west pushes cancel, the north ones add.
    v, acted = keep_clear_velocity(np.array([0.2, 0.0, -20.0]), np.zeros(3), [a, b])
    assert acted == [3, 5] and abs(v[1]) < 1e-9 and v[0] > 0.1
    # Its way out is where the two edges cross, sqrt(3^2 - 2^2) m north of the midpoint, not
    # from one zone into the other (the spiral_8 link-loss squeeze: 0.56 m before).
    assert exit_point_ne_m(np.array([0.2, 0.0, -20.0]), [a, b]) == pytest.approx((5 ** 0.5, 0.0), abs=0.01)
    # Commanded west into zone 3: it still goes north, and not west.
    v, _ = keep_clear_velocity(np.array([0.2, 0.0, -20.0]), np.array([0.0, -2.0, 0.0]), [a, b])
    assert v[0] > 0.1 and v[1] > -0.1


def test_a_landing_vehicle_only_clears_the_column_below_it() -> None:
    z = make_zone(1, (0.0, 0.0, -23.0), landing=True, radius_m=2.5)  # lands from 23 m up
    assert z.top_down_m == pytest.approx(-25.5)
    above = np.zeros(3)
    assert keep_clear_velocity(np.array([0.0, 0.5, -26.0]), above, [z])[0] is above  # 3 m above it
    assert keep_clear_velocity(np.array([0.0, 0.5, -20.0]), np.zeros(3), [z])[1] == [1]  # 3 m below it
    t, acted = keep_clear_position(np.array([0.0, 1.0, -20.0]), [z])
    assert acted == [1] and t[1] == pytest.approx(2.5, abs=0.01) and t[0] == pytest.approx(0.0) and t[2] == -20.0


def test_escape_slots_clear_every_other_column() -> None:
    """spiral_5: up/down escape 7.5 m to the left (the spiral's centre is on the right), the others
    outward along their own offset; each escape slot's zone ends ESCAPE_MARGIN_M (1.5 m) or more
    from every other slot's column and from the master's."""
    for name in ("spiral_5", "spiral_8"):
        m = load_mission(MISSIONS / f"{name}.yaml")
        off = m.slot_offsets_frd_m()
        esc = mission_escape_offsets_frd_m(m)
        assert esc[:, 2] == pytest.approx(off[:, 2])  # on its own altitude
        cols = np.vstack([np.zeros((1, 2)), off[:, :2]])
        for i in range(len(off)):
            others = np.delete(cols, i + 1, axis=0)
            gap = np.hypot(*(others - esc[i, :2]).T).min() - zone_radius_m(m.swarm.min_separation_m)
            assert gap >= 1.5 - 1e-9, (name, i, gap)
        if name == "spiral_5":
            assert esc[:2, :2] == pytest.approx(np.array([[0.0, -7.5], [0.0, -7.5]]))
            assert esc[4, :2] == pytest.approx(np.array([-4.5, 0.0]))  # back: straight back


def test_departure_leaves_on_a_fix_loss_flies_the_escape_slot_and_rejoins() -> None:
    dep = Departure(np.array([0.0, -7.0, -3.0]))
    assert dep.step(True) is None and not dep.active
    assert dep.step(False) == "leave_formation" and dep.active
    assert dep.step(False) is None
    # Master at the origin facing north, hovering: the command heads west (FRD right is east).
    b = MasterBroadcast(t_sent_ns=0, pos_ned_m=(0.0, 0.0, -20.0), vel_ned_mps=(0.0, 0.0, 0.0), yaw_rad=0.0,
                        vel_cmd_ned_mps=(0.0, 0.0, 0.0), phase=1)
    v = dep.velocity(b, 0.1, np.array([0.0, 0.0, -23.0]))
    assert v[1] < -3.9 and abs(v[0]) < 1e-9 and abs(v[2]) < 1e-9  # 7 m off: the correction's 4 m/s cap
    assert dep.velocity(None, float("inf"), np.zeros(3)) == pytest.approx(np.zeros(3))
    assert dep.step(True) == "rejoin_formation" and not dep.active
