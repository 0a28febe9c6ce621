"""Messages in Foxglove's well-known JSON schemas: the map (LocationFix), the 3D view
(SceneUpdate of the formation) and the Log panel (Log: the trial's events and phases). The 3D scene is ENU about the mission home (frame_id
`home_enu`): Foxglove, like ROS, draws z up, while the rest of the log is NED."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fieldbci.core.units import NS_PER_S
from fieldbci.mission.loader import Mission
from fieldbci.mission.slots import slot_positions_ned
from fieldbci.telemetry.schemas import ENU_FRAME_ID, GEODETIC_FRAME_ID

MASTER_RGBA = {"r": 0.9, "g": 0.2, "b": 0.1, "a": 1.0}
FOLLOWER_RGBA = {"r": 0.1, "g": 0.4, "b": 0.9, "a": 1.0}
SLOT_RGBA = {"r": 0.2, "g": 0.8, "b": 0.3, "a": 0.35}
PATH_RGBA = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.8}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _time(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // NS_PER_S, "nsec": t_ns % NS_PER_S}


def _enu(p_ned: Any) -> dict[str, float]:
    return {"x": float(p_ned[1]), "y": float(p_ned[0]), "z": -float(p_ned[2])}


def location_fix(t_ns: int, k: int, lat_deg: float, lon_deg: float, alt_m: float) -> dict[str, Any]:
    """foxglove.LocationFix of vehicle k; truth has no covariance (type 0: unknown)."""
    return {
        "timestamp": _time(t_ns),
        "frame_id": f"{GEODETIC_FRAME_ID}/uav{k}",
        "latitude": lat_deg,
        "longitude": lon_deg,
        "altitude": alt_m,
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
        "color": MASTER_RGBA if k == 0 else FOLLOWER_RGBA,
    }


def _pose(p_ned: Any, yaw_ned_rad: float = 0.0) -> dict[str, Any]:
    # NED heading psi (from north, clockwise) is ENU yaw pi/2 - psi (from east, counter-clockwise).
    yaw_enu = math.pi / 2 - yaw_ned_rad
    q = {"x": 0.0, "y": 0.0, "z": math.sin(yaw_enu / 2), "w": math.cos(yaw_enu / 2)}
    return {"position": _enu(p_ned), "orientation": q}


def _entity(t_ns: int, ident: str, lifetime_ns: int = 0, **prims: list[dict[str, Any]]) -> dict[str, Any]:
    ent: dict[str, Any] = {
        "timestamp": _time(t_ns), "frame_id": ENU_FRAME_ID, "id": ident,
        "lifetime": _time(lifetime_ns), "frame_locked": False, "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        ent[kind] = prims.get(kind, [])
    return ent


# foxglove.Log levels (its enum): the project's severities, in order.
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "critical": 5}


def log_entry(t_ns: int, severity: str, name: str, message: str) -> dict[str, Any]:
    """foxglove.Log of one event or mission phase; `name` says whose (uav{k}, trial, mission)."""
    return {"timestamp": _time(t_ns), "level": LOG_LEVELS[severity], "message": message, "name": name,
            "file": "", "line": 0}


class FormationScene:
    """Builds foxglove.SceneUpdate messages: vehicles, the master's slots, the planned path."""

    def __init__(self, mission: Mission, path_points: int = 200) -> None:
        self.offsets_frd_m = mission.slot_offsets_frd_m()
        s = np.linspace(0.0, mission.spiral.length_m, path_points)
        self._path_ned = mission.spiral.position_ned(s)
        self._sent_path = False

    def update(self, t_ns: int, pos_ned_m: dict[int, list[float]], yaw_rad: dict[int, float]) -> dict[str, Any]:
        entities = []
        if not self._sent_path:
            # The planned path never changes: lifetime 0 keeps it for the whole playback.
            line = {
                "type": 0, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _IDENTITY},
                "thickness": 0.3, "scale_invariant": False,
                "points": [_enu(p) for p in self._path_ned], "color": PATH_RGBA, "colors": [], "indices": [],
            }
            entities.append(_entity(t_ns, "planned_path", lines=[line]))
            self._sent_path = True
        # One entity per vehicle (uav{k}) and per follower's slot (slot{k}): the 3D panel names
        # each one it is clicked on.
        for k in sorted(pos_ned_m):
            p = pos_ned_m[k]
            sphere = {"pose": _pose(p, yaw_rad.get(k, 0.0)), "size": {"x": 0.6, "y": 0.6, "z": 0.3},
                      "color": MASTER_RGBA if k == 0 else FOLLOWER_RGBA}
            above = [p[0], p[1], p[2] - 0.8]
            text = {"pose": _pose(above), "billboard": True, "font_size": 14.0, "scale_invariant": True,
                    "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": f"uav{k}"}
            entities.append(_entity(t_ns, f"uav{k}", spheres=[sphere], texts=[text]))
        if 0 in pos_ned_m:
            slots = slot_positions_ned(np.asarray(pos_ned_m[0]), yaw_rad.get(0, 0.0), self.offsets_frd_m)
            for k, s in enumerate(slots, start=1):
                cube = {"pose": _pose(s, yaw_rad.get(0, 0.0)), "size": {"x": 0.5, "y": 0.5, "z": 0.5}, "color": SLOT_RGBA}
                entities.append(_entity(t_ns, f"slot{k}", cubes=[cube]))
        return {"deletions": [], "entities": entities}
