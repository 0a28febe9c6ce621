"""Several flight logs: means with 95% confidence intervals (Student t), by algorithm and size."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from fieldbci.scoring.trial import score_log

# The metrics averaged over runs (dotted keys reach into nested dicts).
METRIC_KEYS: tuple[str, ...] = (
    "normalized_reward",
    "normalized_reward_master_cmd",
    "mean_position_error_m",
    "mean_position_error_cruise_m",
    "completion_time_s",
    "energy_j.computation",
    "energy_j.communication",
    "energy_j.comp_comm",
    "energy_j.propulsion",
    "energy_j.total",
    "energy_per_vehicle_j",
    "min_separation_m",
    "separation_violations",
    "link_delivery_ratio",
    "link_delay_s",
)


def t_two_sided_coverage(t: float, df: int) -> float:
    """P(|T| <= t) for Student's t with integer `df` (Abramowitz & Stegun 26.7.3-4, exact)."""
    theta = math.atan(t / math.sqrt(df))
    c, s = math.cos(theta), math.sin(theta)
    if df == 1:
        return 2.0 * theta / math.pi
    if df % 2 == 1:
        term, total = c, c
        for k in range(3, df - 1, 2):  # terms cos^{k} * (2*4*..*(k-1)) / (3*5*..*k)
            term *= c * c * (k - 1) / k
            total += term
        return 2.0 / math.pi * (theta + s * total)
    term, total = 1.0, 1.0
    for k in range(2, df - 1, 2):  # terms cos^{k} * (1*3*..*(k-1)) / (2*4*..*k)
        term *= c * c * (k - 1) / k
        total += term
    return s * total


def t_quantile_975(df: int) -> float:
    """The 0.975 quantile of Student's t with `df` degrees of freedom (bisection, 1e-10)."""
    if df < 1:
        raise ValueError("df must be >= 1")
    lo, hi = 0.0, 20.0
    while t_two_sided_coverage(hi, df) < 0.95:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_two_sided_coverage(mid, df) < 0.95:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10:
            break
    return 0.5 * (lo + hi)


def mean_ci95(values: Sequence[float]) -> dict[str, float | int | None]:
    """Mean, sample std and the 95% CI half-width t_{0.975,n-1} s / sqrt(n) of the values."""
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=np.float64)
    n = len(x)
    if n == 0:
        return {"mean": None, "ci95": None, "std": None, "n": 0}
    if n == 1:
        return {"mean": float(x[0]), "ci95": None, "std": None, "n": 1}
    s = float(x.std(ddof=1))
    return {"mean": float(x.mean()), "ci95": t_quantile_975(n - 1) * s / math.sqrt(n), "std": s, "n": n}


def get_key(scores: dict[str, Any], dotted: str) -> Any:
    cur: Any = scores
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Means with 95% CI over runs, overall and grouped by (policy_algo, n_followers)."""
    def block(rs: list[dict[str, Any]]) -> dict[str, Any]:
        return {key: mean_ci95([get_key(r, key) for r in rs]) for key in METRIC_KEYS}

    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((str(r.get("policy_algo", "")), int(r.get("n_followers", 0))), []).append(r)
    return {
        "n_runs": len(runs),
        "overall": block(runs),
        "groups": [
            {"policy_algo": algo, "n_followers": n, "n_runs": len(rs), "metrics": block(rs)}
            for (algo, n), rs in sorted(groups.items())
        ],
    }


def score_logs(paths: Sequence[str | os.PathLike[str]]) -> dict[str, Any]:
    """Score every log, then aggregate: {"runs": [...], "n_runs", "overall", "groups"}."""
    runs = [score_log(p) for p in paths]
    return {"runs": runs, **aggregate(runs)}


def comparison_table(agg: dict[str, Any], keys: Sequence[str] = (
    "normalized_reward", "normalized_reward_master_cmd", "mean_position_error_cruise_m", "completion_time_s",
    "energy_j.comp_comm",
)) -> str:
    """A plain-text table: one row per (algorithm, swarm size), mean +- CI per metric."""
    head = ["algorithm", "followers", "runs", *keys]
    rows = [head]
    for g in agg["groups"]:
        cells = [g["policy_algo"] or "-", str(g["n_followers"]), str(g["n_runs"])]
        for key in keys:
            m = g["metrics"][key]
            if m["mean"] is None:
                cells.append("-")
            elif m["ci95"] is None:
                cells.append(f"{m['mean']:.4g}")
            else:
                cells.append(f"{m['mean']:.4g} +- {m['ci95']:.2g}")
        rows.append(cells)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)
