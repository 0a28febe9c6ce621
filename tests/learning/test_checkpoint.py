from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from fieldbci.core.records import FollowerView, MasterBroadcast
from fieldbci.learning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from fieldbci.learning.nets import BeliefActor, MlpActor
from fieldbci.learning.obs import OBS_DIM, OBS_VERSION
from fieldbci.learning.policy import load_policy
from fieldbci.mission import Mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _header(tiny: Mission, **kw: object) -> dict[str, object]:
    return {"algorithm": "bc", "mission_sha256": tiny.sha256, "mission_name": tiny.name,
            "config": {"lr": 1e-3}, "figures": {"final": 0.5}, "command": "test", **kw}


def _views(n: int) -> list[FollowerView]:
    bc = MasterBroadcast(0, (1.0, 2.0, -10.0), (9.0, 0.0, 0.0), 0.3, (9.0, 0.5, 0.0), 0)
    return [FollowerView(50_000_000, i, (1.0 + i, 0.0, -10.0), (8.0, 0.0, 0.0), 0.0, (0.0, -3.0 + i, 0.0),
                         bc, 0.05, (8.0, 0.0, 0.0)) for i in range(n)]


@pytest.mark.parametrize("kind", ["mlp", "belief"])
def test_round_trip_and_policy(kind: str, tiny: Mission, tmp_path: Path) -> None:
    torch.manual_seed(1)
    actor = MlpActor(OBS_DIM, hidden=(16,)) if kind == "mlp" else BeliefActor(OBS_DIM, belief_dim=8, hidden=8)
    for p in actor.parameters():
        p.data.normal_()
    actor.obs_norm.update(torch.randn(50, OBS_DIM))
    path = save_checkpoint(tmp_path / "a.pt", actor, _header(tiny))
    header, back = load_checkpoint(path, mission_sha256=tiny.sha256)
    assert header["algorithm"] == "bc" and header["obs_version"] == OBS_VERSION
    assert len(header["obs_layout"]) == OBS_DIM and header["fieldbci_version"]
    for k, v in actor.state_dict().items():
        torch.testing.assert_close(back.state_dict()[k], v)
    pol = load_policy(path)
    assert pol.algo == "bc" and len(pol.sha256) == 64
    pol.reset(3)
    a1 = pol.act(_views(3))
    assert a1.shape == (3, 3) and np.all(np.isfinite(a1))
    assert np.all(np.linalg.norm(a1, axis=1) <= 12.0 + 1e-9)
    a2 = pol.act(_views(3))
    if kind == "mlp":
        np.testing.assert_array_equal(a1, a2)  # deterministic, stateless
    else:
        assert np.abs(a1 - a2).max() > 1e-6  # the belief moved on
        pol.reset(3)
        np.testing.assert_array_equal(pol.act(_views(3)), a1)  # reset = fresh belief


def test_bad_checkpoints(tiny: Mission, tmp_path: Path) -> None:
    actor = MlpActor(OBS_DIM, hidden=(8,))
    good = save_checkpoint(tmp_path / "good.pt", actor, _header(tiny))
    blob = good.read_bytes()
    cases: dict[str, tuple[Path, str]] = {"missing": (tmp_path / "nope.pt", "not found")}
    (tmp_path / "rand.pt").write_bytes(np.random.default_rng(0).bytes(4000))
    cases["random"] = (tmp_path / "rand.pt", "not a fieldbci checkpoint: not a torch.save archive")
    (tmp_path / "text.pt").write_text("name: tiny\nswarm: {followers: 3}\n")
    cases["text"] = (tmp_path / "text.pt", "not a fieldbci checkpoint: a text file")
    (tmp_path / "empty.pt").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.pt", "empty file")
    (tmp_path / "bare.pt").write_bytes(pickle.dumps({"weights": [1.0, 2.0]}))
    cases["bare pickle"] = (tmp_path / "bare.pt", "not a fieldbci checkpoint: a bare pickle")
    (tmp_path / "trunc.pt").write_bytes(blob[: len(blob) // 2])
    cases["truncated"] = (tmp_path / "trunc.pt", "truncated")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    cases["not ours"] = (tmp_path / "other.pt", "not a fieldbci checkpoint")
    save_checkpoint(tmp_path / "ver.pt", actor, _header(tiny, obs_version=OBS_VERSION + 1))
    cases["obs version"] = (tmp_path / "ver.pt", f"observation version {OBS_VERSION + 1}")
    save_checkpoint(tmp_path / "dims.pt", MlpActor(10, hidden=(8,)), _header(tiny))
    cases["dims"] = (tmp_path / "dims.pt", "observation size 10")
    raw = torch.load(good, weights_only=True)
    raw["actor_spec_json"] = json.dumps({**json.loads(raw["actor_spec_json"]), "hidden": [9]})
    torch.save(raw, tmp_path / "shape.pt")
    cases["weights vs spec"] = (tmp_path / "shape.pt", "weights do not fit")
    # A pickle of an arbitrary object is refused by weights_only, never executed.
    torch.save({"header_json": "{}", "actor_spec_json": "{}", "state_dict": Path("x")}, tmp_path / "obj.pt")
    cases["arbitrary object"] = (tmp_path / "obj.pt", "holds a Python object (pathlib.")
    for name, (path, needle) in cases.items():
        with pytest.raises(CheckpointError) as ei:
            load_checkpoint(path)
        assert str(path) in str(ei.value), name
        assert needle in str(ei.value), (name, str(ei.value))
        # PyTorch's advice to retry unsafely is never passed on.
        assert "weights_only" not in str(ei.value) and "arbitrary code" not in str(ei.value), name
    with pytest.raises(CheckpointError, match="trained on mission tiny"):
        load_checkpoint(good, mission_sha256="0" * 64)


def test_cli_reports_bad_checkpoint_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 100)
    r = subprocess.run(
        [sys.executable, "-m", "fieldbci", "eval", str(MISSIONS / "tiny.yaml"), "--policy", str(bad), "--runs", "1",
         "--log-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert f"checkpoint {bad}: not a fieldbci checkpoint" in r.stderr and "Traceback" not in r.stderr


def test_fly_names_a_non_checkpoint_policy_without_torch_advice(tmp_path: Path) -> None:
    """A pickled foreign object passed as --policy: named, refused, no `weights_only=False` advice."""
    bad = tmp_path / "model.pt"
    torch.save({"model": Path("x")}, bad)
    r = subprocess.run([sys.executable, "-m", "fieldbci", "fly", str(MISSIONS / "tiny.yaml"), "--policy", str(bad),
                        "--log", str(tmp_path / "x.mcap")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert f"checkpoint {bad}: not a fieldbci checkpoint: it holds a Python object (pathlib." in r.stderr, r.stderr
    assert "weights_only" not in r.stderr and "arbitrary code" not in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.mcap").exists()  # refused before anything was started or written


def test_a_loaded_policy_runs_torch_on_one_thread(tiny: Mission, tmp_path: Path) -> None:
    # `fieldbci eval` (and any script) loads its policy with torch at one thread per core: a
    # follower step then spins against the physics for the cores, and a matmul's sums change
    # order with the thread count, so eval's numbers would not be the campaign worker's.
    path = save_checkpoint(tmp_path / "a.pt", MlpActor(OBS_DIM, hidden=(16,)), _header(tiny))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        load_policy(path)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
