"""One JSBSim F450 quadrotor: the `FGFDMExec`, silent, with cached property nodes.

The model is loaded from the `jsbsim` wheel's own aircraft folder (never copied). Every
read and write goes through `FGPropertyNode`s looked up once: a node access costs a
fraction of `fdm['...']`'s string lookup, and the swarm touches ~25 properties per
vehicle per 400 Hz step.
"""

from __future__ import annotations

import logging
import math
import threading

import jsbsim
import numpy as np
from numpy.typing import NDArray

from fieldbci.core.frames import Geodetic
from fieldbci.core.units import FT_TO_M

log = logging.getLogger(__name__)

LBF_N = 4.4482216152605
HP_W = 745.69987158227022
MODEL = "F450"
# CG height on the ground: the gear's contact points sit 0.1524 m below the CG; a couple of
# millimetres more keeps the gear from starting compressed (which launches the vehicle).
GROUND_CG_HEIGHT_M = 0.1544
SETTLE_FRAMES = 200  # 0.5 s at 400 Hz
MOTOR_CMD_PROPS = ("fcs/cmdFR_ext_nd", "fcs/cmdAL_ext_nd", "fcs/cmdFL_ext_nd", "fcs/cmdAR_ext_nd")

# Read every step, in this order, into one row of the swarm's state matrix.
STATE_PROPS: tuple[str, ...] = (
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-meters",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "gear/wow",
    # The flight controller needs everything above at its 200 Hz; the IMU's specific force
    # only when someone asks for the state (the shim's telemetry, the truth log): last, so
    # the swarm reads these three less often.
    "sensor/imu/accelX_mps2",
    "sensor/imu/accelY_mps2",
    "sensor/imu/accelZ_mps2",
)
N_STATE = len(STATE_PROPS)
N_CONTROL_STATE = N_STATE - 3  # the controller's part: the first 13


class QuietLogger(jsbsim.FGLogger):  # type: ignore[misc]
    """Swallows JSBSim's banner and load-time chatter; errors go to `logging` at debug."""

    def __init__(self) -> None:
        super().__init__()
        self._parts: list[str] = []

    def set_level(self, level: object) -> None:
        self._parts = []

    def file_location(self, filename: str, line: int) -> None:
        return None

    def message(self, message: str) -> None:
        self._parts.append(message)

    def format(self, format: object) -> None:  # noqa: A002 - JSBSim's callback name
        return None

    def flush(self) -> None:
        if self._parts:
            log.debug("jsbsim: %s", "".join(self._parts).strip())
        self._parts = []


_quiet = threading.local()


def install_quiet_logger() -> None:
    """Install the quiet logger for this thread (JSBSim's logger is per thread)."""
    if getattr(_quiet, "logger", None) is None:
        _quiet.logger = QuietLogger()
        jsbsim.set_logger(_quiet.logger)


class JSBSimVehicle:
    """One F450 at `dt_s`, started on the ground at `home` + `offset_ned_m` facing `yaw_rad`."""

    def __init__(self, home: Geodetic, offset_ned_m: NDArray[np.float64], *, dt_s: float = 0.0025,
                 yaw_rad: float = 0.0) -> None:
        install_quiet_logger()
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        if not fdm.load_model(MODEL):
            raise RuntimeError(f"JSBSim could not load the {MODEL} model from the jsbsim wheel")
        fdm.set_dt(dt_s)
        self.fdm = fdm
        self.home = home
        lat, lon = _offset_latlon(home, float(offset_ned_m[0]), float(offset_ned_m[1]))
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/terrain-elevation-ft"] = home.alt_m / FT_TO_M
        fdm["ic/h-agl-ft"] = GROUND_CG_HEIGHT_M / FT_TO_M
        fdm["ic/psi-true-rad"] = yaw_rad % (2.0 * math.pi)
        for p in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            fdm[p] = 0.0
        fdm["fcs/ScasEngage"] = 0.0
        fdm["fcs/throttle-cmd-norm"] = 0.0
        if not fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed for the F450")
        fdm["propulsion/set-running"] = -1  # all engines running (electric: no start-up)
        pm = fdm.get_property_manager()

        def node(path: str) -> jsbsim.FGPropertyNode:
            n = pm.get_node(path, False)
            if n is None:
                raise RuntimeError(f"JSBSim {MODEL} has no property {path}")
            return n

        self.state_nodes = [node(p) for p in STATE_PROPS]  # read in this order (the swarm binds their getters)
        # Written by the swarm through flat setter lists (JSBSimSwarm._cmd_setters, _gust_setters).
        self.cmd_nodes = [node(p) for p in MOTOR_CMD_PROPS]
        self._power_nodes = [node(f"propulsion/engine[{i}]/power-hp") for i in range(4)]
        self.gust_nodes = [node(f"atmosphere/gust-{a}-fps") for a in ("north", "east", "down")]
        self._wind_nodes = [node(f"atmosphere/wind-{a}-fps") for a in ("north", "east", "down")]
        # Let the gear settle (motors off) so that at the world's t = 0 the vehicle rests on
        # the ground with weight on wheels, as a real one does before arming.
        for _ in range(SETTLE_FRAMES):
            fdm.run()

    def set_wind_ned(self, wind_ned_mps: NDArray[np.float64]) -> None:
        for node, v in zip(self._wind_nodes, wind_ned_mps, strict=True):
            node.set_double_value(float(v) / FT_TO_M)

    def run(self) -> None:
        self.fdm.run()

    def read_raw(self) -> list[float]:
        """The STATE_PROPS values, in JSBSim's units (deg, m, fps, rad, rad/s, m/s^2, bool)."""
        return [n.get_double_value() for n in self.state_nodes]

    def propulsion_power_w(self) -> float:
        return float(sum(n.get_double_value() for n in self._power_nodes)) * HP_W


def _offset_latlon(home: Geodetic, north_m: float, east_m: float) -> tuple[float, float]:
    from fieldbci.core.frames import ned_to_geodetic

    g = ned_to_geodetic(home, np.array([north_m, east_m, 0.0]))
    return float(g[0]), float(g[1])
