"""Mission YAML schema and validation, the spiral path, hover points and formation slots."""

from __future__ import annotations

from fieldbci.mission.loader import Mission, MissionError, load_mission, parse_mission

__all__ = ["Mission", "MissionError", "load_mission", "parse_mission"]
