from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldbci.learning.demos import Demos, DemosError, generate_demos
from fieldbci.learning.env import EnvConfig
from fieldbci.learning.obs import OBS_DIM
from fieldbci.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.fixture(scope="module")
def demos(tiny: Mission) -> Demos:
    return generate_demos(tiny, 3, env_config=EnvConfig(horizon_steps=30), seed=1)


def test_generate_shapes_and_labels(demos: Demos, tiny: Mission) -> None:
    assert demos.obs.shape == (9, 30, OBS_DIM) and demos.act.shape == (9, 30, 3)
    assert demos.obs.dtype == np.float32 and demos.act.dtype == np.float32
    np.testing.assert_array_equal(demos.follower_index, [0, 1, 2] * 3)
    assert demos.mission_sha256 == tiny.sha256 and demos.n_followers == 3
    # 1.5 s episodes from ~1.7 m off-slot: the expert spends much of them correcting, and the
    # master steers by its own noisy estimate (measured 0.60 at seed 0; far above a hover's 0).
    assert demos.meta["expert_imitation_hit"] > 0.5
    # Labels are the expert's commands: they move with the master, not zero.
    assert np.abs(demos.act).max() > 2.0


def test_round_trip(demos: Demos, tmp_path: Path, tiny: Mission) -> None:
    p = demos.save(tmp_path / "d")
    assert p.name == "d.npz"
    back = Demos.load(p, mission=tiny)
    np.testing.assert_array_equal(back.obs, demos.obs)
    np.testing.assert_array_equal(back.act, demos.act)
    np.testing.assert_array_equal(back.follower_index, demos.follower_index)
    assert back.mission_sha256 == demos.mission_sha256 and back.obs_version == demos.obs_version
    assert back.meta["expert_slot_error_m"] == demos.meta["expert_slot_error_m"]


def _save_raw(path: Path, demos: Demos, **changes: object) -> Path:
    arrays = {"obs": demos.obs, "act": demos.act, "follower_index": demos.follower_index,
              "meta": np.array(json.dumps({"mission_sha256": demos.mission_sha256, "obs_version": demos.obs_version}))}
    arrays.update(changes)  # type: ignore[arg-type]
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


def test_bad_files(demos: Demos, tmp_path: Path, tiny: Mission) -> None:
    good = demos.save(tmp_path / "good.npz")
    cases: dict[str, tuple[Path, str]] = {}
    cases["missing"] = (tmp_path / "nope.npz", "not found")
    text = tmp_path / "text.npz"
    text.write_text("hello")
    cases["not npz"] = (text, "unreadable")
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    cases["truncated"] = (trunc, "unreadable")
    cases["no act"] = (_save_raw(tmp_path / "noact.npz", demos, act=None), "missing arrays")
    bad_meta = np.array(json.dumps({"mission_sha256": demos.mission_sha256, "obs_version": 999}))
    cases["version"] = (_save_raw(tmp_path / "ver.npz", demos, meta=bad_meta), "observation version 999")
    cases["dims"] = (_save_raw(tmp_path / "dims.npz", demos, obs=demos.obs[..., :10]), "expected (M, T,")
    nan = demos.act.copy()
    nan[0, 0, 0] = np.nan
    cases["nan"] = (_save_raw(tmp_path / "nan.npz", demos, act=nan), "not finite")
    for name, (path, needle) in cases.items():
        with pytest.raises(DemosError) as ei:
            Demos.load(path)
        assert str(path) in str(ei.value), name
        assert needle in str(ei.value), (name, str(ei.value))
    other = load_mission(MISSIONS / "spiral_5.yaml")
    with pytest.raises(DemosError, match="recorded on mission tiny"):
        Demos.load(good, mission=other)
    Demos.load(good, mission=tiny)


def test_demos_cli(tmp_path: Path) -> None:
    out = tmp_path / "cli.npz"
    cmd = [sys.executable, "-m", "fieldbci", "demos", str(MISSIONS / "tiny.yaml"), "--episodes", "2",
           "--horizon", "20", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "6 sequences" in r.stdout
    assert Demos.load(out).obs.shape == (6, 20, OBS_DIM)
    bad_cmd = [*cmd[:6], "0", "--out", str(out)]
    bad = subprocess.run(bad_cmd, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--episodes must be >= 1" in bad.stderr and "Traceback" not in bad.stderr


def test_demos_cli_over_a_family_fits_train(tmp_path: Path) -> None:
    """`fieldbci demos FAMILY` records over the pool `fieldbci train FAMILY` reads (same draws),
    round-robin over its missions, and train takes the file; another pool is refused by name."""
    family = Path(__file__).resolve().parents[1] / "bench" / "data" / "pair_family.yaml"
    out = tmp_path / "fam.npz"
    pool = ["--family-missions", "3", "--family-seed", "5"]
    cmd = [sys.executable, "-m", "fieldbci", "demos", str(family), *pool, "--episodes", "4",
           "--horizon", "20", "--noise", "0.5", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "8 sequences (4 episodes x 2 followers over 3 missions)" in r.stdout, r.stdout
    d = Demos.load(out)
    assert d.obs.shape == (8, 20, OBS_DIM) and len(d.meta["missions"]) == 3
    train = [sys.executable, "-m", "fieldbci", "train", str(family), "--algo", "bc", "--steps", "40",
             "--envs", "2", "--horizon", "20", "--demos", str(out), "--out", str(tmp_path / "p.pt")]
    ok = subprocess.run([*train, *pool], capture_output=True, text=True, timeout=180)
    assert ok.returncode == 0, ok.stderr
    other = subprocess.run([*train, "--family-missions", "3", "--family-seed", "6"],
                           capture_output=True, text=True, timeout=180)
    assert other.returncode == 2 and "--demos" in other.stderr and "Traceback" not in other.stderr, other.stderr
