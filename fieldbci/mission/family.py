"""Mission families: load and validate a family file, generate missions from it by seed.

Mission i of seed S is drawn from its own stream (`SeedSequence([S, i])`): the same family
and seed give byte-identical YAML, and the first 20 missions of `--n 50` are those of
`--n 20`. A draw that cannot be flown is rejected and redrawn (from the same stream); the
reasons are counted. Checks, beyond `fieldbci validate`'s geometry (slot separation, the
master's bank on the tightest turn, geofence and altitude containment):
- `outer_follower`: the follower on the outside of the tightest turn flies faster
  (v (r + y) / r) on a larger circle; its speed must stay 1 m/s below the followers' 12 m/s
  limit (room to correct errors) and its bank within the airframe's 30 degrees;
- `nav_margin`: every pair of vehicles (slots and the master) at least
  `min_separation_m + 3 sqrt(2) gps_noise_m` apart in the formation: followers fly by GPS
  estimates, so two vehicles' relative position error has std sqrt(2) gps_noise_m per axis
  (each has its own estimate error); 3 standard deviations of it must fit between the
  nominal distance and the minimum. (Found on the first 20-mission `spiral_5` figure: the
  three flights with separation violations were those where the margin was under 2.2 std.)
- `loss_at_slot`: the combined loss at every slot's distance from the master,
  1 - (1 - outage(d)) (1 - extra_loss) (1 - burst stationary loss), within
  `radio.loss_at_slot` when the family gives one.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from fieldbci.mission.dist import Dist
from fieldbci.mission.family_schema import FamilyModel
from fieldbci.mission.loader import (
    G_MPS2,
    MAX_BANK_RAD,
    Mission,
    MissionError,
    _format_validation,
    geometry_errors,
    parse_mission,
    yaml_mapping,
)
from fieldbci.mission.schema import SLOT_OFFSETS_FRD, MissionModel
from fieldbci.radio.link import outage_probability

log = logging.getLogger(__name__)

FOLLOWER_MAX_SPEED_MPS = 12.0  # the followers' commanded-speed limit (formation.expert_follower_velocity)
OUTER_SPEED_MARGIN_MPS = 1.0
NAV_MARGIN_STD = 3.0  # standard deviations of two vehicles' relative GPS error kept clear of min_separation_m


class FamilyError(MissionError):
    """A family file that is malformed, or from which no flyable mission can be drawn."""


@dataclass(frozen=True)
class Family:
    spec: FamilyModel
    yaml_text: str
    source: str = "<string>"

    @property
    def name(self) -> str:
        return self.spec.family

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.yaml_text.encode()).hexdigest()


@dataclass
class Generated:
    """Missions drawn from a family, with their YAML text, file names and the redraws."""

    family: str
    seed: int
    missions: list[Mission] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    file_names: list[str] = field(default_factory=list)
    redraws: int = 0
    redraw_reasons: Counter[str] = field(default_factory=Counter)

    def redraw_summary(self) -> str:
        if not self.redraws:
            return "no infeasible draws"
        why = ", ".join(f"{k} {v}" for k, v in sorted(self.redraw_reasons.items()))
        return f"redrew {self.redraws} infeasible draw{'s' if self.redraws != 1 else ''} ({why})"


def is_family_data(data: Any) -> bool:
    """A family file has a top-level `family:` key (a mission has `name:`)."""
    return isinstance(data, dict) and "family" in data


def parse_family(text: str, source: str = "<string>") -> Family:
    """Parse and validate family YAML text; FamilyError lists every problem with its field path."""
    data = yaml_mapping(text, source, "family", FamilyError)
    if "family" not in data:
        hint = " (this looks like a mission: it has `name:`)" if "name" in data else ""
        raise FamilyError(f"{source}: not a family file: no top-level `family:` key{hint}")
    try:
        spec = FamilyModel.model_validate(data)
    except ValidationError as exc:
        raise FamilyError(f"{source}: invalid family", details=_format_validation(exc)) from None
    hp = spec.path.hover_points
    if int(hp.count.hi) * hp.min_gap > 1.0:
        raise FamilyError(f"{source}: invalid family", details=[
            f"path.hover_points.min_gap: {hp.count.hi} hover points cannot be {hp.min_gap:g} apart in (0, 1]"])
    return Family(spec=spec, yaml_text=text, source=source)


def load_family(path: str | Path) -> Family:
    p = Path(path)
    if p.is_dir():
        raise FamilyError(f"{p}: is a directory, not a family file")
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise FamilyError(f"{p}: no such file") from None
    except UnicodeDecodeError:
        raise FamilyError(f"{p}: not a text file (not UTF-8)") from None
    except OSError as exc:
        raise FamilyError(f"{p}: cannot read: {exc.strerror}") from None
    return parse_family(text, source=str(p))


# --- drawing ---------------------------------------------------------------------------------

def _sig(x: float, digits: int = 4) -> float:
    """Round to significant digits (powers and rates that span decades)."""
    return float(f"{x:.{digits}g}")


def _d(dist: Dist, rng: np.random.Generator, nd: int | None = None) -> Any:
    v = dist.draw(rng)
    if nd is not None and isinstance(v, float):
        return round(v, nd)
    return v


def _hover_points(f: FamilyModel, rng: np.random.Generator) -> list[dict[str, float]]:
    hp = f.path.hover_points
    n = int(hp.count.draw(rng))
    placement = hp.placement.draw(rng)
    if n == 0:
        return []
    if placement == "even":
        ats = [(k + 1) / n for k in range(n)] if hp.last_at_end else [(k + 1) / (n + 1) for k in range(n)]
    else:
        # Sorted uniforms on [0, 1 - n g] shifted by k g: every gap (and the first point) >= g.
        free = n - 1 if hp.last_at_end else n
        u = np.sort(rng.random(free)) * (1.0 - n * hp.min_gap)
        ats = [float(u[k] + (k + 1) * hp.min_gap) for k in range(free)]
        if hp.last_at_end:
            ats.append(1.0)
    return [{"at": round(a, 3), "hover_s": _d(hp.hover_s, rng, 1)} for a in ats]


def _draw(f: FamilyModel, rng: np.random.Generator, name: str) -> dict[str, Any]:
    """One mission as a plain dict, every field explicit. The draw order is fixed."""
    sw = f.swarm
    nf = int(sw.followers.draw(rng))
    pick = sorted(rng.permutation(len(sw.slots))[:nf].tolist())
    formation = [sw.slots[j] for j in pick]  # the slot set's order: readable and canonical
    sp = f.path.spiral
    spiral = {
        "center_ned_m": list(sp.center_ned_m),
        "start_radius_m": _d(sp.start_radius_m, rng, 2),
        "end_radius_m": _d(sp.end_radius_m, rng, 2),
        "turns": _d(sp.turns, rng, 3),
        "start_alt_m": _d(sp.start_alt_m, rng, 2),
        "end_alt_m": _d(sp.end_alt_m, rng, 2),
        "start_angle_deg": _d(sp.start_angle_deg, rng, 1),
    }
    path = {
        "spiral": spiral,
        "cruise_speed_mps": _d(f.path.cruise_speed_mps, rng, 2),
        "hover_points": _hover_points(f, rng),
        "settle_tolerance_m": _d(f.path.settle_tolerance_m, rng, 2),
        "settle_timeout_s": _d(f.path.settle_timeout_s, rng, 1),
        "accel_mps2": _d(f.path.accel_mps2, rng, 2),
    }
    r = f.radio
    radio: dict[str, Any] = {
        "tx_power_w": _sig(r.tx_power_w.draw(rng)),
        "bandwidth_hz": _sig(r.bandwidth_hz.draw(rng)),
        "path_loss_exponent": _d(r.path_loss_exponent, rng, 3),
        "noise_w": _sig(r.noise_w.draw(rng)),
        "interference_w": _sig(r.interference_w.draw(rng)),
        "sinr_threshold_db": _d(r.sinr_threshold_db, rng, 2),
        "rayleigh_fading": r.rayleigh_fading.draw(rng),
        "message_bits": int(r.message_bits.draw(rng)),
        "broadcast_hz": _d(r.broadcast_hz, rng, 2),
        "extra_loss": _d(r.extra_loss, rng, 3),
        "burst": None if r.burst is None else {
            "good_to_bad_hz": _d(r.burst.good_to_bad_hz, rng, 3),
            "bad_to_good_hz": _d(r.burst.bad_to_good_hz, rng, 3),
            "bad_loss": _d(r.burst.bad_loss, rng, 3),
            "good_loss": _d(r.burst.good_loss, rng, 3),
        },
        "latency_s": _d(r.latency_s, rng, 4),
        "jitter_s": _d(r.jitter_s, rng, 4),
    }
    env = f.environment
    wind_mps = float(env.wind_speed_mps.draw(rng))
    wind_from_rad = math.radians(float(env.wind_from_deg.draw(rng)))
    wind_down = float(env.wind_down_mps.draw(rng))
    environment = {
        # The air moves toward the opposite of where it comes from.
        "wind_ned_mps": [round(-wind_mps * math.cos(wind_from_rad), 2) + 0.0,
                         round(-wind_mps * math.sin(wind_from_rad), 2) + 0.0, round(wind_down, 2)],
        "gust_std_mps": _d(env.gust_std_mps, rng, 2),
    }
    sensors = {
        "gps_noise_m": _d(f.sensors.gps_noise_m, rng, 3),
        "vel_noise_mps": _d(f.sensors.vel_noise_mps, rng, 3),
        "pos_error_tau_s": _d(f.sensors.pos_error_tau_s, rng, 2),
    }
    geofence = {
        "max_radius_m": _d(f.geofence.max_radius_m, rng, 1),
        "max_alt_m": _d(f.geofence.max_alt_m, rng, 1),
        "action": f.geofence.action.draw(rng),
    }
    return {
        "name": name,
        "home": f.home.model_dump(mode="json"),
        "swarm": {
            "followers": nf,
            "slot_spacing_m": _d(sw.slot_spacing_m, rng, 2),
            "formation": formation,
            "min_separation_m": _d(sw.min_separation_m, rng, 2),
            # The shipped missions' profiles: alternating Jetson Nano / TX2 followers.
            "compute": {"master": "tx2", "followers": ["nano" if i % 2 == 0 else "tx2" for i in range(nf)]},
            # Copied, not drawn (no rng draw): the other fields keep their streams with or without it.
            **({} if sw.link_timeout_s is None else {"link_timeout_s": sw.link_timeout_s}),
            **({} if sw.collision_prevention_m is None else {"collision_prevention_m": sw.collision_prevention_m}),
        },
        "path": path,
        "radio": radio,
        "compute": f.compute.model_dump(mode="json"),
        "sensors": sensors,
        "environment": environment,
        "geofence": geofence,
        "scoring": f.scoring.model_dump(mode="json"),
    }


# --- feasibility -------------------------------------------------------------------------------

def _reason(err: str) -> str:
    if err.startswith("swarm.slot_spacing_m"):
        return "separation"
    if err.startswith("path.spiral: tightest"):
        return "bank"
    if err.startswith("geofence"):
        return "geofence"
    if err.startswith("path.spiral"):
        return "altitude"
    return "geometry"


def slot_losses(m: Mission) -> np.ndarray:
    """(N,) combined loss probability of a broadcast at each slot's distance from the master."""
    dist_m = np.linalg.norm(m.slot_offsets_frd_m(), axis=1)
    r = m.radio
    out = outage_probability(dist_m, r)
    burst = 0.0
    if r.burst is not None and r.burst.good_to_bad_hz > 0:
        pi_bad = r.burst.good_to_bad_hz / (r.burst.good_to_bad_hz + r.burst.bad_to_good_hz)
        burst = pi_bad * r.burst.bad_loss + (1.0 - pi_bad) * r.burst.good_loss
    elif r.burst is not None:
        burst = r.burst.good_loss
    return 1.0 - (1.0 - out) * (1.0 - r.extra_loss) * (1.0 - burst)


