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


def is_complete(run: dict[str, Any]) -> bool:
    """A whole run (`fieldbci.scoring.complete`); scores from before that field: not truncated."""
    return bool(run.get("complete", not run.get("truncated", False)))


def _metric(run: dict[str, Any], key: str, include_incomplete: bool) -> Any:
    """The run's value of `key`; an incomplete run asked in gives its flown part's value."""
    value = get_key(run, key)
    if value is None and include_incomplete and not is_complete(run):
        value = get_key(run.get("flown") or {}, key)
    return value


def aggregate(runs: list[dict[str, Any]], *, include_incomplete: bool = False) -> dict[str, Any]:
    """Means with 95% CI over runs, overall and grouped by (policy_algo, n_followers).

    Incomplete runs (a log that ended early, an abort, a lost vehicle) are listed apart in
    "incomplete" and left out of every mean unless `include_incomplete` (then their flown
    part's mission metrics count, and each group says how many of its runs were incomplete)."""
    used = [r for r in runs if include_incomplete or is_complete(r)]

    def block(rs: list[dict[str, Any]]) -> dict[str, Any]:
        return {key: mean_ci95([_metric(r, key, include_incomplete) for r in rs]) for key in METRIC_KEYS}

    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((str(r.get("policy_algo", "")), int(r.get("n_followers", 0))), []).append(r)
    out_groups = []
    for (algo, n), rs in sorted(groups.items()):
        mine = [r for r in rs if include_incomplete or is_complete(r)]
        out_groups.append({"policy_algo": algo, "n_followers": n, "n_runs": len(mine),
                           "n_incomplete": sum(not is_complete(r) for r in rs), "metrics": block(mine)})
    return {
        "n_runs": len(used),
        "include_incomplete": include_incomplete,
        "incomplete": [{"log": r.get("log"), "policy_algo": r.get("policy_algo", ""),
                        "n_followers": r.get("n_followers"),
                        "reasons": [x.get("message") for x in r.get("incomplete_reasons", [])]
                        or (["log file truncated"] if r.get("truncated") else [])}
                       for r in runs if not is_complete(r)],
        "overall": block(used),
        "groups": out_groups,
    }


def score_logs(paths: Sequence[str | os.PathLike[str]], *, include_incomplete: bool = False) -> dict[str, Any]:
    """Score every log, then aggregate: {"runs": [...], "n_runs", "incomplete", "overall", "groups"}."""
    runs = [score_log(p) for p in paths]
    return {"runs": runs, **aggregate(runs, include_incomplete=include_incomplete)}


def comparison_table(agg: dict[str, Any], keys: Sequence[str] = (
    "normalized_reward", "normalized_reward_master_cmd", "mean_position_error_cruise_m", "completion_time_s",
    "energy_j.comp_comm",
)) -> str:
    """A plain-text table: one row per (algorithm, swarm size), mean +- CI per metric."""
    head = ["algorithm", "followers", "runs", "incomplete", *keys]
    rows = [head]
    for g in agg["groups"]:
        n_inc = g.get("n_incomplete", 0)
        left = "in the means" if agg.get("include_incomplete") else "left out"
        cells = [g["policy_algo"] or "-", str(g["n_followers"]), str(g["n_runs"]),
                 f"{n_inc} ({left})" if n_inc else "0"]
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
    table = "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)
    bad = agg.get("incomplete") or []
    if not bad:
        return table
    how = "included in the means (--include-incomplete)" if agg.get("include_incomplete") else \
        "left out of the means; --include-incomplete counts their flown part"
    lines = [table, f"incomplete runs ({len(bad)}, {how}):"]
    lines += [f"  {b['log']}: {'; '.join(str(x) for x in b['reasons'])}" for b in bad]
    return "\n".join(lines)
