"""Bad campaign files: a clear error naming the field, exit 2, nothing flown, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
from campaign_helpers import REPO, TINY, nan_checkpoint, write

from fieldbci.cli import main

GOOD_GRID = "grid:\n  mission: [TINY]\n  policy: [expert]\n"

CASES: list[tuple[str, str, str]] = [
    ("unknown-key", "name: c\nruns: 2\nrunz: 3\n" + GOOD_GRID, "runz: unknown key"),
    ("unknown-grid-key", "name: c\nruns: 2\ngrid:\n  mission: [TINY]\n  policy: [expert]\n  seeds: [1]\n",
     "grid.seeds: unknown key"),
    ("unknown-dotted-path", "name: c\nruns: 2\n" + GOOD_GRID + "  vary:\n    radio.extra_lose: [0.1]\n",
     "grid.vary.radio.extra_lose: unknown mission field: radio has no field 'extra_lose'"),
    ("path-below-a-number", "name: c\nruns: 2\n" + GOOD_GRID + "  vary:\n    radio.extra_loss.x: [0.1]\n",
     "grid.vary.radio.extra_loss.x: unknown mission field"),
    ("value-fails-mission", "name: c\nruns: 2\n" + GOOD_GRID + "  vary:\n    radio.extra_loss: [0.0, 1.5]\n",
     "grid.vary.radio.extra_loss.1: value 1.5 on"),
    ("value-fails-geometry", "name: c\nruns: 2\n" + GOOD_GRID + "  vary:\n    path.cruise_speed_mps: [19.0]\n",
     "grid.vary.path.cruise_speed_mps.0: value 19.0"),
    ("missing-policy-file", "name: c\nruns: 2\ngrid:\n  mission: [TINY]\n  policy: [nope/bci.pt]\n",
     "grid.policy.0: no such checkpoint 'nope/bci.pt'"),
    ("garbage-checkpoint", "name: c\nruns: 2\ngrid:\n  mission: [TINY]\n  policy: [GARBAGE]\n",
     "grid.policy.0: checkpoint"),
    ("missing-mission-file", "name: c\nruns: 2\ngrid:\n  mission: [missions/nope.yaml]\n  policy: [expert]\n",
     "grid.mission.0: no such file 'missions/nope.yaml'"),
    ("empty-grid", "name: c\nruns: 2\ngrid: {}\n", "grid: empty"),
    ("empty-mission-list", "name: c\nruns: 2\ngrid:\n  mission: []\n  policy: [expert]\n", "grid.mission:"),
    ("empty-vary-list", "name: c\nruns: 2\n" + GOOD_GRID + "  vary:\n    compute.workload_cycles_per_bit: []\n",
     "grid.vary.compute.workload_cycles_per_bit:"),
    ("runs-0", "name: c\nruns: 0\n" + GOOD_GRID, "runs: must be >= 1"),
    ("no-runs", "name: c\n" + GOOD_GRID, "runs: required field is missing"),
    ("bad-runner", "name: c\nruns: 1\nrunner: gazebo\n" + GOOD_GRID, "runner: must be one of"),
    ("speed-on-headless", "name: c\nruns: 1\nspeed: 5\n" + GOOD_GRID, "speed: only for runner: sitl"),
    ("negative-timeout", "name: c\nruns: 1\ntimeout_s: -1\n" + GOOD_GRID, "timeout_s: must be > 0"),
    ("bad-name", "name: 'a b/c'\nruns: 1\n" + GOOD_GRID, "name:"),
    ("no-policy-fits", "name: c\nruns: 1\ngrid:\n  mission: [TINY]\n  policy: [REPO/missions/policies/bc_spiral5.pt]\n",
     "no policy fits any mission"),
    ("family-file-missing", "name: c\nruns: 1\ngrid:\n  mission: [{family: fam/nope.yaml, n: 2}]\n  policy: [expert]\n",
     "grid.mission.0.family: no such file"),
    ("not-yaml", "name: c\nruns: [1\n", "not valid YAML at line"),
    ("not-a-mapping", "- 1\n- 2\n", "a campaign must be a YAML mapping"),
]


@pytest.mark.parametrize(("case", "text", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_campaign_is_a_clear_error_and_nothing_flies(case: str, text: str, expected: str, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    f = write(tmp_path / f"{case}.yaml", text.replace("GARBAGE", str(garbage)))
    out = tmp_path / "out"
    rc = main(["campaign", "run", str(f), "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert expected in err, err
    assert err.startswith("fieldbci campaign: error: ") and "Traceback" not in err
    assert not out.exists()  # checked before anything is created, let alone flown


def test_all_problems_are_listed_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = write(tmp_path / "c.yaml", "name: c\nruns: 2\ngrid:\n  mission: [TINY, missions/nope.yaml]\n"
              "  policy: [expert, nope.pt]\n  vary:\n    radio.nope: [1]\n")
    assert main(["campaign", "run", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "grid.mission.1: no such file" in err and "grid.policy.1: no such checkpoint" in err
    assert "grid.vary.radio.nope: unknown mission field" in err


def test_check_prints_the_plan_and_skips_misfits(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ck3 = nan_checkpoint(tmp_path / "three.pt", 3)
    f = write(tmp_path / "c.yaml", f"name: c\nruns: 4\ngrid:\n  mission: [TINY, REPO/missions/spiral_5.yaml]\n"
              f"  policy: [expert, {ck3}, REPO/missions/policies/bci_spiral5.pt]\n"
              "  vary:\n    compute.workload_cycles_per_bit: [500, 1000, 2000]\n")
    assert main(["campaign", "run", str(f), "--out", str(tmp_path / "o"), "--check"]) == 0
    out = capsys.readouterr().out.splitlines()
    skipped = [ln for ln in out if ln.startswith("skipped:")]
    # tiny (3 followers) x bci_spiral5 (5) and spiral_5 x the 3-follower checkpoint: one line each.
    assert len(skipped) == 2
    assert "bci_spiral5.pt (trained for 5 followers) does not fit mission" in skipped[0] and "tiny.yaml" in skipped[0]
    assert "three.pt (trained for 3 followers)" in skipped[1] and "spiral_5.yaml (5 followers)" in skipped[1]
    # 2 missions x 2 fitting policies each x 3 values = 12 cells, 4 runs each.
    assert out[-1].endswith("ok: 12 cells x 4 runs = 48 runs (headless)")
    assert not (tmp_path / "o").exists()
    assert REPO.is_dir() and TINY.is_file()
