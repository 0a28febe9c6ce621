"""The flight-plan prediction of the master (fieldbci.mission.predict) against the guidance itself:
over a message's age the plan follows the carrot through turns, speed ramps and hover stops,
where the straight-line guess leaves the turn."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fieldbci.mission import Mission, load_mission
from fieldbci.mission.guidance import MasterGuidance, Phase, plan_fields
from fieldbci.mission.predict import FlightPlan

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
DT_S = 0.05


Track = list[tuple[float, np.ndarray, float, float, int, int, float]]


def _fly_carrot(mission: Mission, t_end_s: float) -> Track:
    """The guidance flown by a perfect tracker, formation always settled: (t, carrot position,
    s, speed, hover index, phase, hover elapsed) per step."""
    g = MasterGuidance(mission, 1)
    pos = mission.spiral.position_ned(np.array([0.0]))
    out: Track = []
    t = 0.0
    while t < t_end_s:
        o = g.step(t, DT_S, pos, np.array([True]))
        pos = mission.spiral.position_ned(g.s_m.copy())
        s, v, hi, hover_t = plan_fields(g)
        out.append((t, pos[0].copy(), s, v, hi, int(o.phase[0]), hover_t))
        t += DT_S
    return out


def test_plan_follows_the_carrot_through_turns_ramps_and_hovers() -> None:
    m = load_mission(MISSIONS / "spiral_5.yaml")
    plan = FlightPlan.from_mission(m)
    track = _fly_carrot(m, 120.0)
    age_steps = 60  # 3 s old messages, 15 lost broadcasts at 5 Hz
    plan_err, line_err = [], []
    for i in range(0, len(track) - age_steps, 7):
        _, p0, s0, v0, hi0, ph0, hover_t0 = track[i]
        p1 = track[i + age_steps][1]
        vel0 = (track[i + 1][1] - p0) / DT_S
        yaw0 = math.atan2(vel0[1], vel0[0])
        pred = plan.predict(p0, vel0, yaw0, s0, v0, hi0, ph0, age_steps * DT_S, hover_t0)
        plan_err.append(float(np.linalg.norm(pred.pos_ned_m - p1)))
        line_err.append(float(np.linalg.norm(p0 + vel0 * age_steps * DT_S - p1)))
    plan_err_a, line_err_a = np.array(plan_err), np.array(line_err)
    # The spiral's turns, ramps and hover stops put a 3 s straight-line guess metres off; the
    # plan stays within the discretisation of the carrot's speed profile (measured: 95th
    # percentile 0.11 m, worst 0.32 m at a hover's end).
    assert float(np.percentile(plan_err_a, 95)) < 0.25, np.percentile(plan_err_a, 95)
    assert float(plan_err_a.max()) < 0.6, plan_err_a.max()
    assert float(line_err_a.max()) > 2.0 and float(np.median(line_err_a)) > 4.0 * float(np.median(plan_err_a))


def test_hover_holds_and_no_plan_point_is_a_straight_line() -> None:
    m = load_mission(MISSIONS / "spiral_5.yaml")
    plan = FlightPlan.from_mission(m)
    pos, vel = np.array([5.0, 6.0, -20.0]), np.array([1.0, 2.0, 0.0])
    # In a hover the master holds wherever it was, whatever its (noisy) velocity said.
    hov = plan.predict(pos, vel, 0.3, float(plan.hover_s_m[0]), 0.0, 0, int(Phase.HOVER), 4.0)
    np.testing.assert_allclose(hov.pos_ned_m, pos)
    assert float(hov.turned_rad) == 0.0 and math.isclose(float(hov.yaw_rad), 0.3)
    # Never past the next hover point: a cruise message 1 m before it, 10 s old, stops there.
    s_stop = float(plan.hover_s_m[0])
    on_plan = m.spiral.position_ned(np.array([s_stop - 1.0]))[0]
    near = plan.predict(on_plan, vel, 0.0, s_stop - 1.0, 2.0, 0, int(Phase.CRUISE), 10.0)
    np.testing.assert_allclose(near.pos_ned_m, m.spiral.position_ned(np.array([s_stop]))[0], atol=1e-6)
    assert float(np.linalg.norm(near.vel_ned_mps)) < 1e-6
    # A broadcast without a plan point (before the cruise): position + velocity x age.
    line = plan.predict(pos, vel, 0.0, math.nan, 0.0, -1, int(Phase.CRUISE), 2.0)
    np.testing.assert_allclose(line.pos_ned_m, pos + 2.0 * vel)
    # The master's offset from the plan travels with it (a 2 m lag stays a 2 m lag, turned).
    s0 = 100.0  # between hover points 0 (78.7 m) and 1, far from braking
    assert plan.hover_s_m[0] < s0 < plan.hover_s_m[1] - 40.0
    p_plan = m.spiral.position_ned(np.array([s0]))[0]
    lagged = plan.predict(p_plan + np.array([0.0, 0.0, 2.0]), vel, 0.0, s0, m.path.cruise_speed_mps, 1,
                          int(Phase.CRUISE), 1.0)
    p_ahead = m.spiral.position_ned(np.array([s0 + m.path.cruise_speed_mps]))[0]
    np.testing.assert_allclose(lagged.pos_ned_m, p_ahead + np.array([0.0, 0.0, 2.0]), atol=1e-6)
