"""The shim vehicles of a trial: `fieldbci.shim.SitlServer` on its own thread, in-process.

In-process keeps ground truth one function call away (the server's per-step hook feeds the
trial's `TruthRecorder`, which logs /uav{k}/truth into the same MCAP file), and stopping the
trial can never leave an orphaned vehicle process behind.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)

JOIN_TIMEOUT_S = 10.0


class SitlVehicles:
    """Start/stop the mission's vehicles; `silence(k)` makes vehicle k stop answering."""

    def __init__(self, mission: Mission, *, speed: float, base_port: int, bind: str, seed: int,
                 on_step: Callable[[Any], None], on_event: Callable[[int, str, str], None]) -> None:
        from fieldbci.shim import SitlServer

        self.server = SitlServer(mission, speed=speed, base_port=base_port, bind=bind, seed=seed,
                                 on_step=on_step, on_event=on_event)
        self._started = False
        self._stopped = False

    def urls(self) -> list[str]:
        return list(self.server.urls())

    def start(self) -> None:
        self.server.start_in_thread()
        self._started = True

    def stop(self) -> None:
        """Stop the loop and wait for its thread (idempotent)."""
        if self._started and not self._stopped:
            self._stopped = True
            self.server.stop()
            self.server.join(JOIN_TIMEOUT_S)

    @property
    def cpu_s(self) -> float:
        """CPU time of the vehicles' thread (physics, MAVLink), known once stopped."""
        return float(self.server.stats.cpu_s)

    @property
    def clock_slips(self) -> int:
        return int(self.server.stats.clock_slips)

    def silence(self, k: int) -> None:
        self.server.silence(k)
