"""The shipped campaign files (the paper's experiments) are valid and plan what they say."""

from __future__ import annotations

import pytest
from campaign_helpers import REPO

from fieldbci.campaign.driver import load_plan

EXPECTED = {"hover_points.yaml": (32, "path.hover_points"), "workload.yaml": (40, "compute.workload_cycles_per_bit"),
            "swarm_size.yaml": (10, None)}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shipped_campaign_plans_every_algorithm_at_both_sizes(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    plan = load_plan(REPO / "missions" / "campaigns" / name)
    n_cells, vary = EXPECTED[name]
    assert plan.runs_per_cell == 100 and len(plan.cells) == n_cells
    assert plan.vary_paths == ((vary,) if vary else ())
    for size in (5, 8):
        algos = sorted({c.policy.algo for c in plan.cells if c.n_followers == size} - {"expert-telemetry"})
        assert algos == ["bc", "bci", "ilpo", "magail"]
    # Each checkpoint flies only its own size: 4 of the 8 are skipped for each mission.
    assert len(plan.skipped) == 8
    assert len({t.run_id for t in plan.tasks()}) == n_cells * 100
