"""What the shim's server reports: its events (sim and wall time stamped) and its loop's
statistics (sim against wall time, CPU, datagrams, lockstep waits), and the hooks that take them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ShimEvent:
    t_ns: int  # sim time
    wall_s: float  # time.monotonic()
    k: int
    kind: str
    message: str


@dataclass
class ServerStats:
    sim_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0  # CPU time of the loop's thread
    physics_s: float = 0.0  # CPU time inside the swarm's step (JSBSim and its flight controller)
    chunks: int = 0
    clock_slips: int = 0
    # Longest wall time between two passes of the wall-time jobs: a wall-time failsafe fires at
    # the first pass after its deadline, so this bounds how late it can be on a busy machine.
    max_wall_jobs_gap_s: float = 0.0
    datagrams_in: int = 0
    datagrams_out: int = 0
    frames_out: int = 0
    bad_frames: int = 0
    lockstep_wait_s: float = 0.0  # wall time the loop waited for a lockstep grant
    late_setpoints: int = 0  # lockstep: announced setpoints that had not come after LATE_SETPOINT_WALL_S

    @property
    def sim_wall_ratio(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0


@dataclass
class ServerHooks:
    on_step: Callable[[Any], None] | None = None
    on_event: Callable[[int, str, str], None] | None = None
    events: list[ShimEvent] = field(default_factory=list)
