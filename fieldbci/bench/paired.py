"""Statistics of the learning bench's evaluation sections, on campaign result rows.

A row is one run of a campaign (`fieldbci.campaign.store`): `policy` (the name the bench
gave it), `mission`, `seed`, `status`, the scorer's metrics, and `followers_lost` (added by
the bench from the run's log). Only runs with status "ok" (mission completed, landed, the
scorer calls it complete) enter a mean; the others are counted and listed, never averaged
in as good ones.

Paired differences pair run k of policy A with run k of policy B: the same mission and the
same seed (the campaign gives every policy the same missions and seeds). A pair counts only
when both runs completed; the pairs left out are counted per side, so a comparison in which
one policy failed where the other flew says so.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from fieldbci.scoring.aggregate import mean_ci95


@dataclass(frozen=True)
class Metric:
    key: str  # the bench's name for it
    column: str  # the row's column
    label: str
    lower_is_better: bool


METRICS: tuple[Metric, ...] = (
    Metric("slot_error_m", "mean_position_error_cruise_m", "slot error, cruise (m)", True),
    Metric("normalized_reward", "normalized_reward", "normalized reward", False),
    Metric("followers_lost", "followers_lost", "followers lost per run", True),
    Metric("separation_violations", "separation_violations", "separation violations per run", True),
)
METRIC_BY_KEY = {m.key: m for m in METRICS}
OUTCOMES = ("holds", "reversed", "not resolved")
CLOSE_RUNS = 20


def _value(row: dict[str, Any], column: str) -> float | None:
    v = row.get(column)
    return None if v is None else float(v)


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One policy at one point: run counts, each metric's mean and 95 % CI over the completed
    runs, the runs that lost a follower, and every run that did not complete (with why)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    lost = [r for r in ok if (r.get("followers_lost") or 0) > 0]
    return {
        "runs": len(rows),
        "completed": len(ok),
        "incomplete": sum(r.get("status") == "incomplete" for r in rows),
        "failed": sum(r.get("status") == "failed" for r in rows),
        "metrics": {m.key: mean_ci95([v for r in ok if (v := _value(r, m.column)) is not None]) for m in METRICS},
        "runs_losing_a_follower": len(lost),
        "not_completed": [{"mission": r.get("mission_name") or r.get("mission"), "seed": r.get("seed"), "status": r.get("status"),
                           "error": r.get("error") or ""} for r in rows if r.get("status") != "ok"],
    }


def pair_key(row: dict[str, Any]) -> tuple[str, int]:
    return (str(row.get("mission")), int(row.get("seed", -1)))


def paired_difference(rows_a: Iterable[dict[str, Any]], rows_b: Iterable[dict[str, Any]],
                      column: str) -> dict[str, Any]:
    """Mean of (A - B) over the runs both flew on the same mission and seed, with its 95 % CI.

    `n_pairs` pairs entered; `a_not_completed` / `b_not_completed`: pairs left out because A's
    (B's) run did not complete (a pair where both failed counts on both sides); `unpaired`:
    runs of one side with no partner (a missing run)."""
    a = {pair_key(r): r for r in rows_a}
    b = {pair_key(r): r for r in rows_b}
    diffs: list[float] = []
    a_bad = b_bad = 0
    for k in sorted(set(a) & set(b)):
        ra, rb = a[k], b[k]
        a_ok, b_ok = ra.get("status") == "ok", rb.get("status") == "ok"
        a_bad += not a_ok
        b_bad += not b_ok
        va, vb = _value(ra, column), _value(rb, column)
        if a_ok and b_ok and va is not None and vb is not None:
            diffs.append(va - vb)
    stats = mean_ci95(diffs)
    return {**stats, "n_pairs": len(diffs), "a_not_completed": a_bad, "b_not_completed": b_bad,
            "unpaired": len(set(a) ^ set(b))}


def sign(diff: dict[str, Any]) -> int:
    """+1 when the 95 % CI of the difference lies above 0, -1 below, 0 when it holds 0 (or
    there are fewer than 2 pairs, so no CI)."""
    mean, ci = diff.get("mean"), diff.get("ci95")
    if mean is None or ci is None:
        return 0
    if mean - ci > 0.0:
        return 1
    if mean + ci < 0.0:
        return -1
    return 0


def claim_outcome(diff_a_minus_b: dict[str, Any], lower_is_better: bool) -> str:
    """The claim "A is better than B" judged on the paired difference A - B: "holds" when the
    CI excludes 0 in the claimed direction, "reversed" when it excludes 0 the other way,
    "not resolved" otherwise."""
    s = sign(diff_a_minus_b)
    if s == 0:
        return "not resolved"
    better = s < 0 if lower_is_better else s > 0
    return "holds" if better else "reversed"


def direction_text(name: str, reference: str, diff: dict[str, Any], metric: Metric) -> str:
    """Which way a paired difference falls, in words."""
    s = sign(diff)
    if diff.get("mean") is None:
        return f"{name} vs {reference}: no completed pair"
    what = metric.label.split(" (")[0]
    if s == 0:
        return f"{name} vs {reference}: not resolved (the 95 % CI of the {what} difference holds 0{close_hint(diff)})"
    higher = s > 0
    good = higher != metric.lower_is_better
    return (f"{name} has a {'higher' if higher else 'lower'} {what} than {reference} "
            f"({'better' if good else 'worse'}; the 95 % CI excludes 0)")


def paper_order(by_policy: Mapping[str, Sequence[dict[str, Any]]], order: Sequence[str],
                metrics: Sequence[Metric] = (METRIC_BY_KEY["slot_error_m"], METRIC_BY_KEY["normalized_reward"]),
                ) -> list[dict[str, Any]]:
    """The claimed order order[0] > order[1] > ... tested pair by pair (every i < j), on each
    metric, by paired differences: one dict per (pair, metric) with the outcome."""
    out = []
    for i, a in enumerate(order):
        for b in order[i + 1:]:
            for m in metrics:
                d = paired_difference(by_policy.get(a, ()), by_policy.get(b, ()), m.column)
                out.append({"better": a, "worse": b, "metric": m.key, "difference": d,
                            "outcome": claim_outcome(d, m.lower_is_better)})
    return out


def fmt_ci(stats: dict[str, Any], digits: int = 4) -> str:
    if stats.get("mean") is None:
        return "-"
    if stats.get("ci95") is None:
        return f"{stats['mean']:.{digits}g}"
    return f"{stats['mean']:.{digits}g} ± {stats['ci95']:.2g}"


def order_line(result: dict[str, Any], point: str) -> str:
    d = result["difference"]
    m = METRIC_BY_KEY[result["metric"]]
    left = ""
    if d["a_not_completed"] or d["b_not_completed"]:
        left = (f"; pairs left out: {d['a_not_completed']} where {result['better']} did not complete, "
                f"{d['b_not_completed']} where {result['worse']} did not")
    return (f"paper order at {point}: {result['better']} > {result['worse']} on {m.label}: {result['outcome'].upper()} "
            f"(paired {result['better']} - {result['worse']} = {fmt_ci(d)}, {d['n_pairs']} pairs{left}"
            f"{close_hint(d)})")


def close_hint(diff: dict[str, Any]) -> str:
    """For an unresolved difference on fewer than 20 pairs: how to get more (the issue asks
    20 runs per point where a comparison is close)."""
    if sign(diff) != 0 or diff.get("n_pairs", 0) >= CLOSE_RUNS or diff.get("n_pairs", 0) == 0:
        return ""
    return f"; close: --runs {CLOSE_RUNS} adds runs to the same campaigns"


__all__ = ["METRICS", "METRIC_BY_KEY", "Metric", "claim_outcome", "direction_text", "paired_difference",
           "paper_order", "sign", "summarise"]
