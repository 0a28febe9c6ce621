"""Plain-text summary of a trial's score (what `fieldbci fly` prints at the end)."""

from __future__ import annotations

from typing import Any


def _f(x: Any, fmt: str = ".3f") -> str:
    return "-" if x is None else format(x, fmt)


def score_table(score: dict[str, Any]) -> str:
    """The headline metrics, then one row per follower."""
    e = score.get("energy_j", {})
    lines = [
        f"mission {score.get('mission')}  policy {score.get('policy_algo') or '-'}  "
        f"completed {score.get('completed')}  truncated {score.get('truncated')}  complete {score.get('complete', True)}",
        *[f"  incomplete: {r.get('message')}" for r in score.get("incomplete_reasons", [])],
        f"  normalized reward          {_f(score.get('normalized_reward'))}  "
        f"(vs master's raw command {_f(score.get('normalized_reward_master_cmd'))})",
        f"  position error cruise (m)  {_f(score.get('mean_position_error_cruise_m'))}",
        f"  position error whole (m)   {_f(score.get('mean_position_error_m'))}",
        f"  completion time (s)        {_f(score.get('completion_time_s'), '.1f')}",
        f"  energy comp+comm (J)       {_f(e.get('comp_comm'), '.4g')}  (total {_f(e.get('total'), '.4g')} J "
        f"with propulsion {_f(e.get('propulsion'), '.4g')} J)",
        f"  min separation (m)         {_f(score.get('min_separation_m'))}  "
        f"violations {score.get('separation_violations')}",
        f"  link delivery ratio        {_f(score.get('link_delivery_ratio'))}",
    ]
    rows = [("vehicle", "slot", "reward", "reward mcmd", "err cruise m", "err whole m", "delivery")]
    for v in score.get("per_vehicle", []):
        if v.get("role") != "follower":
            continue
        rows.append((str(v["vehicle"]), str(v.get("slot")), _f(v.get("normalized_reward")),
                     _f(v.get("normalized_reward_master_cmd")),
                     _f(v.get("mean_position_error_cruise_m")), _f(v.get("mean_position_error_m")),
                     _f((v.get("link") or {}).get("delivery_ratio"))))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    for w in score.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)
