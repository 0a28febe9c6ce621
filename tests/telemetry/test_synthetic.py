"""The synthetic trial runs at the rates it claims and flies the world's own guidance and expert law."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fieldbci.core.rates import CONTROL_DT_NS, CONTROL_HZ, TRUTH_LOG_DT_NS
from fieldbci.mission import load_mission
from fieldbci.mission.formation import slot_errors_m
from fieldbci.telemetry import read_log
from fieldbci.telemetry.synthetic import SyntheticConfig, write_synthetic_trial

REPO = Path(__file__).resolve().parents[2]


def test_rates_are_the_worlds_and_the_expert_keeps_formation(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    path = tmp_path / "syn.mcap"
    n_msgs = write_synthetic_trial(path, mission, SyntheticConfig(seed=3))
    data = read_log(path)
    assert n_msgs == data.message_count > 0
    sp = data.vehicle(0, "setpoint").t_ns
    truth = data.vehicle(1, "truth").t_ns
    radio = data.topic("/radio").t_ns
    assert CONTROL_HZ == 20 and np.all(np.diff(sp) == CONTROL_DT_NS)  # 20 Hz, not 25
    assert np.all(np.diff(truth) == TRUTH_LOG_DT_NS)  # 50 Hz
    per_tx = mission.n_followers
    radio_dt = np.diff(radio[::per_tx])
    assert np.allclose(radio_dt, 1e9 / mission.radio.broadcast_hz, atol=1)
    phases = [m["phase"] for m in data.topic("/mission").messages]
    assert phases[0] == "cruise_start" and phases[-2:] == ["cruise_end", "landed"]
    assert phases.count("hover_start") == phases.count("hover_end") == len(mission.path.hover_points)
    # The master followed its spiral to the end, the expert followers held their slots.
    t = data.vehicle(0, "truth")
    end = mission.spiral.position_ned(np.array([mission.spiral.length_m]))[0]
    assert np.linalg.norm(t.vectors("pos_ned_m")[-1] - end) < 1.0
    m_pos, m_yaw = t.vectors("pos_ned_m"), t.vectors("rpy_rad")[:, 2]
    f_pos = np.stack([data.vehicle(k, "truth").vectors("pos_ned_m") for k in range(1, mission.n_vehicles)], 1)
    errs = slot_errors_m(m_pos, m_yaw, f_pos, mission.slot_offsets_frd_m())
    assert float(np.median(errs)) < 0.3 and float(np.max(errs)) < 3.0, (np.median(errs), np.max(errs))


def test_hovering_followers_fall_behind_and_duration_loops_the_spiral(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    path = tmp_path / "hover.mcap"
    write_synthetic_trial(path, mission, SyntheticConfig(followers="hover", duration_s=30.0))
    data = read_log(path)
    truth = data.vehicle(0, "truth").t_ns
    assert truth[-1] <= 30_000_000_000 and truth[-1] > 29_000_000_000
    f = data.vehicle(1, "truth").vectors("pos_ned_m")
    assert np.allclose(f, f[0])  # told 0 m/s, flies 0 m/s
    m = data.vehicle(0, "truth").vectors("pos_ned_m")
    assert np.linalg.norm(m[-1] - m[0]) > 5.0
