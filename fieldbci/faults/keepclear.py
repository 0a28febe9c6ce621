"""Keeping the swarm clear of a vehicle that flies its own failsafe: one geometry for the headless
runner and the SITL controllers.

Two rules, both the ground station's (what a companion-computer swarm controller can do; PX4
itself knows nothing of the formation):

1. **Leave the formation on a GPS fix loss.** PX4 keeps dead-reckoning for EKF2_NOAID_TOUT
   (5 s) before it declares the position invalid and, COM_POS_FS_DELAY (1 s) later, lands in
   place. The follower's controller sees the fix type drop at once, so it uses those seconds to
   fly its vehicle to an escape slot outside the formation (`escape_offsets_frd_m`), on its own
   altitude, moving with the formation (the expert law on the newest broadcast): PX4's landing
   then comes down clear of every slot and of the master. If the fix returns before the
   failsafe, it rejoins.
2. **A keep-clear zone around every vehicle taken out of the formation** (failsafe, lost link,
   dead autopilot): a vertical cylinder of radius `zone_radius_m` (the mission's minimum
   separation plus `ZONE_MARGIN_M`, for GPS noise and tracking error) about its last known
   horizontal position. A vehicle known to be landing (flight mode LAND) only comes down, so
   its zone is the column below it (from one radius above it down); any other
   (holding, returning: it climbs to RTL_RETURN_ALT in place first; silent: nobody knows) keeps
   the whole column. The zone ends once the vehicle is on the ground (its `touchdown` or
   `crashed` record). Every commanded vehicle, the master included, gets its command pushed out
   of every zone after its policy or guidance (`keep_clear_velocity`, `keep_clear_position`):
   no inward speed inside the zone or faster than it can stop at its edge within
   `LOOKAHEAD_S`, and an outward speed growing with the depth inside.

Without a zone every function returns its input unchanged (the same object): a flight without
faults is bit for bit the flight it was.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission.assembly import assembly_plan
from fieldbci.mission.formation import expert_follower_velocity
from fieldbci.mission.loader import Mission

# Added to min_separation_m: both positions are estimates (0.3 m GPS error per axis each: 0.75 m
# apart measured between a silent vehicle's last estimate and its truth) plus a follower's
# tracking error; 1.0 m left 1.34 m in the fault campaign (spiral_8 seed 14000, gcs_link_loss).
ZONE_MARGIN_M = 1.5
ESCAPE_MARGIN_M = 1.5  # an escape slot's zone is this far clear of every other slot column
ESCAPE_STEP_M = 0.5  # the escape slot's distance from the master is searched in these steps
LOOKAHEAD_S = 1.0  # a vehicle outside a zone may close on its edge at most (gap / LOOKAHEAD_S)
PUSH_GAIN_PER_S = 1.5  # outward speed per metre inside a zone
MAX_PUSH_MPS = 3.0
# A pushed vehicle must not be pushed into a neighbour: within this much (added to
# min_separation_m) of a vehicle still in the formation on its layer, it may close on it only as
# fast as it could stop that far from it within LOOKAHEAD_S. Two zones' edges cross at the
# formation's slots (a 3 m zone about a slot 3 m from its neighbours): spiral_8's
# `back_left_up`, pushed out of two zones, sat 1.06 m from `up` for 6.6 s (seed 14002).
NEIGHBOUR_MARGIN_M = 0.5


def zone_radius_m(min_separation_m: float) -> float:
    return float(min_separation_m) + ZONE_MARGIN_M


def neighbour_clear_m(min_separation_m: float) -> float:
    """How far (horizontally, and vertically for "on its layer") a pushed vehicle keeps from the
    vehicles still in the formation (`keep_clear_velocity`'s `others_ned_m`)."""
    return float(min_separation_m) + NEIGHBOUR_MARGIN_M


@dataclass(frozen=True)
class Zone:
    """The keep-clear column of vehicle `k`: `center_ne_m` its last known horizontal position;
    `top_down_m` the NED down of the zone's top (None: the whole column)."""

    k: int
    center_ne_m: tuple[float, float]
    top_down_m: float | None
    radius_m: float

    def describe(self) -> str:
        where = f"NE ({self.center_ne_m[0]:.1f}, {self.center_ne_m[1]:.1f}) m"
        part = "the column below it (landing)" if self.top_down_m is not None else "its whole column"
        return f"vehicle {self.k} out of the formation at {where}: {part}, {self.radius_m:g} m radius"


def make_zone(k: int, pos_ned_m: Sequence[float] | NDArray[np.float64], landing: bool, radius_m: float) -> Zone:
    """The zone of vehicle k last known at `pos_ned_m`; `landing`: its last known mode is LAND."""
    top = float(pos_ned_m[2]) - radius_m if landing else None
    return Zone(int(k), (float(pos_ned_m[0]), float(pos_ned_m[1])), top, float(radius_m))


def _applies(z: Zone, pos_ned_m: NDArray[np.float64]) -> bool:
    return z.top_down_m is None or float(pos_ned_m[2]) >= z.top_down_m


def _outward(z: Zone, pos_ned_m: NDArray[np.float64]) -> tuple[float, float, float]:
    """(distance, unit n, unit e) from the zone's axis to the position (east when on the axis)."""
    dn, de = float(pos_ned_m[0]) - z.center_ne_m[0], float(pos_ned_m[1]) - z.center_ne_m[1]
    dist = math.hypot(dn, de)
    if dist < 1e-6:
        return 0.0, 0.0, 1.0
    return dist, dn / dist, de / dist


def _inside(z: Zone, n: float, e: float, slack_m: float = 0.0) -> bool:
    return math.hypot(n - z.center_ne_m[0], e - z.center_ne_m[1]) < z.radius_m - slack_m


def exit_point_ne_m(pos_ned_m: NDArray[np.float64], zones: Sequence[Zone]) -> tuple[float, float] | None:
    """The nearest horizontal point outside every zone in `zones` (those that apply at this
    altitude), None when the position is in none. Where zones overlap that is a radial
    projection onto one edge that no other zone covers, or a point where two edges cross: a
    vehicle between two zones leaves sideways, never from one zone into the other."""
    p_n, p_e = float(pos_ned_m[0]), float(pos_ned_m[1])
    live = [z for z in zones if _applies(z, pos_ned_m)]
    if not any(_inside(z, p_n, p_e) for z in live):
        return None
    eps = 1e-3
    cands: list[tuple[float, float]] = []
    for z in live:
        _, un, ue = _outward(z, pos_ned_m)
        cands.append((z.center_ne_m[0] + un * (z.radius_m + eps), z.center_ne_m[1] + ue * (z.radius_m + eps)))
    for i, a in enumerate(live):
        for b in live[i + 1:]:
            dn, de = b.center_ne_m[0] - a.center_ne_m[0], b.center_ne_m[1] - a.center_ne_m[1]
            d = math.hypot(dn, de)
            ra, rb = a.radius_m + eps, b.radius_m + eps
            if d < 1e-9 or d >= ra + rb or d <= abs(ra - rb):
                continue
            x = (d * d + ra * ra - rb * rb) / (2.0 * d)  # along a -> b
            h = math.sqrt(max(ra * ra - x * x, 0.0))
            mn, me = a.center_ne_m[0] + x * dn / d, a.center_ne_m[1] + x * de / d
            cands += [(mn - h * de / d, me + h * dn / d), (mn + h * de / d, me - h * dn / d)]
    free = [c for c in cands if not any(_inside(z, c[0], c[1], -1e-9) for z in live)]
    if not free:  # cannot happen for finitely many discs; stay put rather than guess
        return (p_n, p_e)
    return min(free, key=lambda c: math.hypot(c[0] - p_n, c[1] - p_e))


def keep_clear_velocity(pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                        zones: Sequence[Zone], others_ned_m: NDArray[np.float64] | None = None,
                        others_vel_ned_mps: NDArray[np.float64] | None = None,
                        clear_m: float = 0.0) -> tuple[NDArray[np.float64], list[int]]:
    """`_zone_velocity`, then, where a zone acted, the closing speed on each of `others_ned_m`
    (M, 3: the vehicles still in the formation, flying `others_vel_ned_mps`) within `clear_m` of
    its altitude limited so that it could stop `clear_m` from it within LOOKAHEAD_S
    (`_neighbour_limit`): a push never drives a vehicle into a neighbour."""
    out, acted = _zone_velocity(pos_ned_m, vel_ned_mps, zones)
    if acted and others_ned_m is not None and len(others_ned_m) and clear_m > 0.0:
        o = np.asarray(others_ned_m, dtype=np.float64).reshape(-1, 3)
        ov = np.zeros_like(o) if others_vel_ned_mps is None else np.asarray(others_vel_ned_mps, dtype=np.float64).reshape(-1, 3)
        out = _neighbour_limit(np.asarray(pos_ned_m, dtype=np.float64), np.array(out, dtype=np.float64), o, ov, clear_m)
    return out, acted


def neighbour_limit(pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                    others_ned_m: NDArray[np.float64] | None, others_vel_ned_mps: NDArray[np.float64] | None,
                    clear_m: float) -> NDArray[np.float64]:
    """`_neighbour_limit` on its own, zone or none, for a vehicle flying outside the formation's
    rules (the link fallback, toward a slot the flight plan only predicts): it must not close
    on a neighbour either, and one closer than `clear_m` (a master still hovering where the
    plan has it gone, drifting onto it) it backs away from at PUSH_GAIN_PER_S per metre short.
    Returns a new array."""
    out = np.array(vel_ned_mps, dtype=np.float64)
    if others_ned_m is None or not len(others_ned_m) or clear_m <= 0.0:
        return out
    o = np.asarray(others_ned_m, dtype=np.float64).reshape(-1, 3)
    ov = np.zeros_like(o) if others_vel_ned_mps is None else np.asarray(others_vel_ned_mps, dtype=np.float64).reshape(-1, 3)
    return _neighbour_limit(np.asarray(pos_ned_m, dtype=np.float64), out, o, ov, clear_m, PUSH_GAIN_PER_S)


def _neighbour_limit(p: NDArray[np.float64], v: NDArray[np.float64], others: NDArray[np.float64],
                     others_vel: NDArray[np.float64], clear_m: float, open_gain_per_s: float = 0.0
                     ) -> NDArray[np.float64]:
    # Closing speeds are relative: the formation flies together at up to 9 m/s, and a neighbour
    # 3 m ahead is not in the way of a vehicle flying its speed. Within clear_m, with
    # open_gain_per_s > 0, the gap must open at that rate per metre short (at most MAX_PUSH_MPS).
    for o, ov in zip(others, others_vel, strict=True):
        if abs(float(o[2] - p[2])) >= clear_m:
            continue  # another layer
        dn, de = float(o[0] - p[0]), float(o[1] - p[1])
        dist = math.hypot(dn, de)
        rel_n, rel_e = float(v[0] - ov[0]), float(v[1] - ov[1])
        if dist < 1e-6 or dist >= clear_m + math.hypot(rel_n, rel_e) * LOOKAHEAD_S:
            continue
        un, ue = dn / dist, de / dist
        closing = rel_n * un + rel_e * ue  # > 0: toward the neighbour
        most = max((dist - clear_m) / LOOKAHEAD_S, 0.0)
        if dist < clear_m and open_gain_per_s > 0.0:
            most = -min(open_gain_per_s * (clear_m - dist), MAX_PUSH_MPS)
        if closing > most:
            v[0] -= (closing - most) * un
            v[1] -= (closing - most) * ue
    return v


def _zone_velocity(pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                   zones: Sequence[Zone]) -> tuple[NDArray[np.float64], list[int]]:
    """The velocity command (3,) at the vehicle's estimated position, pushed out of `zones`;
    returns it (the input itself when no zone acts) and the vehicles whose zones acted.

    Inside a zone (or several): no speed toward the axis of any of them, and toward the nearest
    point outside them all (`exit_point_ne_m`) at least PUSH_GAIN_PER_S per metre from it (at
    most MAX_PUSH_MPS); what is left of the command across that direction is kept. Outside: the speed toward each zone's axis limited so that
    it could stop at the edge within LOOKAHEAD_S (the corrections add up)."""
    if not zones:
        return vel_ned_mps, []
    p = np.asarray(pos_ned_m, dtype=np.float64)
    v0n, v0e = float(vel_ned_mps[0]), float(vel_ned_mps[1])
    exit_ne = exit_point_ne_m(p, zones)
    if exit_ne is not None:
        acted = [z.k for z in zones if _applies(z, p) and _inside(z, float(p[0]), float(p[1]))]
        dn, de = exit_ne[0] - float(p[0]), exit_ne[1] - float(p[1])
        d = math.hypot(dn, de)
        out = np.array(vel_ned_mps, dtype=np.float64)
        for z in zones:  # no speed deeper into any zone it is in
            if z.k in acted:
                _, zn, ze = _outward(z, p)
                r = float(out[0]) * zn + float(out[1]) * ze
                if r < 0.0:
                    out[0] -= r * zn
                    out[1] -= r * ze
        if d < 1e-9:
            return out, acted
        un, ue = dn / d, de / d
        radial = float(out[0]) * un + float(out[1]) * ue
        want = max(radial, min(PUSH_GAIN_PER_S * d, MAX_PUSH_MPS))
        out[0] += (want - radial) * un
        out[1] += (want - radial) * ue
        return out, acted
    speed_xy = math.hypot(v0n, v0e)
    cn = ce = 0.0
    acted = []
    for z in zones:
        if not _applies(z, p):
            continue
        dist, un, ue = _outward(z, p)
        if dist >= z.radius_m + speed_xy * LOOKAHEAD_S:
            continue  # cannot reach the zone within the lookahead
        radial = v0n * un + v0e * ue  # > 0: moving away from the axis
        want = -(dist - z.radius_m) / LOOKAHEAD_S  # the fastest approach that stops at the edge
        if radial >= want:
            continue
        cn += (want - radial) * un
        ce += (want - radial) * ue
        acted.append(z.k)
    if not acted:
        return vel_ned_mps, []
    out = np.array(vel_ned_mps, dtype=np.float64)
    out[0] += cn
    out[1] += ce
    return out, acted


def keep_clear_position(target_ned_m: NDArray[np.float64], zones: Sequence[Zone]
                        ) -> tuple[NDArray[np.float64], list[int]]:
    """A position setpoint (3,) moved out of `zones`, onto the nearest point outside them all."""
    if not zones:
        return target_ned_m, []
    t = np.asarray(target_ned_m, dtype=np.float64)
    exit_ne = exit_point_ne_m(t, zones)
    if exit_ne is None:
        return target_ned_m, []
    acted = [z.k for z in zones if _applies(z, t) and _inside(z, float(t[0]), float(t[1]))]
    out = t.copy()
    out[0], out[1] = exit_ne
    return out, acted


def escape_offsets_frd_m(offsets_frd_m: NDArray[np.float64], min_separation_m: float,
                         side_frd_y: float = -1.0) -> NDArray[np.float64]:
    """Each follower's escape slot (N, 3), FRD about the master: outward along its own horizontal
    offset (to `side_frd_y`, +1 right or -1 left, when it has none: above or below the master),
    as near as it can be
    with its keep-clear zone `ESCAPE_MARGIN_M` clear of every other slot's column and of the
    master's; on its own altitude (it flies level there: the others are on other layers or
    beside its path)."""
    off = np.asarray(offsets_frd_m, dtype=np.float64)
    cols = np.vstack([np.zeros((1, 2)), off[:, :2]])  # the master's column, then every slot's
    clear = zone_radius_m(min_separation_m) + ESCAPE_MARGIN_M
    out = off.copy()
    for i in range(len(off)):
        h = off[i, :2]
        r0 = float(np.hypot(h[0], h[1]))
        u = h / r0 if r0 > 0.5 else np.array([0.0, 1.0 if side_frd_y > 0 else -1.0])
        others = np.delete(cols, i + 1, axis=0)
        r = r0
        while float(np.hypot(*(others - r * u).T).min()) < clear:
            r += ESCAPE_STEP_M
        out[i, :2] = r * u
    return out


def mission_escape_offsets_frd_m(mission: Mission) -> NDArray[np.float64]:
    """`escape_offsets_frd_m` of a mission, the followers without a horizontal offset escaping to
    the spiral's outer side (the formation turns toward its centre, and comes home that way)."""
    plan = assembly_plan(mission)
    start, yaw = plan.slot_ned_m[0], plan.yaw0_rad
    cn, ce = mission.spec.path.spiral.center_ned_m
    centre_y = -math.sin(yaw) * (cn - float(start[0])) + math.cos(yaw) * (ce - float(start[1]))
    return escape_offsets_frd_m(mission.slot_offsets_frd_m(), mission.swarm.min_separation_m,
                                side_frd_y=-1.0 if centre_y > 0 else 1.0)


class Departure:
    """One follower's leaving on a GPS fix loss (rule 1): `step(fix_ok)` each control step returns
    "leave_formation" or "rejoin_formation" when that changes, else None; `active` while out."""

    def __init__(self, escape_offset_frd_m: NDArray[np.float64]) -> None:
        self.escape_offset_frd_m = np.asarray(escape_offset_frd_m, dtype=np.float64).reshape(1, 3)
        self.active = False

    def step(self, fix_ok: bool) -> str | None:
        if not fix_ok and not self.active:
            self.active = True
            return "leave_formation"
        if fix_ok and self.active:
            self.active = False
            return "rejoin_formation"
        return None

    def message(self, event: str) -> str:
        if event == "rejoin_formation":
            return "GPS fix back before PX4's position failsafe: rejoining the formation"
        e = self.escape_offset_frd_m[0]
        return (f"GPS fix lost: leaving the formation for its escape slot FRD ({e[0]:.1f}, {e[1]:.1f}, {e[2]:.1f}) m "
                "before PX4's position failsafe lands it (EKF2_NOAID_TOUT)")

    def velocity(self, newest: MasterBroadcast | None, age_s: float, own_pos_ned_m: NDArray[np.float64]
                 ) -> NDArray[np.float64]:
        """The escape command (3,): the expert law toward the escape slot of the master as the newest
        broadcast places it now (extrapolated by its age); zero without any broadcast."""
        if newest is None:
            return np.zeros(3)
        m_pos = np.array(newest.pos_ned_m) + np.array(newest.vel_ned_mps) * min(float(age_s), 2.0)
        return expert_follower_velocity(m_pos[None], np.array([newest.yaw_rad]), np.zeros(1),
                                        np.array([newest.vel_cmd_ned_mps]),
                                        np.asarray(own_pos_ned_m, dtype=np.float64).reshape(1, 1, 3),
                                        self.escape_offset_frd_m)[0, 0]
