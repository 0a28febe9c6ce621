"""The headless in-process trial runner: the whole swarm on JSBSim, no MAVLink, fast."""

from __future__ import annotations
