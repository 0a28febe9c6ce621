"""The guidance's commanded yaw rate: the path's heading rate at the carrot's speed, exact
under jittered control ticks (where differencing successive headings is not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.core.frames import wrap_pi
from fieldbci.mission import load_mission
from fieldbci.mission.guidance import MasterGuidance, Phase

ROOT = Path(__file__).resolve().parents[2]


def test_yaw_rate_is_speed_over_radius_under_jittered_ticks() -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")  # constant 18 m radius, 6 m/s
    g = MasterGuidance(mission, 1)
    rng = np.random.default_rng(0)
    t_s, prev_yaw = 0.0, None
    rates, diffs = [], []
    for _ in range(200):
        dt = float(rng.choice([0.025, 0.05, 0.075]))  # a busy event loop's ticks
        t_s += dt
        pos = mission.spiral.position_ned(g.s_m)  # a perfect tracker
        out = g.step(t_s, dt, pos, np.array([True]))
        if out.phase[0] != Phase.CRUISE or g.speed_mps[0] < mission.path.cruise_speed_mps - 1e-9:
            prev_yaw = None
            continue
        if prev_yaw is not None:
            rates.append(float(out.yaw_rate_cmd_radps[0]))
            diffs.append(float(wrap_pi(out.yaw_cmd_rad[0] - prev_yaw)) / dt)
        prev_yaw = float(out.yaw_cmd_rad[0])
    assert len(rates) > 30
    # Clockwise from above (heading increasing): +v / r about down.
    assert rates == pytest.approx([6.0 / 18.0] * len(rates), rel=2e-3)
    # The naive difference is off by up to the ratio of successive ticks (3x here).
    assert max(diffs) > 1.5 * 6.0 / 18.0


def test_yaw_rate_is_zero_while_hovering() -> None:
    mission = load_mission(ROOT / "missions" / "tight_2.yaml")
    g = MasterGuidance(mission, 1)
    seen_hover = 0
    for i in range(1, 400):
        out = g.step(i * 0.05, 0.05, mission.spiral.position_ned(g.s_m), np.array([True]))
        if out.phase[0] == Phase.HOVER and not out.hover_started[0]:
            seen_hover += 1
            assert out.yaw_rate_cmd_radps[0] == 0.0
    assert seen_hover >= 10
