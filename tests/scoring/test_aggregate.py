"""Means with 95% confidence intervals (Student t) and the comparison by algorithm and size."""

from __future__ import annotations

import math

import pytest

from fieldbci.scoring.aggregate import aggregate, comparison_table, mean_ci95, t_quantile_975


def test_student_t_quantiles_match_tables() -> None:
    # Standard two-sided 95% table values.
    table = {1: 12.7062, 2: 4.3027, 3: 3.1824, 5: 2.5706, 10: 2.2281, 30: 2.0423, 99: 1.9842}
    for df, q in table.items():
        assert t_quantile_975(df) == pytest.approx(q, abs=1e-4)


def test_mean_ci95_by_hand() -> None:
    # x = 1, 2, 3, 4: mean 2.5, s = sqrt(5/3), half-width t_{0.975,3} s / 2.
    m = mean_ci95([1.0, 2.0, 3.0, 4.0])
    assert m["mean"] == 2.5 and m["n"] == 4
    assert m["std"] == pytest.approx(math.sqrt(5 / 3))
    assert m["ci95"] == pytest.approx(3.182446305 * math.sqrt(5 / 3) / 2, rel=1e-8)
    assert mean_ci95([2.0]) == {"mean": 2.0, "ci95": None, "std": None, "n": 1}
    assert mean_ci95([None, float("nan")])["n"] == 0  # type: ignore[list-item]


def test_groups_by_algorithm_and_swarm_size() -> None:
    runs = [
        {"policy_algo": "bci", "n_followers": 5, "normalized_reward": 0.9, "energy_j": {"total": 1.0}},
        {"policy_algo": "bci", "n_followers": 5, "normalized_reward": 0.8, "energy_j": {"total": 3.0}},
        {"policy_algo": "bc", "n_followers": 5, "normalized_reward": 0.5, "energy_j": {"total": 2.0}},
        {"policy_algo": "bci", "n_followers": 8, "normalized_reward": None, "energy_j": {"total": 4.0}},
    ]
    agg = aggregate(runs)
    assert agg["n_runs"] == 4
    keys = [(g["policy_algo"], g["n_followers"], g["n_runs"]) for g in agg["groups"]]
    assert keys == [("bc", 5, 1), ("bci", 5, 2), ("bci", 8, 1)]
    bci5 = agg["groups"][1]["metrics"]
    assert bci5["normalized_reward"]["mean"] == pytest.approx(0.85)
    assert bci5["energy_j.total"]["mean"] == 2.0
    assert bci5["energy_j.total"]["ci95"] == pytest.approx(12.7062047 * math.sqrt(2) / math.sqrt(2), rel=1e-6)
    assert agg["groups"][2]["metrics"]["normalized_reward"]["n"] == 0
    table = comparison_table(agg)
    assert "bci" in table.splitlines()[2] and "0.85 +- 0.64" in table
