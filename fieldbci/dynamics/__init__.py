"""Multicopter dynamics: JSBSim F450 vehicles, the flight controller, the vectorised surrogate."""

from __future__ import annotations

from fieldbci.dynamics.controller import ControllerGains, ControllerLimits, FlightController, Mode
from fieldbci.dynamics.state import SwarmState

__all__ = ["ControllerGains", "ControllerLimits", "FlightController", "Mode", "SwarmState"]
