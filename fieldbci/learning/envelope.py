"""The envelope a policy was trained for, and whether a mission lies inside it.

`fieldbci train` records in the checkpoint header (`envelope`) what its training missions
spanned: the follower count, the set of slot names, and the range of every mission figure the
policy's inputs depend on. `fieldbci eval` / `fieldbci fly` then

* accept a mission inside the envelope without any flag,
* warn (and fly) where a figure lies outside its trained range,
* refuse only what cannot work: another follower count (the policy is trained for N
  followers), or a slot name it never saw; every refusal names `--allow-other-mission`.

A checkpoint written before envelopes existed has none; it keeps the old rule (its training
mission only, unless `--allow-other-mission`). No torch here: the SITL trial imports it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

from fieldbci.errors import FieldbciError
from fieldbci.mission.loader import Mission

ALLOW_FLAG = "--allow-other-mission"

RANGE_TOLERANCE = 1e-6
"""Relative slack on a range's ends (figures pass through YAML and JSON)."""


def mission_figures(mission: Mission, extra_loss: float = 0.0) -> dict[str, float]:
    """The figures of `mission` an envelope keeps ranges of (`extra_loss`: training's own)."""
    sp, path, radio = mission.path.spiral, mission.path, mission.radio
    wind = mission.environment.wind_ned_mps
    return {
        "slot_spacing_m": float(mission.swarm.slot_spacing_m),
        "radius_min_m": float(min(sp.start_radius_m, sp.end_radius_m)),
        "radius_max_m": float(max(sp.start_radius_m, sp.end_radius_m)),
        "climb_m": float(sp.end_alt_m - sp.start_alt_m),
        "cruise_speed_mps": float(path.cruise_speed_mps),
        "broadcast_hz": float(radio.broadcast_hz),
        "extra_loss": float(1.0 - (1.0 - getattr(radio, "extra_loss", 0.0)) * (1.0 - extra_loss)),
        "wind_mps": float(math.hypot(wind[0], wind[1])),
        "gust_std_mps": float(mission.environment.gust_std_mps),
        "gps_noise_m": float(mission.sensors.gps_noise_m),
    }


def build_envelope(missions: Sequence[Mission], extra_loss: float = 0.0) -> dict[str, Any]:
    """The envelope of a training set (all missions must have one follower count)."""
    if not missions:
        raise FieldbciError("no training missions")
    counts = sorted({m.n_followers for m in missions})
    if len(counts) != 1:
        raise FieldbciError(f"training missions have different follower counts {counts}; train one policy per swarm size")
    figs = [mission_figures(m, extra_loss) for m in missions]
    ranges = {k: [min(f[k] for f in figs), max(f[k] for f in figs)] for k in figs[0]}
    slots = sorted({s for m in missions for s in m.swarm.slots})
    return {"n_followers": counts[0], "slots": slots, "ranges": ranges, "n_missions": len(missions)}


def check_envelope(envelope: dict[str, Any], mission: Mission) -> tuple[list[str], list[str]]:
    """``(refusals, warnings)`` for flying `mission` with a policy trained for `envelope`."""
    refusals: list[str] = []
    warnings: list[str] = []
    n = int(envelope.get("n_followers", mission.n_followers))
    if n != mission.n_followers:
        refusals.append(f"trained for {n} followers, mission {mission.name} has {mission.n_followers}")
    known = set(envelope.get("slots", []))
    unknown = [s for s in mission.swarm.slots if known and s not in known]
    if unknown:
        refusals.append(f"slot(s) {', '.join(unknown)} never seen in training (trained slots: {', '.join(sorted(known))})")
    figs = mission_figures(mission)
    for key, rng in dict(envelope.get("ranges", {})).items():
        if key not in figs or key == "extra_loss":
            continue  # the radio's extra loss of a mission is a condition to report, not a fit
        lo, hi = float(rng[0]), float(rng[1])
        v = figs[key]
        slack = RANGE_TOLERANCE * max(1.0, abs(lo), abs(hi))
        if v < lo - slack or v > hi + slack:
            warnings.append(f"{key} {v:g} outside the trained range {lo:g}..{hi:g}")
    return refusals, warnings


def check_policy_for_mission(header: dict[str, Any], mission: Mission, *, allow_other_mission: bool,
                             source: str = "policy") -> list[str]:
    """Apply the envelope rule (or, for a header without one, the training-mission rule).

    Returns the warnings to show; raises `FieldbciError` naming `--allow-other-mission` for
    a refusal (unless `allow_other_mission`, when refusals become warnings too).
    """
    envelope = header.get("envelope")
    if isinstance(envelope, dict):
        refusals, warnings = check_envelope(envelope, mission)
    else:
        refusals, warnings = [], []
        n = header.get("n_followers")
        if n is not None and int(n) != mission.n_followers:
            refusals.append(f"trained for {n} followers, mission {mission.name} has {mission.n_followers}")
        sha = header.get("mission_sha256")
        if sha and sha != mission.sha256:
            refusals.append(
                f"trained on mission {header.get('mission_name', '?')} only (a checkpoint without an envelope),"
                f" not {mission.name}"
            )
    if refusals and not allow_other_mission:
        raise FieldbciError(
            f"{source}: cannot fly {mission.name}", details=[*refusals, f"{ALLOW_FLAG} to fly it anyway"]
        )
    return [*(f"{r} (flown anyway: {ALLOW_FLAG})" for r in refusals), *warnings]


def describe(envelope: dict[str, Any]) -> Iterable[str]:
    """Human-readable lines of an envelope (for `fieldbci train`'s summary)."""
    yield f"{envelope['n_followers']} followers, slots {', '.join(envelope['slots'])}, {envelope['n_missions']} mission(s)"
    for k, (lo, hi) in envelope["ranges"].items():
        yield f"  {k}: {lo:g}..{hi:g}"
