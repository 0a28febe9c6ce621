"""A tiny fault campaign through the real entry points (`campaign run`, `campaign faults`): three
fault kinds on missions/tiny.yaml, one seed each, headless. The table must show every log
complete, only the faulted follower lost, no separation violation and every failsafe within
its PX4 limit; and the shipped fault campaign must plan every kind on both swarm sizes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from campaign_helpers import REPO, cli, write

from fieldbci.campaign.driver import load_plan
from fieldbci.mission.faults import FAULT_KINDS

CAMPAIGN = """
name: tiny-faults
runner: headless
runs: 1
seed: 40
grid:
  mission: [TINY]
  policy: [expert]
  vary:
    faults:
      - [{kind: gps_loss, vehicle: 2, at_hover: 0, duration_s: 10.0}]
      - [{kind: gcs_link_loss, vehicle: 3, at_hover: 0, duration_s: 15.0}]
      - [{kind: battery_drop, vehicle: 1, at_hover: 1, remaining: 0.05}]
"""


def test_a_tiny_fault_campaign_loses_nothing_and_every_failsafe_is_on_time(tmp_path: Path) -> None:
    spec = write(tmp_path / "faults.yaml", CAMPAIGN)
    out = tmp_path / "out"
    run = cli("campaign", "run", str(spec), "--out", str(out), "--workers", "1", "--no-progress", cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    table = tmp_path / "table.json"
    rep = cli("campaign", "faults", str(out), "--json", str(table), "--md", str(tmp_path / "table.md"), cwd=tmp_path)
    assert rep.returncode == 0, rep.stdout + rep.stderr[-2000:]
    groups = {g["kind"]: g for g in json.loads(table.read_text())}
    assert sorted(groups) == ["battery_drop", "gcs_link_loss", "gps_loss"]
    for kind, g in groups.items():
        # The run flew to its landing and wrote a whole log.
        assert (g["runs"], g["flown"], g["logs_complete"]) == (1, 1, 1), (kind, g)
        # It loses its faulted follower (it lands or returns on its failsafe) and nobody else.
        assert (g["followers_lost"], g["expected_lost"], g["unexpected_lost"]) == (1, 1, []), (kind, g)
        assert g["separation_violations"] == [], (kind, g["separation_violations"])
        assert all(r["ok"] == r["runs"] == 1 for r in g["reactions"].values()), (kind, g["reactions"])
    # The reactions judged, with PX4's limits: GPS 6 s; link loss: reported lost, hold at 1 s,
    # RTL at 10 s; battery under BAT_CRIT_THR: land at once.
    assert list(groups["gps_loss"]["reactions"]) == ["#0 land at EKF2_NOAID_TOUT + COM_POS_FS_DELAY (6 s)"]
    assert list(groups["gcs_link_loss"]["reactions"]) == [
        "#0 ground station reports it lost", "#0 hold at COM_OF_LOSS_T (1 s)", "#0 RTL at COM_DL_LOSS_T (10 s)"]
    assert list(groups["battery_drop"]["reactions"]) == ["#0 land at once (BAT_CRIT_THR 0.07)"]
    # Each faulted follower came down gently.
    assert groups["gps_loss"]["outcomes"] == {"gps_loss v2 touchdown": 1}
    assert groups["gcs_link_loss"]["outcomes"] == {"gcs_link_loss v3 touchdown": 1}
    assert groups["battery_drop"]["outcomes"] == {"battery_drop v1 touchdown": 1}
    md = (tmp_path / "table.md").read_text()
    assert "Separation violations: 0." in md and "Unexpected lost followers: 0." in md


def test_the_shipped_fault_campaign_covers_every_kind_on_both_swarm_sizes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    plan = load_plan(REPO / "missions" / "campaigns" / "faults.yaml")
    assert plan.runs_per_cell >= 20 and plan.spec.runner == "headless"
    for size in (5, 8):
        cells = [c for c in plan.cells if c.n_followers == size]
        kinds = [{f.kind for f in c.mission.spec.faults} for c in cells]
        assert all(len(k) == 1 for k in kinds)  # one kind per cell: the table's rows
        assert sorted(k for ks in kinds for k in ks) == sorted(FAULT_KINDS)
        for c in cells:
            faults = c.mission.spec.faults
            # Each kind in a hover and at a time, each fault on another vehicle (wind: everyone).
            assert {f.at_hover is None for f in faults} == {True, False}, faults
            if faults[0].kind != "wind_gust":
                assert len({f.vehicle for f in faults}) == len(faults) >= 2, faults  # type: ignore[union-attr]
        crash = next(c for c in cells if c.mission.spec.faults[0].kind == "vehicle_crash")
        assert 0 in {f.vehicle for f in crash.mission.spec.faults}  # type: ignore[union-attr]


def test_the_swarms_link_timeout_is_not_due_for_a_blackout_after_the_formation_flight() -> None:
    import yaml

    from fieldbci.campaign.faults import Group, _check_reactions
    from fieldbci.mission.loader import parse_mission

    doc = yaml.safe_load((REPO / "missions" / "tiny.yaml").read_text())
    doc.setdefault("swarm", {})["link_timeout_s"] = 2.0
    doc["faults"] = [{"kind": "radio_blackout", "vehicle": 1, "at_s": 50.0, "duration_s": 8.0}]
    mission = parse_mission(yaml.safe_dump(doc))
    key = "#0 fly to its plan slot at swarm.link_timeout_s (2 s)"
    silent = [{"started": True, "start_s": 50.0, "vehicles": [1], "followed": []}]
    # The cruise ended at 48.25 s: the follower is landing, no fallback is due and none is missing.
    g = Group("radio_blackout", "tiny", "[]")
    _check_reactions(g, mission, silent, 1, formation_end_s=48.25)
    assert dict(g.reactions) == {}
    # A blackout 1 s before the cruise ends is not due either (the timeout would fire after it); one
    # 3 s before it is, and a run without the record is reported missing.
    _check_reactions(g, mission, silent, 2, formation_end_s=51.0)
    assert dict(g.reactions) == {}
    _check_reactions(g, mission, silent, 3, formation_end_s=53.0)
    assert dict(g.reactions) == {key: [False]} and g.late_seeds[key] == [3]
    heard = [{**silent[0], "followed": [{"kind": "link_timeout", "message": "no broadcast", "after_s": 2.05,
                                         "vehicle": 1}]}]
    _check_reactions(g, mission, heard, 4, formation_end_s=53.0)
    assert g.reactions[key] == [False, True]
