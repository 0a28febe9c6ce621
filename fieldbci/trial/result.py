"""What a trial returns: how it ended, who failed, timings, and the score of its log."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldbci.controllers.fleet import Failure
from fieldbci.core.units import ns_to_s


def _speed(x: float) -> str:
    return "max" if x == float("inf") else f"{x:g}x"


@dataclass(frozen=True)
class TrialProgress:
    """One live progress sample (for `fieldbci fly`'s status line)."""

    stage: str  # preflight, assemble, cruise, land, done
    phase: str  # guidance phase during cruise: cruise, hover, done
    hover_index: int
    n_hover: int
    sim_s: float
    wall_s: float
    speed_asked: float
    speed_actual: float  # sim seconds per wall second since the start
    failed: tuple[int, ...]

    def line(self) -> str:
        hover = f"hover point {min(self.hover_index + 1, self.n_hover)} of {self.n_hover}"
        failed = f"  failed: {list(self.failed)}" if self.failed else ""
        return (f"{self.stage:<9} {self.phase:<6} {hover}  sim {self.sim_s:7.1f} s  "
                f"wall {self.wall_s:6.1f} s  speed {self.speed_actual:4.1f}x (asked {_speed(self.speed_asked)}){failed}")


@dataclass
class TrialResult:
    """The outcome of `Trial.run()`."""

    completed: bool  # the master finished the spiral
    aborted: bool
    abort_reason: str
    failures: list[Failure]
    landed: dict[int, bool]
    sim_s: float
    wall_s: float
    cpu_s: float  # this process's CPU time over the trial (shim thread included when in-process)
    log_path: Path | None
    score: dict[str, Any] | None
    policy_latency_s: list[float] = field(default_factory=list)
    radio_delivery_ratio: float = float("nan")
    vehicles_cpu_s: float = 0.0  # the shim's thread alone (physics and MAVLink)
    clock_slips: int = 0  # times the vehicles' physics fell behind speed x wall
    missed_ticks: int = 0  # controller steps skipped because the event loop ran late
    vehicles_died: str = ""  # "vehicle process died: signal 9 (SIGKILL)" when it did
    # Lockstep: announced setpoint changes the world gave up waiting for (lost datagrams).
    late_setpoints: int = 0
    # CPU seconds of parts of the above over the trial: "event_loop" (this process's loop
    # thread: controllers, policies, lockstep, radio), "flight_log_writer" (its thread),
    # "vehicles_physics" (JSBSim and the flight controller inside `vehicles_cpu_s`).
    cpu_parts_s: dict[str, float] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("nan")

    @property
    def failed_vehicles(self) -> list[int]:
        return [f.k for f in self.failures]

    def latency_summary_ms(self) -> dict[str, float]:
        if not self.policy_latency_s:
            return {}
        a = np.asarray(self.policy_latency_s) * 1e3
        return {"mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
                "p99": float(np.percentile(a, 99)), "max": float(a.max()), "n": float(a.size)}

    def summary(self) -> dict[str, Any]:
        return {
            "completed": self.completed,
            "aborted": self.aborted,
            "abort_reason": self.abort_reason,
            "failures": [{"vehicle": f.k, "kind": f.kind, "message": f.message, "t_s": ns_to_s(f.t_ns)}
                         for f in self.failures],
            "landed": {str(k): v for k, v in self.landed.items()},
            "sim_s": self.sim_s,
            "wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor,
            "cpu_s": self.cpu_s,
            "log_path": None if self.log_path is None else str(self.log_path),
            "radio_delivery_ratio": self.radio_delivery_ratio,
            "policy_latency_ms": self.latency_summary_ms(),
            "vehicles_cpu_s": self.vehicles_cpu_s,
            "clock_slips": self.clock_slips,
            "missed_ticks": self.missed_ticks,
            "vehicles_died": self.vehicles_died,
            "late_setpoints": self.late_setpoints,
        }
