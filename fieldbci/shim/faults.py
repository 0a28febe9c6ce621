"""The mission's scripted faults on the shim's side: what a fault does to a vehicle and its world.

The trial decides when a fault starts or ends (`fieldbci.faults.schedule`, in the trial
process, which knows the mission's phases) and sends `fault(index, start)`; the server
queues it and applies it on its own loop, before the next physics chunk, so in lockstep it
takes effect at the same sim time in every run. PX4's reactions then follow from the
vehicles' own failsafes (`shim.failsafe`): an invalid position estimate, the battery
thresholds, GCS link loss (NAV_DLL_ACT). `radio_blackout` is not the vehicles' business:
the trial's radio applies it.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from fieldbci.faults.nav import GpsFaults
from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)


class ShimFaults:
    """Queued fault transitions for the vehicles of one `SitlServer`."""

    def __init__(self, mission: Mission, seed: int) -> None:
        self.faults = mission.spec.faults
        self.n_vehicles = mission.n_vehicles
        self.seed = seed
        self._pending: list[tuple[int, bool]] = []
        self._lock = threading.Lock()
        self.gps: GpsFaults | None = None
        self._wind_active: dict[int, tuple[float, float, float]] = {}

    def bind(self, nav: Any) -> None:
        self.gps = GpsFaults(nav, self.seed)

    def queue(self, index: int, start: bool) -> None:
        """From any thread: fault `index` starts (or ends) before the next chunk."""
        if not 0 <= index < len(self.faults):
            log.warning("fault %d: the mission has %d faults; ignored", index, len(self.faults))
            return
        with self._lock:
            self._pending.append((int(index), bool(start)))

    def apply_pending(self, swarm: Any, vehicles: list[Any]) -> None:
        """On the server's loop: apply what was queued, in order."""
        if not self._pending:
            return
        with self._lock:
            todo, self._pending = self._pending, []
        for index, start in todo:
            self._apply(index, start, swarm, vehicles)

    def step(self, dt_s: float) -> None:
        if self.gps is not None:
            self.gps.step(dt_s)

    def _apply(self, index: int, start: bool, swarm: Any, vehicles: list[Any]) -> None:
        f = self.faults[index]
        kind = f.kind
        ks = f.vehicles(self.n_vehicles)
        assert self.gps is not None
        if kind == "wind_gust":
            if start:
                self._wind_active[index] = f.vector_ned_mps  # type: ignore[union-attr]
            else:
                self._wind_active.pop(index, None)
            total = [sum(v[a] for v in self._wind_active.values()) for a in range(3)]
            swarm.set_extra_wind(total)
            return
        for k in ks:
            v = vehicles[k]
            if kind == "gps_loss":
                if start:
                    self.gps.lose(k, index)
                else:
                    self.gps.regain(k)
            elif kind == "gps_glitch":
                self.gps.glitch(k, f.offset_ned_m if start else None)  # type: ignore[union-attr]
            elif kind == "motor_failure":
                swarm.set_motor_thrust_fraction(k, f.motor, f.thrust_fraction if start else 1.0)  # type: ignore[union-attr]
            elif kind == "battery_drop" and start:
                b = v.state.battery
                b.remaining = min(b.remaining, float(f.remaining))  # type: ignore[union-attr]
            elif kind == "vehicle_crash" and start:
                v.silence(True)
                v.state.dead = True
                for motor in range(1, 5):
                    swarm.set_motor_thrust_fraction(k, motor, 0.0)
            elif kind == "gcs_link_loss":
                v.silence(start)
                v.state.link_cut_t_ns = v.state.t_ns if start else None