def infeasibility(m: Mission, f: FamilyModel) -> list[tuple[str, str]]:
    """(reason, detail) for each way the mission cannot be flown as the family wants."""
    found = [(_reason(e), e) for e in geometry_errors(m)]
    pts = np.vstack([np.zeros((1, 3)), m.slot_offsets_frd_m()])
    gap = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    gap[np.diag_indices(len(pts))] = np.inf
    need_m = m.swarm.min_separation_m + NAV_MARGIN_STD * math.sqrt(2.0) * m.sensors.gps_noise_m
    if gap.min() < need_m:
        a, b = np.unravel_index(int(np.argmin(gap)), gap.shape)
        names = ("master", *m.swarm.slots)
        found.append(("nav_margin", f"{names[a]} and {names[b]} {gap.min():.2f} m apart, closer than "
                      f"min_separation_m + 3 sqrt(2) gps_noise_m = {need_m:.2f} m"))
    v = m.path.cruise_speed_mps
    r_min = m.spiral.min_radius_of_curvature_m()
    y_m = float(np.abs(m.slot_offsets_frd_m()[:, 1]).max())
    v_out = v * (r_min + y_m) / r_min
    bank_out = math.atan(v * v_out / (G_MPS2 * r_min))  # a = v_out^2 / (r + y) = v v_out / r
    if v_out > FOLLOWER_MAX_SPEED_MPS - OUTER_SPEED_MARGIN_MPS or bank_out > MAX_BANK_RAD:
        found.append(("outer_follower", f"outer follower on the {r_min:.1f} m turn needs {v_out:.1f} m/s and "
                      f"{math.degrees(bank_out):.0f} deg of bank"))
    if f.radio.loss_at_slot is not None:
        loss = slot_losses(m)
        lo, hi = f.radio.loss_at_slot.min, f.radio.loss_at_slot.max
        if loss.min() < lo or loss.max() > hi:
            found.append(("loss_at_slot", f"loss at the slots {loss.min():.2f}..{loss.max():.2f}, "
                          f"wanted within {lo:g}..{hi:g}"))
    return found


