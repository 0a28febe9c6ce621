"""The spiral path, parametrised by arc length so the master can fly it at constant speed.

The spiral is r(u) = r0 + (r1 - r0) u, angle(u) = angle0 + 2 pi turns u, alt(u) = a0 + (a1 - a0) u
for u in [0, 1]; `u` is converted to arc length `s_m` by a dense cumulative-length table, so
`position_ned(s_m)` and `tangent_ned(s_m)` are exact to well under a millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fieldbci.mission.schema import Spiral

_SAMPLES = 20001


@dataclass(frozen=True)
class SpiralPath:
    """Arc-length-parametrised spiral. All positions NED (m) about home; down = -altitude."""

    spiral: Spiral

    def __post_init__(self) -> None:
        u = np.linspace(0.0, 1.0, _SAMPLES)
        pts = self._at_u(u)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        object.__setattr__(self, "_u", u)
        object.__setattr__(self, "_s", s)

    def _at_u(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        sp = self.spiral
        r = sp.start_radius_m + (sp.end_radius_m - sp.start_radius_m) * u
        ang = math.radians(sp.start_angle_deg) + 2.0 * math.pi * sp.turns * u
        alt = sp.start_alt_m + (sp.end_alt_m - sp.start_alt_m) * u
        # Written into one preallocated array: np.stack's checks and copies cost more than the
        # arithmetic for the few points a control step asks for (the training env's hot path).
        out = np.empty(np.shape(u) + (3,))
        out[..., 0] = sp.center_ned_m[0] + r * np.cos(ang)
        out[..., 1] = sp.center_ned_m[1] + r * np.sin(ang)
        out[..., 2] = -alt
        return out

    @property
    def length_m(self) -> float:
        return float(self._s[-1])  # type: ignore[attr-defined]

    def u_of_s(self, s_m: ArrayLike) -> NDArray[np.float64]:
        s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, self.length_m)
        return np.interp(s, self._s, self._u)  # type: ignore[attr-defined]

    def s_of_fraction(self, at: float) -> float:
        """Arc length of the point at fraction `at` (0..1) of the spiral's length."""
        return float(at) * self.length_m

    def position_ned(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """Position (..., 3) NED m at arc length `s_m`."""
        return self._at_u(self.u_of_s(s_m))

    def tangent_ned(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """Unit tangent (..., 3) at arc length `s_m` (direction of travel)."""
        u = self.u_of_s(s_m)
        du = 1e-6
        # Both ends in one evaluation (elementwise, so the same numbers as two).
        ab = self._at_u(np.clip(np.stack([u - du, u + du]), 0.0, 1.0))
        d = ab[1] - ab[0]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def heading_rad(self, s_m: ArrayLike) -> NDArray[np.float64]:
        t = self.tangent_ned(s_m)
        return np.arctan2(t[..., 1], t[..., 0])

    def min_radius_of_curvature_m(self) -> float:
        """Smallest horizontal radius of curvature along the path (m)."""
        s = np.linspace(0.0, self.length_m, 2001)
        p = self.position_ned(s)[:, :2]
        d1 = np.gradient(p, s, axis=0)
        d2 = np.gradient(d1, s, axis=0)
        cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
        speed = np.linalg.norm(d1, axis=1)
        kappa = cross / np.maximum(speed**3, 1e-12)
        return float(1.0 / max(float(kappa[5:-5].max()), 1e-12))
