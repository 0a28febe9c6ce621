"""The swarm's ground truth at one instant: arrays over vehicles, NED about home, SI."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fieldbci.core.records import VehicleState


@dataclass(frozen=True)
class SwarmState:
    """Shapes: (n, 3) unless noted; n = number of vehicles (0 = master)."""

    t_ns: int
    pos_ned_m: NDArray[np.float64]
    vel_ned_mps: NDArray[np.float64]
    rpy_rad: NDArray[np.float64]  # roll, pitch, yaw; yaw wrapped to [-pi, pi)
    rates_frd_radps: NDArray[np.float64]
    accel_frd_mps2: NDArray[np.float64]  # specific force (what an accelerometer reads)
    motor_cmd: NDArray[np.float64]  # (n, 4) 0..1, engine order FR, AL, FL, AR
    propulsion_power_w: NDArray[np.float64]  # (n,)
    on_ground: NDArray[np.bool_]  # (n,)
    geodetic: NDArray[np.float64]  # (n, 3) lat_deg, lon_deg, alt_m (MSL)

    @property
    def n_vehicles(self) -> int:
        return int(self.pos_ned_m.shape[0])

    def vehicle(self, k: int) -> VehicleState:
        """Vehicle k's state as the frozen record the rest of the world passes around."""
        return VehicleState(
            t_ns=self.t_ns,
            pos_ned_m=(float(self.pos_ned_m[k, 0]), float(self.pos_ned_m[k, 1]), float(self.pos_ned_m[k, 2])),
            vel_ned_mps=(float(self.vel_ned_mps[k, 0]), float(self.vel_ned_mps[k, 1]),
                         float(self.vel_ned_mps[k, 2])),
            rpy_rad=(float(self.rpy_rad[k, 0]), float(self.rpy_rad[k, 1]), float(self.rpy_rad[k, 2])),
            rates_frd_radps=(float(self.rates_frd_radps[k, 0]), float(self.rates_frd_radps[k, 1]),
                             float(self.rates_frd_radps[k, 2])),
            motor_cmd=(float(self.motor_cmd[k, 0]), float(self.motor_cmd[k, 1]), float(self.motor_cmd[k, 2]),
                       float(self.motor_cmd[k, 3])),
            propulsion_power_w=float(self.propulsion_power_w[k]),
            on_ground=bool(self.on_ground[k]),
        )
