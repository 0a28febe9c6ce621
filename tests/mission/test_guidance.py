"""Master guidance: cruise speed, hover points, the settle rule, and the expert follower law."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.mission import load_mission
from fieldbci.mission.formation import expert_follower_velocity, formation_settled, slot_errors_m
from fieldbci.mission.guidance import MasterGuidance, Phase

REPO = Path(__file__).resolve().parents[2]


def _fly(settled_after_s: float = 0.0, mission: str = "spiral_5.yaml") -> dict[str, list[float]]:
    """Fly guidance with a perfect master; followers 'settle' `settled_after_s` into each hover."""
    m = load_mission(REPO / "missions" / mission)
    g = MasterGuidance(m, 1)
    pos = m.spiral.position_ned(0.0)[None]
    t, dt = 0.0, 0.05
    out: dict[str, list[float]] = {"start": [], "end": [], "speed": [], "done": []}
    hover_t0 = 0.0
    while t < 600:
        in_hover = g.phase[0] == Phase.HOVER
        settled = np.array([in_hover and (t - hover_t0) >= settled_after_s])
        o = g.step(t, dt, pos, settled)
        pos = pos + o.vel_cmd_ned_mps * dt
        out["speed"].append(float(np.linalg.norm(o.vel_cmd_ned_mps)))
        if o.hover_started[0]:
            out["start"].append(t)
            hover_t0 = t
        if o.hover_ended[0]:
            out["end"].append(t)
        if o.finished[0]:
            out["done"].append(t)
            break
        t += dt
    return out


def test_cruise_at_speed_and_four_hovers() -> None:
    r = _fly()
    assert len(r["start"]) == 4 and len(r["done"]) == 1
    assert max(r["speed"]) == pytest.approx(9.0, abs=0.05)
    # Each hover lasts hover_s (10 s) when the formation is settled at once.
    durations = np.array(r["end"]) - np.array(r["start"])
    assert durations == pytest.approx(np.full(4, 10.0), abs=0.06)
    # Cruise: 315 m at 9 m/s plus 4 stops (each costs v / a of lost time: 6 s at 1.5 m/s^2).
    m = load_mission(REPO / "missions" / "spiral_5.yaml")
    accel = m.path.accel_mps2
    assert accel == 1.5
    cruise_s = r["done"][0] - durations.sum()
    expected = m.spiral.length_m / 9.0 + 4 * 9.0 / accel
    # (discrete-time braking on the sqrt profile arrives a little early: ~0.3 s per stop)
    assert cruise_s == pytest.approx(expected, abs=1.5)
    # The speed changes at about accel_mps2, never as a step.
    dv = np.abs(np.diff(r["speed"])) / 0.05
    assert dv.max() <= accel * 1.5 + 0.01


def test_unsettled_formation_prolongs_hover_until_timeout() -> None:
    late = _fly(settled_after_s=14.0)
    never = _fly(settled_after_s=1e9)
    d_late = np.array(late["end"]) - np.array(late["start"])
    d_never = np.array(never["end"]) - np.array(never["start"])
    assert d_late == pytest.approx(np.full(4, 14.0), abs=0.06)
    # hover_s 10 + settle_timeout_s 30.
    assert d_never == pytest.approx(np.full(4, 40.0), abs=0.06)


def test_expert_follower_holds_slot_velocity() -> None:
    offsets = np.array([[0.0, -3.0, 0.0], [-3.0, 0.0, 0.0]])  # left, back
    master = np.array([[0.0, 0.0, -10.0]])
    yaw = np.array([0.0])
    rate = np.array([0.3])
    cmd = np.array([[9.0, 0.0, 0.0]])
    followers = np.array([[[0.0, -3.0, -10.0], [-3.0, 0.0, -10.0]]])  # exactly in slot
    v = expert_follower_velocity(master, yaw, rate, cmd, followers, offsets)
    # Turning right at 0.3 rad/s: the left slot (inside... outside of the turn) moves at
    # 9 + 0.3 * 3 = 9.9 m/s forward; the back slot gets a sideways -0.9 m/s component.
    assert v[0, 0] == pytest.approx([9.9, 0.0, 0.0])
    assert v[0, 1] == pytest.approx([9.0, -0.9, 0.0])
    err = slot_errors_m(master, yaw, followers + np.array([0.0, 0.5, 0.0]), offsets)
    assert err == pytest.approx(np.array([[0.5, 0.5]]))
    assert formation_settled(err, 1.0)[0]
    assert not formation_settled(err, 0.4)[0]
