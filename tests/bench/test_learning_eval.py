"""`fieldbci bench learning --sections robustness,generalisation,ablation`: the statistics on
hand-computed tables, the campaigns it builds, real headless JSBSim runs of the builtin
followers on a 2-follower family, and bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from fieldbci.bench import paired
from fieldbci.bench.learning_eval import (
    burst_config,
    burst_point,
    campaign_spec,
    loss_point,
    settings,
)
from fieldbci.cli import build_parser, main
from fieldbci.scoring.aggregate import t_quantile_975

ROOT = Path(__file__).resolve().parents[2]
FAMILY = Path(__file__).parent / "data" / "pair_family.yaml"


def _rows(policy: str, errors: list[float | None], status: list[str] | None = None) -> list[dict[str, Any]]:
    status = status or ["ok"] * len(errors)
    return [{"policy": policy, "mission": f"fam@0/{k % 2}", "seed": 100 + k, "status": st,
             "mean_position_error_cruise_m": e, "normalized_reward": None if e is None else 1.0 - e / 10.0,
             "followers_lost": 0, "separation_violations": 0, "error": "" if st == "ok" else "landing not reached"}
            for k, (e, st) in enumerate(zip(errors, status, strict=True))]


# ------------------------------------------------------------------------ statistics
def test_paired_difference_by_hand() -> None:
    a = _rows("a", [1.0, 2.0, 3.0, 4.0])
    b = _rows("b", [2.0, 4.0, 5.0, 7.0])
    d = paired.paired_difference(a, b, "mean_position_error_cruise_m")
    # differences -1, -2, -2, -3: mean -2, sample std sqrt(2/3), t_{0.975,3} = 3.182446
    assert d["n_pairs"] == 4 and d["mean"] == pytest.approx(-2.0)
    assert d["ci95"] == pytest.approx(3.182446 * math.sqrt(2.0 / 3.0) / 2.0, rel=1e-6)
    assert paired.sign(d) == -1
    assert paired.claim_outcome(d, lower_is_better=True) == "holds"  # a has the lower error
    assert paired.claim_outcome(paired.paired_difference(b, a, "mean_position_error_cruise_m"), True) == "reversed"
    # reward = 1 - e / 10: a's is higher by 0.2 on average, higher is better
    r = paired.paired_difference(a, b, "normalized_reward")
    assert r["mean"] == pytest.approx(0.2) and paired.claim_outcome(r, lower_is_better=False) == "holds"


def test_pairs_with_an_incomplete_run_are_left_out_and_counted() -> None:
    a = _rows("a", [1.0, 2.0, None, 4.0], ["ok", "ok", "incomplete", "ok"])
    b = _rows("b", [1.5, 1.0, 5.0, 4.2], ["ok", "ok", "ok", "failed"])
    d = paired.paired_difference(a, b, "mean_position_error_cruise_m")
    # only pairs 0 and 1 count: differences -0.5 and 1.0
    assert d["n_pairs"] == 2 and d["a_not_completed"] == 1 and d["b_not_completed"] == 1
    assert d["mean"] == pytest.approx(0.25)
    assert d["ci95"] == pytest.approx(t_quantile_975(1) * math.sqrt(((-0.75) ** 2 + 0.75**2) / 1) / math.sqrt(2))
    assert paired.claim_outcome(d, True) == "not resolved"
    one = paired.paired_difference(a[:1], b[:1], "mean_position_error_cruise_m")
    assert one["n_pairs"] == 1 and one["ci95"] is None and paired.claim_outcome(one, True) == "not resolved"
    assert paired.paired_difference(a[:2], b[1:3], "mean_position_error_cruise_m")["unpaired"] == 2


def test_summary_leaves_incomplete_runs_out_and_lists_them() -> None:
    rows = _rows("a", [1.0, 3.0, 50.0], ["ok", "ok", "incomplete"])
    rows[1]["followers_lost"] = 1
    s = paired.summarise(rows)
    assert (s["runs"], s["completed"], s["incomplete"], s["failed"]) == (3, 2, 1, 0)
    assert s["metrics"]["slot_error_m"]["mean"] == pytest.approx(2.0)  # the 50 m run is not averaged in
    assert s["metrics"]["followers_lost"]["mean"] == pytest.approx(0.5) and s["runs_losing_a_follower"] == 1
    assert s["not_completed"] == [{"mission": "fam@0/0", "seed": 102, "status": "incomplete",
                                   "error": "landing not reached"}]


def test_paper_order_every_pair_and_metric() -> None:
    by = {"bci": _rows("bci", [1.0, 1.1, 0.9, 1.0]), "ilpo": _rows("ilpo", [2.0, 2.2, 1.9, 2.1]),
          "magail": _rows("magail", [0.5, 3.0, 0.2, 4.0])}
    res = {(r["better"], r["worse"], r["metric"]): r["outcome"] for r in paired.paper_order(by, ["bci", "ilpo", "magail"])}
    assert res == {("bci", "ilpo", "slot_error_m"): "holds", ("bci", "ilpo", "normalized_reward"): "holds",
                   ("bci", "magail", "slot_error_m"): "not resolved",
                   ("bci", "magail", "normalized_reward"): "not resolved",
                   ("ilpo", "magail", "slot_error_m"): "not resolved",
                   ("ilpo", "magail", "normalized_reward"): "not resolved"}
    by["magail"] = _rows("magail", [0.1, 0.2, 0.1, 0.15])  # better than both: the claim reversed
    res2 = {(r["better"], r["worse"]): r["outcome"] for r in paired.paper_order(by, ["bci", "ilpo", "magail"])}
    assert res2[("bci", "magail")] == "reversed" and res2[("ilpo", "magail")] == "reversed"
    line = paired.order_line(paired.paper_order(by, ["bci", "magail"])[0], "extra loss 0.8")
    assert "bci > magail" in line and "REVERSED" in line and "4 pairs" in line and "close" not in line
    unresolved = paired.order_line(paired.paper_order(by, ["bci", "magail"])[0] | {
        "difference": paired.paired_difference(by["bci"], _rows("m", [0.0, 3.0, 0.0, 3.0]), "mean_position_error_cruise_m"),
        "outcome": "not resolved"}, "x")
    assert "NOT RESOLVED" in unresolved and "close: --runs 20" in unresolved


def test_burst_points_have_the_asked_length_and_bad_share() -> None:
    for length_s in (1.0, 3.0):
        b = burst_config(length_s, 0.2, 1.0)
        assert 1.0 / b["bad_to_good_hz"] == pytest.approx(length_s)  # mean bad spell
        assert b["good_to_bad_hz"] / (b["good_to_bad_hz"] + b["bad_to_good_hz"]) == pytest.approx(0.2)


def _settings(tmp_path: Path, *extra: str) -> Any:
    args = build_parser().parse_args(["bench", "learning", "--policies", "expert=expert,hover=hover",
                                      "--family", str(FAMILY), "--family-seed", "3", "--n", "2", "--runs", "4",
                                      "--out-dir", str(tmp_path), *extra])
    return settings(args, ["robustness"])


def test_loss_and_burst_sweeps_are_cells_not_a_product(tmp_path: Path) -> None:
    from fieldbci.campaign.cells import expand
    from fieldbci.campaign.spec import CampaignModel

    s = _settings(tmp_path)
    for points in ([loss_point(x) for x in s.losses], [burst_point(x, 0.2, 1.0) for x in s.bursts]):
        spec = campaign_spec("t", s, s.n, s.family_seed, points)
        plan = expand(CampaignModel.model_validate(spec))
        assert len(plan.cells) == len(points) * 2 * 2  # points x policies x missions
        assert plan.runs_per_cell == 2  # 4 runs per point over 2 missions
        vary = {json.dumps(dict(c.vary), sort_keys=True) for c in plan.cells}
        assert vary == {json.dumps(dict(p.vary), sort_keys=True) for p in points}
        # run k of a cell: the same mission and seed for every policy
        seeds: dict[tuple[str, str], set[tuple[str, int]]] = {}
        for t in plan.tasks():
            seeds.setdefault((t.cell.policy.label, json.dumps(dict(t.cell.vary))), set()).add(
                (t.cell.mission_label, t.seed))
        assert len({frozenset(v) for v in seeds.values()}) == 1
    assert s.losses == (0.0, 0.5, 0.8, 0.9) and s.bursts == (1.0, 3.0)


# ---------------------------------------------------------------------- on JSBSim
def test_robustness_and_ablation_on_jsbsim(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The privileged expert against followers that only hover, at 90 % extra loss, 2 runs
    each; the ablation point (0.9) is the robustness cell, not flown twice; a second call
    flies nothing."""
    from fieldbci.api import load_results

    out, figs, md, js = tmp_path / "runs", tmp_path / "fig", tmp_path / "t.md", tmp_path / "r.json"
    argv = ["bench", "learning", "--sections", "robustness,ablation", "--policies", "expert=expert,hover=hover",
            "--family", str(FAMILY), "--n", "1", "--family-seed", "3", "--runs", "2", "--losses", "0.9",
            "--bursts", "none", "--ablation-loss", "0.9", "--reference", "expert", "--order", "expert,hover",
            "--workers", "2", "--out-dir", str(out), "--figures", str(figs), "--markdown", str(md), "--json", str(js)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("0 written, 4 to fly") == 1  # one campaign: 2 policies x 2 runs
    res = json.loads(js.read_text())
    rob = res["robustness"]
    assert [p["name"] for p in rob["points"]] == ["extra loss 0.9"]
    e, h = rob["table"]["extra loss 0.9"]["expert"], rob["table"]["extra loss 0.9"]["hover"]
    assert e["completed"] == h["completed"] == 2
    assert e["metrics"]["slot_error_m"]["mean"] < 1.0 < 5.0 < h["metrics"]["slot_error_m"]["mean"]
    assert e["metrics"]["normalized_reward"]["mean"] > h["metrics"]["normalized_reward"]["mean"]
    assert e["metrics"]["followers_lost"]["mean"] == 0 and h["metrics"]["followers_lost"]["mean"] == 2
    assert h["runs_losing_a_follower"] == 2
    outcomes = {r["metric"]: r["outcome"] for r in rob["order"]["extra loss 0.9"]}
    assert outcomes == {"slot_error_m": "holds", "normalized_reward": "holds"}
    # The paired difference against the rows themselves, by hand.
    rows = load_results(out / "campaign-loss").to_pylist()
    err_of = {(r["policy"], r["seed"]): r["mean_position_error_cruise_m"] for r in rows}
    assert {r["seed"] for r in rows} == {1000, 1001} and len({r["mission"] for r in rows}) == 1
    assert all(r["link_delivery_ratio"] < 0.2 for r in rows if r["policy"] == "expert")  # 90 % extra loss flown
    diffs = [err_of[("hover", s)] - err_of[("expert", s)] for s in (1000, 1001)]
    d = res["ablation"]["differences"]["extra loss 0.9"]["hover"]["slot_error_m"]
    assert d["difference"]["mean"] == pytest.approx(sum(diffs) / 2)
    assert d["difference"]["ci95"] == pytest.approx(t_quantile_975(1) * abs(diffs[0] - diffs[1]) / math.sqrt(2) / math.sqrt(2))
    assert d["difference"]["n_pairs"] == 2 and "higher slot error" in d["text"] and "worse" in d["text"]
    text = md.read_text()
    assert "| hover | extra loss 0.9 | 2 / 2 |" in text and "## Ablation: paired against expert" in text
    assert "expert > hover on slot error, cruise (m): HOLDS" in text
    for p in res["figures"]:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {Path(p).name for p in res["figures"]} == {"learning-pair_family-robustness.png",
                                                       "learning-pair_family-ablation.png"}
    # Again: everything is in the campaign store, nothing flies, the same tables come out.
    assert main(argv) == 0
    assert capsys.readouterr().err.count("4 written, 0 to fly") == 1
    assert json.loads(js.read_text())["robustness"]["table"] == rob["table"]


def test_robustness_bursts_on_jsbsim(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The hand-written law on noisy inputs against hovering followers in 3 s bursts: the
    missions flown carry the asked burst process (from the logs' metadata)."""
    from fieldbci.api import load_results
    from fieldbci.telemetry import read_log

    js = tmp_path / "r.json"
    assert main(["bench", "learning", "--sections", "robustness", "--policies", "tele=expert-telemetry,hover=hover",
                 "--family", str(FAMILY), "--n", "1", "--family-seed", "4", "--runs", "2", "--losses", "none",
                 "--bursts", "3", "--order", "tele,hover", "--workers", "2", "--out-dir", str(tmp_path / "runs"),
                 "--figures", str(tmp_path / "fig"), "--json", str(js)]) == 0
    res = json.loads(js.read_text())["robustness"]
    t, h = res["table"]["bursts 3 s"]["tele"], res["table"]["bursts 3 s"]["hover"]
    assert t["completed"] == h["completed"] == 2
    assert t["metrics"]["slot_error_m"]["mean"] < 2.0 < 5.0 < h["metrics"]["slot_error_m"]["mean"]
    assert t["metrics"]["followers_lost"]["mean"] == 0 < h["metrics"]["followers_lost"]["mean"]
    assert {r["metric"]: r["outcome"] for r in res["order"]["bursts 3 s"]}["slot_error_m"] == "holds"
    rows = load_results(tmp_path / "runs" / "campaign-burst").to_pylist()
    assert len(rows) == 4
    for r in rows:
        radio = read_log(r["log_path"]).mission.radio  # type: ignore[union-attr]
        assert radio.extra_loss == 0.0 and radio.burst is not None
        assert radio.burst.bad_to_good_hz == pytest.approx(1 / 3) and radio.burst.good_to_bad_hz == pytest.approx(1 / 12)
        assert radio.burst.bad_loss == 1.0
    assert "Note: tele, hover (builtin followers)" in capsys.readouterr().out


def test_generalisation_lists_runs_cut_short(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Flights stopped at 20 s of sim (before the mission ends) are incomplete: counted and
    listed, never averaged in."""
    js, md = tmp_path / "r.json", tmp_path / "t.md"
    assert main(["bench", "learning", "--sections", "generalisation", "--policies",
                 "tele=expert-telemetry,expert=expert", "--family", str(FAMILY), "--family-seed", "5",
                 "--gen-n", "2", "--runs", "2", "--max-sim-s", "20", "--workers", "2",
                 "--out-dir", str(tmp_path / "runs"), "--figures", str(tmp_path / "fig"), "--json", str(js),
                 "--markdown", str(md)]) == 0
    err = capsys.readouterr().err
    assert "generalisation on 2 missions (the issue asks for at least 20)" in err
    g = json.loads(js.read_text())["generalisation"]
    assert g["n_missions"] == 2 and g["family_seed"] == 5
    for name in ("tele", "expert"):
        s = g["table"]["own radio"][name]
        assert (s["runs"], s["completed"], s["incomplete"]) == (2, 0, 2)
        assert s["metrics"]["slot_error_m"]["mean"] is None and s["metrics"]["normalized_reward"]["n"] == 0
        assert len(s["not_completed"]) == 2 and all("max_sim_s=20" in b["error"] for b in s["not_completed"])
        assert {b["mission"] for b in s["not_completed"]} == {"pair_fam-s5-000", "pair_fam-s5-001"}
    text = md.read_text()
    assert "| tele | own radio | 0 / 2 | - | - |" in text and "Runs that did not complete (4;" in text


# ---------------------------------------------------------------------- bad input
BASE = ["bench", "learning", "--family", str(FAMILY), "--family-seed", "1", "--out-dir"]


@pytest.mark.parametrize(("extra", "message"), [
    (["--sections", "robustness,bogus", "--policies", "e=expert"], "--sections: unknown ['bogus']"),
    (["--sections", "robustness", "--policies", "bci"], "--policies: 'bci' is not NAME=PATH"),
    (["--sections", "robustness", "--policies", "e=expert,e=hover"], "--policies: name 'e' given twice"),
    (["--sections", "robustness", "--policies", "e=expert,f=expert"], "are the same policy"),
    (["--sections", "robustness", "--policies", "b=/no/such/bci.pt"], "b=/no/such/bci.pt: no such checkpoint"),
    (["--sections", "robustness", "--policies", "e=expert", "--losses", "0,1.5"], "--losses: 1.5 outside [0, 1]"),
    (["--sections", "robustness", "--policies", "e=expert", "--losses", "0,x"], "--losses: 'x' is not a number"),
    (["--sections", "robustness", "--policies", "e=expert", "--bursts", "0"], "--bursts: 0 outside (0, 3600]"),
    (["--sections", "ablation", "--policies", "e=expert"], "ablation: give --reference NAME"),
    (["--sections", "ablation", "--policies", "e=expert", "--reference", "x"], "--reference 'x': not in --policies"),
    (["--sections", "robustness", "--policies", "e=expert", "--order", "e"], "--order 'e': give two or more"),
    (["--sections", "robustness", "--policies", "e=expert,h=hover", "--order", "e,q"], "unknown: q"),
    (["--sections", "robustness", "--policies", "e=expert", "--burst-bad-fraction", "1"], "(0, 1), got 1.0"),
    (["--sections", "robustness", "--policies", "e=expert", "--runs", "0"], "--runs must be >= 1, got 0"),
])
def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str],
                                    message: str) -> None:
    out = tmp_path / "runs"
    assert main([*BASE, str(out), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing flown, nothing written


def test_missing_family_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "learning", "--sections", "robustness", "--policies", "e=expert"]) == 2
    assert "--family: give the mission family file" in capsys.readouterr().err
    assert main(["bench", "learning", "--sections", "robustness", "--policies", "e=expert", "--family",
                 str(FAMILY)]) == 2
    assert "--family-seed: give the family seed" in capsys.readouterr().err


def test_generalisation_refuses_missions_seen_in_training(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A checkpoint whose header lists a mission of the generalisation set is refused before
    anything flies (the header's `missions`, as `fieldbci train` writes it)."""
    from fieldbci.learning.checkpoint import load_checkpoint, save_checkpoint

    header, actor = load_checkpoint(ROOT / "missions" / "policies" / "bci_spiral5.pt")
    ck = save_checkpoint(tmp_path / "ck.pt", actor, {**header, "n_followers": 2,
                                                     "missions": ["pair_fam-s5-000", "pair_fam-s5-007"]})
    argv = ["bench", "learning", "--sections", "generalisation", "--policies", f"e=expert,ck={ck}",
            "--family", str(FAMILY), "--family-seed", "1", "--gen-n", "3", "--out-dir", str(tmp_path / "runs")]
    assert main([*argv, "--gen-family-seed", "5"]) == 2
    err = capsys.readouterr().err
    assert "generalisation: missions the policies trained on" in err and "ck: pair_fam-s5-000" in err
    assert "pair_fam-s5-007" not in err  # not one of the 3 missions flown
    assert not (tmp_path / "runs" / "campaign-own").exists()


def test_checkpoints_that_cannot_fly_the_family(tmp_path: Path) -> None:
    """A checkpoint for 5 followers on a 2-follower family, and a file that is no checkpoint:
    exit 2 with the reason, no traceback, nothing flown (a real subprocess)."""
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    for pol, message in ((f"bci={ROOT / 'missions' / 'policies' / 'bci_spiral5.pt'}", "bci fit(s) no mission"),
                         (f"x={bad}", "--policies x: ")):
        p = subprocess.run([sys.executable, "-m", "fieldbci", "bench", "learning", "--sections", "robustness",
                            "--policies", f"e=expert,{pol}", "--family", str(FAMILY), "--family-seed", "1",
                            "--out-dir", str(tmp_path / "runs")], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert message in p.stderr and "Traceback" not in p.stderr
        assert not list((tmp_path / "runs").glob("campaign-*/results.parquet/part-*"))
