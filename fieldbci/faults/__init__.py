"""Scripted faults (`faults:` in a mission) in the loop: one schedule, applied by the headless
runner and by the SITL trial alike, and the outcomes both watch for (see `schedule`, `outcome`)."""

from fieldbci.faults.schedule import FaultSchedule, FaultTransition

__all__ = ["FaultSchedule", "FaultTransition"]
