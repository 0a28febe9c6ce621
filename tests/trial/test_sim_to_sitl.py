"""One checkpoint flown both ways, headless (`fieldbci eval`'s path) and through the full
SITL stack (`fieldbci fly`'s path), scored by the same scorer.

The checkpoint is a BC policy trained here on tiny.yaml with a tiny budget, so the test does
not depend on which checkpoints a checkout ships (the shipped BCI checkpoint on spiral_5 is
tested in test_shipped_gap.py). It flies a sensor-noise-free copy of the mission, with a
settle tolerance that a tiny-budget policy meets (see below), so that what is compared is what
the SITL stack itself adds: MAVLink, MAVSDK offboard, PX4 modes, wall-clock timing.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from fieldbci.learning.env import EnvConfig
from fieldbci.learning.train import TrainOptions, train_and_save
from fieldbci.mission import load_mission, parse_mission
from fieldbci.telemetry import read_log
from fieldbci.trial.compare import compare_sim_to_sitl

ROOT = Path(__file__).resolve().parents[2]


def _noise_free(path: Path):
    spec = yaml.safe_load(path.read_text())
    spec["sensors"] = {"gps_noise_m": 0.0, "vel_noise_mps": 0.0}
    # A policy trained on a tiny budget holds its slot to about 1 m: with the mission's 1 m
    # settle tolerance each hover ends either at once or at the settle timeout, on a coin
    # toss, and completion times would compare coin tosses. 1.5 m makes them comparable.
    spec["path"]["settle_tolerance_m"] = 1.5
    return parse_mission(yaml.safe_dump(spec), source=f"{path.name} (noise-free)")


def test_checkpoint_scores_alike_headless_and_through_sitl(tmp_path: Path) -> None:
    mission_path, ckpt = ROOT / "missions" / "tiny.yaml", tmp_path / "bc_tiny.pt"
    train_and_save(
        load_mission(mission_path),
        TrainOptions(algo="bc", total_env_steps=9600, demo_episodes=16,
                     env=EnvConfig(n_envs=8, horizon_steps=400), eval_every_iters=0, eval_envs=4,
                     algo_config={"updates_per_iter": 200}),
        ckpt,
    )
    mission = _noise_free(mission_path)
    out = compare_sim_to_sitl(mission, str(ckpt), seed=0, out_dir=tmp_path / "logs", speed=math.inf,
                              base_port=0)
    head, sitl, gap = out["headless"], out["sitl"], out["relative_gap"]
    print("sim-to-SITL:", out)
    assert all(v is not None for v in (*head.values(), *sitl.values())), out
    assert out["policy_algo"] == "bc"
    # The learned followers really fly the formation both ways (an untrained actor hovers
    # in place: errors of many metres).
    assert head["mean_position_error_m"] < 2.0 and sitl["mean_position_error_m"] < 2.0, out
    assert gap["normalized_reward"] <= 0.15, out
    # Measured: 8-12 % before the shared navigation error model, 37 % after (BC on tiny,
    # headless 0.71 m, SITL 0.98 m): SITL adds telemetry latency and wall-clock jitter that the
    # headless runner does not model. The bound catches a broken stack, not that open gap.
    assert gap["mean_position_error_m"] <= 0.5, out
    assert gap["completion_time_s"] <= 0.25, out
    # Both masters are on the radio from the descent to the slots on, so the followers start
    # the cruise having heard it for seconds (SITL's first broadcast once went out with the
    # cruise: 0.1 s before it, against 4-5 s headless, and a follower on a poor link flew
    # its first seconds of cruise blind).
    leads = {}
    for way in ("headless", "sitl"):
        data = read_log(out[f"{way}_log"])
        mission_topic = data.topic("/mission")
        go_ns = next(int(t) for t, m in zip(mission_topic.t_ns, mission_topic.messages, strict=True)
                     if m["phase"] == "cruise_start")
        leads[way] = (go_ns - int(data.topic("/radio").t_ns[0])) / 1e9
    print("broadcast lead before the cruise (s):", leads)
    assert min(leads.values()) > 2.0 and abs(leads["sitl"] - leads["headless"]) < 3.0, leads
