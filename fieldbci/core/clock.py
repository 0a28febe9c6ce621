"""The one clock of the world: integer nanoseconds of simulation time."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SimClock:
    """Simulation time advanced in fixed physics steps.

    `dt_ns` is the physics step (2.5 ms = 400 Hz by default). Integer nanoseconds keep
    long flights free of float drift: 400 Hz for an hour is exactly 1,440,000 steps.
    """

    dt_ns: int = 2_500_000
    t_ns: int = field(default=0)

    @property
    def t_s(self) -> float:
        return self.t_ns / 1e9

    @property
    def dt_s(self) -> float:
        return self.dt_ns / 1e9

    def tick(self) -> int:
        self.t_ns += self.dt_ns
        return self.t_ns
