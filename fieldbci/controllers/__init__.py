"""Async MAVSDK mission controllers: one per vehicle, all in one event loop.

`vehicle.VehicleLink` (a MAVSDK connection and the telemetry a GCS sees), `fleet.Fleet`
(what the ground station shares between controllers), `flight` (stages every vehicle flies
alike, following the layered plan of `fieldbci.mission.assembly`), `master.MasterController`
(assemble, fly `MasterGuidance` offboard, hover with the settle rule, broadcast) and
`follower.FollowerController` (its policy on its own telemetry and delivered broadcasts).
"""

from __future__ import annotations
