"""Collision prevention on a follower's velocity command (`swarm.collision_prevention_m`).

PX4's collision prevention (parameter CP_DIST) limits a velocity setpoint so that the vehicle
can stop before it comes closer than CP_DIST to an obstacle. Here the obstacles are the other
vehicles of the swarm, as the ground station knows them (their own position and velocity
estimates): whatever a follower's policy, law or link fallback commands, its closing speed on
each other vehicle is limited so that it could stop `distance_m` from it within
STOP_HORIZON_S, and a vehicle already closer than `distance_m` is backed away from. Closing
speeds are relative (the formation flies together at up to 10 m/s: a neighbour 3 m ahead
flying the same speed is not in the way). In three dimensions: a vehicle stacked above another
is kept clear as one beside it.

Two things stand between a limited command and the distance actually kept, and the guard
allows for both (measured on the 20-mission family flights, docs/collision.md):
- a vehicle follows a new velocity command only after RESPONSE_LAG_S (its velocity and
  attitude loops): the gap it will close meanwhile at its current closing speed is taken off;
- the estimates are off: each vehicle's GPS error has std `gps_noise_m` per axis, so the
  estimated distance between two is off by about sqrt(2) gps_noise_m, which is added to the
  distance kept (`margin_m`).

It is a setting of how the swarm is flown (off unless a mission sets it), applied to every
kind of follower alike, so a comparison of policies flown with it stays a fair one.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.units import S_PER_NS

STOP_HORIZON_S = 1.0  # a vehicle may close on the distance at most (gap / STOP_HORIZON_S)
# The JSBSim F450's velocity loop (4 /s) behind its attitude loop (7 /s) and one control step:
# a follower braking behind a decelerating master still closed at 1.2 m/s half a second after
# its command asked for 0.5 m/s (spiral_5-s77003-016, docs/collision.md).
RESPONSE_LAG_S = 0.5
BACK_AWAY_GAIN_PER_S = 1.5  # inside the distance: opening speed per metre short
MAX_BACK_AWAY_MPS = 3.0
# A guard episode ends after this long without acting (its end event says how long it acted):
# estimate noise makes it act on and off within one close pass.
EPISODE_GAP_S = 1.0
# One limit of `limit_closing`: the other vehicle's index, the unit vector to it, its velocity,
# the gap left (m) and its distance (m).
_Limit = tuple[int, NDArray[np.float64], NDArray[np.float64], float, float]
_TOL_MPS = 1e-9  # a limit broken by less than this is kept (the repair's float noise)


def limit_closing(pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
                  others_ned_m: NDArray[np.float64], others_vel_ned_mps: NDArray[np.float64],
                  distance_m: float, *, own_vel_ned_mps: NDArray[np.float64] | None = None,
                  margin_m: float = 0.0) -> tuple[NDArray[np.float64], list[int]]:
    """The velocity command `vel_ned_mps` (3,) with its closing speed on each of `others_ned_m`
    (M, 3, flying `others_vel_ned_mps`) limited; and the indices of the others it was limited
    for. `own_vel_ned_mps` is the vehicle's present velocity (the closing it cannot shed within
    RESPONSE_LAG_S; None: the command is flown at once), `margin_m` the estimates' error kept
    on top of `distance_m`. Returns a new array; unchanged where no other is within reach."""
    v = np.array(vel_ned_mps, dtype=np.float64)
    p = np.asarray(pos_ned_m, dtype=np.float64)
    keep_m = distance_m + margin_m
    for_lag = None if own_vel_ned_mps is None else np.asarray(own_vel_ned_mps, dtype=np.float64)
    # One constraint per other vehicle: its direction, velocity, the gap left and distance.
    cons: list[_Limit] = []
    for j, (o, ov) in enumerate(zip(np.asarray(others_ned_m, dtype=np.float64).reshape(-1, 3),
                                     np.asarray(others_vel_ned_mps, dtype=np.float64).reshape(-1, 3),
                                     strict=True)):
        d = o - p
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            continue
        u = d / dist
        # The gap left once the vehicle has taken up a new command: what it closes meanwhile
        # at its present closing speed is gone already.
        gap_m = dist - keep_m
        if for_lag is not None:
            gap_m -= max(float((for_lag - ov) @ u), 0.0) * RESPONSE_LAG_S
        cons.append((j, u, ov, gap_m, dist))
    acted: list[int] = []
    v = _project(v, cons, acted, tol=0.0)
    if not acted or not any(_excess(v, c) > _TOL_MPS for c in cons):
        return v, acted  # nothing limited (the usual step), or every limit kept by the one pass
    # Each limit is a projection that can break one made before it: a follower backed away from
    # a neighbour below is pushed up into the master above (spiral_5-s9100-000 in 3 s bursts,
    # docs/collision.md). Then the command is the one nearest to what was asked that keeps every
    # limit at once (a small quadratic programme, solved exactly over its active sets).
    asked = np.array(vel_ned_mps, dtype=np.float64)
    best = _nearest_feasible(asked, cons)
    if best is None:
        # No command keeps every limit (boxed in): the nearest vehicles' limits are applied last,
        # so the nearest one holds.
        return _project(v, sorted(cons, key=lambda c: -c[4]), acted, tol=_TOL_MPS), acted
    for c in cons:  # the limits it was held to: broken as asked, or binding now
        if (_excess(asked, c) > _TOL_MPS or _excess(best, c) > -1e-7) and c[0] not in acted:
            acted.append(c[0])
    return best, acted


def _nearest_feasible(asked: NDArray[np.float64], cons: Sequence[_Limit]) -> NDArray[np.float64] | None:
    """The velocity nearest to `asked` with (v - ov_j) . u_j <= most_j for every limit j, or None
    if there is none. In three dimensions the answer lies on at most three limits at equality:
    each set of one to three is tried (the projection onto where they hold), the nearest feasible
    one wins (a swarm of nine: 92 sets of 3 x 3 algebra, only when the limits conflict)."""
    a = np.array([c[1] for c in cons])
    b = np.array([_most(c[3]) + float(c[2] @ c[1]) for c in cons])
    best, best_d2 = None, math.inf
    for size in (1, 2, 3):
        for rows in itertools.combinations(range(len(cons)), size):
            ar = a[list(rows)]
            gram = ar @ ar.T
            if abs(float(np.linalg.det(gram))) < 1e-9:
                continue  # limits along (nearly) the same direction
            v = asked - ar.T @ np.linalg.solve(gram, ar @ asked - b[list(rows)])
            d2 = float((v - asked) @ (v - asked))
            if d2 < best_d2 and bool((a @ v <= b + 1e-7).all()):
                best, best_d2 = v, d2
    return best


def _most(gap_m: float) -> float:
    """The closing speed a limit allows (negative: back away)."""
    return gap_m / STOP_HORIZON_S if gap_m >= 0.0 else -min(BACK_AWAY_GAIN_PER_S * -gap_m, MAX_BACK_AWAY_MPS)


def _excess(v: NDArray[np.float64], c: _Limit) -> float:
    """How much faster than limit `c` allows the command `v` closes (m/s; <= 0: kept); -inf
    where the other vehicle is out of reach of `v` within the stop horizon."""
    _j, u, ov, gap_m, _dist = c
    rel = v - ov
    if gap_m >= float(np.linalg.norm(rel)) * STOP_HORIZON_S:
        return -math.inf
    return float(rel @ u) - _most(gap_m)  # rel @ u > 0: toward the other vehicle


def _project(v: NDArray[np.float64], cons: Sequence[_Limit], acted: list[int], tol: float) -> NDArray[np.float64]:
    """One pass: each limit in turn takes off the closing speed it does not allow."""
    for c in cons:
        excess = _excess(v, c)
        if excess > tol:
            v = v - excess * c[1]
            if c[0] not in acted:
                acted.append(c[0])
    return v


def estimate_margin_m(gps_noise_m: float) -> float:
    """The error of an estimated distance between two vehicles whose GPS each errs by
    `gps_noise_m` (std per axis): sqrt(2) of it."""
    return math.sqrt(2.0) * gps_noise_m


@dataclass
class _Episode:
    start_ns: int
    last_ns: int
    nearest_m: float
    steps: int = 1
    names: set[str] = field(default_factory=set)


@dataclass(frozen=True)
class GuardEvent:
    """An event for the trial's log: `kind` is "collision_prevention" (an episode starts) or
    "collision_prevention_end" (it ended: how long, how close)."""

    k: int
    kind: str
    message: str

    @property
    def severity(self) -> str:
        return "warning" if self.kind == "collision_prevention" else "info"


class CollisionGuard:
    """`limit_closing` for every follower of a trial at `distance_m`, with its episodes as events.
    `names[k]` is vehicle k's name for the events (the master, then the slots)."""

    def __init__(self, distance_m: float, names: Sequence[str], control_dt_s: float, margin_m: float = 0.0) -> None:
        self.distance_m = float(distance_m)
        self.margin_m = float(margin_m)
        self.names = list(names)
        self.control_dt_s = float(control_dt_s)
        self._open: dict[int, _Episode] = {}

    def limit(self, k: int, t_ns: int, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64],
              others: Sequence[int], others_ned_m: NDArray[np.float64], others_vel_ned_mps: NDArray[np.float64],
              own_vel_ned_mps: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], list[GuardEvent]]:
        """Vehicle k's command `vel_ned_mps` limited against the vehicles `others` (their indices;
        positions and velocities in the same order), k flying `own_vel_ned_mps` now; the events
        of this step."""
        events = self._close_stale(k, t_ns)
        if not len(others):
            return np.array(vel_ned_mps, dtype=np.float64), events
        out, acted = limit_closing(pos_ned_m, vel_ned_mps, others_ned_m, others_vel_ned_mps, self.distance_m,
                                   own_vel_ned_mps=own_vel_ned_mps, margin_m=self.margin_m)
        if not acted:
            return out, events
        near = min(float(np.linalg.norm(np.asarray(others_ned_m)[j] - pos_ned_m)) for j in acted)
        who = {self.names[others[j]] for j in acted}
        ep = self._open.get(k)
        if ep is None:
            self._open[k] = _Episode(t_ns, t_ns, near, names=who)
            events.append(GuardEvent(k, "collision_prevention",
                                     f"command limited toward {', '.join(sorted(who))} at {near:.2f} m "
                                     f"(swarm.collision_prevention_m {self.distance_m:g} m{self._margin_text})"))
        else:
            ep.last_ns, ep.steps = t_ns, ep.steps + 1
            ep.nearest_m = min(ep.nearest_m, near)
            ep.names |= who
        return out, events

    @property
    def _margin_text(self) -> str:
        return f" + {self.margin_m:.2f} m for the estimates" if self.margin_m > 0 else ""

    def finish(self, t_ns: int) -> list[GuardEvent]:
        """The end events of the episodes still open (the trial's end)."""
        return [e for k in sorted(self._open) for e in self._close_stale(k, t_ns, force=True)]

    def _close_stale(self, k: int, t_ns: int, force: bool = False) -> list[GuardEvent]:
        ep = self._open.get(k)
        if ep is None or not (force or (t_ns - ep.last_ns) * S_PER_NS > EPISODE_GAP_S):
            return []
        del self._open[k]
        span_s = (ep.last_ns - ep.start_ns) * S_PER_NS + self.control_dt_s
        acted_s = ep.steps * self.control_dt_s
        return [GuardEvent(k, "collision_prevention_end",
                           f"limited {acted_s:.1f} s within {span_s:.1f} s toward "
                           f"{', '.join(sorted(ep.names))}, nearest {ep.nearest_m:.2f} m")]

