from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from fieldbci.bench.learning import model_gap
from fieldbci.mission import Mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def test_point_mass_tracks_jsbsim(tiny: Mission) -> None:
    g = model_gap(tiny)
    # Steps of 9 m/s, climbs, a 0.3 rad/s turn: the fitted model stays within half a m/s RMS
    # of the F450 under the project's flight controller (fitted: 0.40 m/s RMS, 1.1 m/s max).
    assert g["vel_rms_mps"] < 0.5
    assert g["vel_max_mps"] < 1.5
    assert g["pos_max_m"] < 8.0  # open loop over 28 s, no position feedback at all


def test_bench_learning_smoke(tmp_path: Path) -> None:
    out = tmp_path / "b.json"
    r = subprocess.run(
        [sys.executable, "-m", "fieldbci", "bench", "learning", "--sections", "env,policy", "--env-batch", "8",
         "--missions", str(MISSIONS / "tiny.yaml"), "--json", str(out)],
        capture_output=True, text=True, timeout=180,
    )
    assert r.returncode == 0, r.stderr
    figs = json.loads(out.read_text())
    env = figs["env"][0]
    assert env["n_envs"] == 8 and env["n_followers"] == 3 and env["follower_steps_per_s"] > 0
    assert set(figs["policy"]) == {"mlp", "belief"} and figs["policy"]["mlp"]["median_us"] > 0
    bad = subprocess.run([sys.executable, "-m", "fieldbci", "bench", "learning", "--sections", "nope"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown ['nope']" in bad.stderr and "Traceback" not in bad.stderr
