"""A run that raises and a run past its time limit are failed rows with their error; the
campaign finishes the rest."""

from __future__ import annotations

from pathlib import Path

from campaign_helpers import cli, nan_checkpoint, write

from fieldbci import api


def test_raising_and_overtime_runs_are_failed_rows_and_the_campaign_finishes(tmp_path: Path) -> None:
    nan = nan_checkpoint(tmp_path / "nan.pt", 3)
    # timeout_s is wall time: the 2 s hover flies in seconds, and must stay under it on a
    # machine loaded several times over (at 30 s it did not, once, in the full suite beside two
    # campaigns); 7200 s of hover is minutes of wall time on any machine.
    f = write(tmp_path / "c.yaml", f"""
name: failures
runs: 1
seed: 5
timeout_s: 60
grid:
  mission: [TINY]
  policy: [expert, {nan}]
  vary:
    path.hover_points: [[{{at: 1.0, hover_s: 2.0}}], [{{at: 1.0, hover_s: 7200.0}}]]
""")
    out = tmp_path / "out"
    res = cli("campaign", "run", str(f), "--out", str(out), "--workers", "2", cwd=tmp_path)
    assert res.returncode == 1, res.stderr  # finished, with failures
    assert "4/4 runs" in res.stderr and "3 failed" in res.stderr
    rows = {(r["policy_algo"], r["vary_x.path.hover_points"], r["vary.path.hover_points"]): r
            for r in api.load_results(out).to_pylist()}
    assert len(rows) == 4
    short = '[{"at":1.0,"hover_s":2.0}]'
    long = '[{"at":1.0,"hover_s":7200.0}]'
    good = rows[("expert", 1.0, short)]
    assert good["status"] == "ok" and good["error"] == "" and good["normalized_reward"] > 0.9
    slow = rows[("expert", 1.0, long)]
    assert slow["status"] == "failed" and slow["error"].startswith("timeout: run exceeded timeout_s=60 s")
    assert slow["normalized_reward"] is None and slow["wall_s"] >= 60.0
    for hover in (short, long):
        bad = rows[("bci", 1.0, hover)]
        assert bad["status"] == "failed"
        assert bad["error"].startswith("ValueError: follower policy returned (3, 3) (finite: False)")
        assert bad["normalized_reward"] is None
    st = cli("campaign", "status", str(out), cwd=tmp_path)
    assert st.returncode == 0  # nothing missing: failed runs are written rows
    assert "total: 4/4 runs written (3 failed), 0 missing" in st.stdout
    assert "failed 2x: ValueError: follower policy returned" in st.stdout
    assert "failed 1x: timeout: run exceeded timeout_s=60 s (killed)" in st.stdout
