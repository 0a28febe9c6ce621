"""Flight logs: MCAP writing (`FlightLog`) and reading (`read_log`), topic and schema registry."""

from __future__ import annotations

from fieldbci.telemetry.reader import FlightLogData, FlightLogError, TopicData, read_log
from fieldbci.telemetry.writer import FlightLog

__all__ = ["FlightLog", "FlightLogData", "FlightLogError", "TopicData", "read_log"]