# --- generation --------------------------------------------------------------------------------

def mission_name(family: str, seed: int, index: int) -> str:
    return f"{family}-s{seed}-{index:03d}"


def _to_yaml(family: Family, seed: int, index: int, model: MissionModel) -> str:
    head = (
        f"# Generated by `fieldbci missions generate` from family {family.name!r}, seed {seed}, "
        f"mission {index}\n# (family file sha256 {family.sha256[:16]}); regenerate rather than edit.\n"
    )
    # Families draw no faults, and a link timeout only when the family sets one: leave them out
    # otherwise, so generated files read as before.
    skip: dict[str, Any] = {} if model.faults else {"faults": True}
    unset = {n for n in ("link_timeout_s", "collision_prevention_m") if getattr(model.swarm, n) is None}
    if unset:
        skip["swarm"] = unset
    dump = model.model_dump(mode="json", exclude=skip)
    body = yaml.safe_dump(dump, sort_keys=False, default_flow_style=None, width=100)
    return head + body


def generate(family: Family, n: int, seed: int) -> Generated:
    """Draw `n` flyable missions from `family` with `seed` (>= 0); FamilyError if impossible."""
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise FamilyError(f"--n must be an integer >= 1, got {n!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise FamilyError(f"--seed must be an integer in 0..2^63-1, got {seed!r}")
    f = family.spec
    out = Generated(family=family.name, seed=seed)
    for i in range(n):
        rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
        name = mission_name(family.name, seed, i)
        tried: Counter[str] = Counter()
        examples: dict[str, str] = {}
        for _ in range(f.generator.max_redraws):
            data = _draw(f, rng, name)
            try:
                model = MissionModel.model_validate(data)
            except ValidationError as exc:
                # The fixed parts of the family make an invalid mission: no redraw can help.
                raise FamilyError(f"{family.source}: the family draws invalid missions",
                                  details=_format_validation(exc)) from None
            text = _to_yaml(family, seed, i, model)
            mission = Mission(spec=model, yaml_text=text, source=f"{name}.yaml")
            bad = infeasibility(mission, f)
            if not bad:
                break
            for reason, detail in bad:
                examples.setdefault(reason, detail)
            tried[bad[0][0]] += 1
        else:
            raise FamilyError(
                f"{family.source}: impossible geometry or radio: no flyable mission in "
                f"{f.generator.max_redraws} draws (mission {i}, seed {seed})",
                details=[f"{k}: {v} draws, e.g. {examples[k]}" for k, v in sorted(tried.items())],
            )
        # What `fieldbci validate` will say of the file: it must pass (a MissionError here is a bug).
        out.missions.append(parse_mission(text, source=f"{name}.yaml"))
        out.texts.append(text)
        out.file_names.append(f"{name}.yaml")
        out.redraws += sum(tried.values())
        out.redraw_reasons.update(tried)
    log.info("family %s seed %d: %d missions, %s", family.name, seed, n, out.redraw_summary())
    return out


def write_generated(gen: Generated, out_dir: str | Path) -> list[Path]:
    """Write the generated YAMLs into `out_dir` (created); returns their paths."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise FamilyError(f"--out {d}: exists and is not a directory")
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in zip(gen.file_names, gen.texts, strict=True):
        p = d / name
        p.write_bytes(text.encode("utf-8"))
        paths.append(p)
    return paths


__all__ = [
    "SLOT_OFFSETS_FRD",
    "Family",
    "FamilyError",
    "Generated",
    "generate",
    "infeasibility",
    "is_family_data",
    "load_family",
    "parse_family",
    "slot_losses",
    "write_generated",
]
