"""Mission texts shared by tests of different directories."""

from __future__ import annotations

# tiny.yaml cut down (a tenth of a turn at 6-7 m, one 1 s hover): two thirds of tiny's CPU per
# flight, for tests whose assertions are about the machinery (lockstep, campaigns), not the mission.
SHORT_TINY = """
name: tiny-short
swarm:
  followers: 3
  formation: [left, right, back]
path:
  spiral: {start_radius_m: 30.0, end_radius_m: 31.0, turns: 0.1, start_alt_m: 6.0, end_alt_m: 7.0}
  cruise_speed_mps: 9.0
  hover_points:
    - {at: 1.0, hover_s: 1.0}
  settle_timeout_s: 5.0
"""
