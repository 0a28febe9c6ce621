"""The MAVLink vehicle shim: PX4-compatible autopilots over the JSBSim swarm.

`SitlServer(mission, speed=, base_port=, bind=, seed=)` serves vehicle k on UDP: it sends to
127.0.0.1:(base_port + k) (MAVSDK: `udpin://127.0.0.1:14540+k`) from its own port
base_port + 40 + k, and answers any address that talks to it.
"""

from __future__ import annotations

from fieldbci.shim.server import ServerStats, ShimEvent, SitlServer

__all__ = ["ServerStats", "ShimEvent", "SitlServer"]
